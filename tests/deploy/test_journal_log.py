"""Log lines carry journald's `<N>` priority prefix exactly when stderr is the journal (JOURNAL_STREAM)."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

from agent.io.journal_log import configure_logging, stream_is_journal, syslog_priority


def _journal_env(fh: object) -> dict[str, str]:
    st = os.fstat(fh.fileno())  # type: ignore[attr-defined]
    return {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"}


def _log_three(path: Path, environ: dict[str, str] | None) -> list[str]:
    with open(path, "w", encoding="utf-8") as fh:
        handler = configure_logging("debug", stream=fh, environ=environ or {})
        try:
            log = logging.getLogger("ddsmc.test")
            log.debug("tick")
            log.warning("neighbour 1 stale")
            try:
                raise RuntimeError("boom")
            except RuntimeError:
                log.exception("action failed")
        finally:
            logging.getLogger().removeHandler(handler)
    return path.read_text().splitlines()


def test_priorities_under_the_journal(tmp_path: Path):
    p = tmp_path / "journal"
    p.touch()
    with open(p) as fh:
        env = _journal_env(fh)
    lines = _log_three(p, env)
    assert lines[0] == "<7>ddsmc.test: tick"
    assert lines[1] == "<4>ddsmc.test: neighbour 1 stale"
    assert lines[2] == "<3>ddsmc.test: action failed"
    # Every traceback line keeps the error priority, or `journalctl -p err` would show only its first line.
    assert len(lines) > 4 and all(ln.startswith("<3>") for ln in lines[2:])
    assert any("RuntimeError: boom" in ln for ln in lines[2:])


def test_plain_lines_elsewhere(tmp_path: Path):
    lines = _log_three(tmp_path / "plain", None)
    assert " WARNING ddsmc.test: neighbour 1 stale" in lines[1] and not lines[1].startswith("<")
    # A JOURNAL_STREAM that names another stream (stderr redirected to a file by the operator) is not the journal.
    other = tmp_path / "other"
    other.touch()
    with open(other) as fh:
        env = _journal_env(fh)
    lines = _log_three(tmp_path / "redirected", env)
    assert not lines[1].startswith("<")


def test_stream_detection_and_levels(tmp_path: Path):
    with open(tmp_path / "f", "w") as fh:
        assert not stream_is_journal(fh, {})
        assert not stream_is_journal(fh, {"JOURNAL_STREAM": "garbage"})
        assert stream_is_journal(fh, _journal_env(fh))
    assert [syslog_priority(lv) for lv in (logging.CRITICAL, logging.ERROR, logging.WARNING, logging.INFO,
                                           logging.DEBUG)] == [2, 3, 4, 6, 7]


def test_cli_logs_with_priorities_on_the_journal_stream():
    """The CLI's logging set-up in a child process whose stderr is the journal stream (a pipe stands in)."""
    r, w = os.pipe()
    st = os.fstat(w)
    env = {**os.environ, "JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"}
    code = ("import logging, sys; from agent.commands.flight import _logging; _logging('info'); "
            "logging.getLogger('ddsmc.leader').warning('swarm not up')")
    proc = subprocess.run([sys.executable, "-c", code], stderr=w, env=env, timeout=60)
    os.close(w)
    with os.fdopen(r) as fh:
        out = fh.read()
    assert proc.returncode == 0
    from agent.version import version

    # The first line says which build is running (info), then the warning.
    assert out.splitlines() == [f"<6>ddsmc: ddsmc {version()}", "<4>ddsmc.leader: swarm not up"]
