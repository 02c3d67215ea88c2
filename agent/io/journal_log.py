"""Log lines for journald or a terminal: `<N>` syslog priority prefixes only when stderr is the journal.

systemd connects a unit's stdout/stderr to journald and says so in JOURNAL_STREAM ("DEV:INODE" of that
stream, systemd.exec(5)). journald reads a leading `<N>` (0 emerg .. 7 debug, SyslogLevelPrefix=yes by
default) as the line's priority and strips it, so `journalctl -p warning` finds the agent's warnings;
without it every line is stored at the unit's default level (info). The journal stamps each line
itself, so the time is left out there. Anywhere else (a shell, the SITL demo's agent processes, the
tests) lines stay plain and timestamped: `2026-12-14 04:32:34,815 INFO ddsmc.agent: ...`.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Mapping
from typing import TextIO

PLAIN_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
JOURNAL_FORMAT = "%(name)s: %(message)s"


def syslog_priority(levelno: int) -> int:
    """The syslog priority of a logging level (sd-daemon(3)'s SD_ERR .. SD_DEBUG)."""
    if levelno >= logging.CRITICAL:
        return 2
    if levelno >= logging.ERROR:
        return 3
    if levelno >= logging.WARNING:
        return 4
    if levelno >= logging.INFO:
        return 6
    return 7


class JournalFormatter(logging.Formatter):
    """`<N>name: message`; a multi-line message (a traceback) gets the prefix on every line, or journald
    would store the continuation lines at the default priority."""

    def __init__(self) -> None:
        super().__init__(JOURNAL_FORMAT)

    def format(self, record: logging.LogRecord) -> str:
        prefix = f"<{syslog_priority(record.levelno)}>"
        return "\n".join(prefix + line for line in super().format(record).splitlines() or [""])


def stream_is_journal(stream: TextIO, environ: Mapping[str, str] | None = None) -> bool:
    """True when `stream` is the journal connection JOURNAL_STREAM names (not a redirect of it)."""
    env = os.environ if environ is None else environ
    value = env.get("JOURNAL_STREAM", "")
    dev, _, ino = value.partition(":")
    if not (dev.isdigit() and ino.isdigit()):
        return False
    try:
        st = os.fstat(stream.fileno())
    except (OSError, ValueError, AttributeError):
        return False
    return (st.st_dev, st.st_ino) == (int(dev), int(ino))


def configure_logging(level: str | int = "info", stream: TextIO | None = None,
                      environ: Mapping[str, str] | None = None) -> logging.Handler:
    """The root logger's one handler, on stderr: journal format under systemd, plain otherwise."""
    out = sys.stderr if stream is None else stream
    lvl = level if isinstance(level, int) else getattr(logging, str(level).upper(), logging.INFO)
    handler = logging.StreamHandler(out)
    handler.setFormatter(JournalFormatter() if stream_is_journal(out, environ) else logging.Formatter(PLAIN_FORMAT))
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(lvl)
    return handler
