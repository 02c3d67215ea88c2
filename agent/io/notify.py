"""systemd's sd_notify protocol, spoken directly over the NOTIFY_SOCKET unix datagram socket.

Why not libsystemd or the `sdnotify` package: the protocol is one `sendto` of `KEY=VALUE\\n` lines, and
doing it here lets us support abstract sockets, WATCHDOG_PID and "never raise" exactly as the agent
needs. Under `Type=notify` systemd waits for READY=1 before it considers the unit started, and with
`WatchdogSec=` it kills and restarts the unit when WATCHDOG=1 stops arriving: the agent calls
`watchdog()` from its control loop, so a frozen loop (not just a dead process) trips the watchdog.

Outside systemd (NOTIFY_SOCKET unset: a developer's shell, the tests, the SITL demo) every call is a
cheap no-op. A failing send never raises: it is logged once per run of failures, the socket is
reopened and the next call tries again (a notifier that latched off after one OSError would let
systemd's watchdog kill a healthy, flying agent). Telling systemd about our health must never take
the flight loop down.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import time
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)


def parse_notify_address(value: str) -> str | bytes | None:
    """The `sendto` address for a NOTIFY_SOCKET value, or None if it is not one we can use.

    `/path` is a filesystem socket; `@name` is a Linux abstract socket, whose address starts with a
    NUL byte. Anything else (e.g. `vsock:` addresses used by VMs) is not supported here.
    """
    if value.startswith("/"):
        return value
    if value.startswith("@") and len(value) > 1:
        return b"\0" + value[1:].encode()
    return None


def watchdog_interval_s(environ: Mapping[str, str] | None = None, pid: int | None = None) -> float | None:
    """Half of the systemd watchdog period in seconds, or None when no watchdog is armed for us.

    systemd sets WATCHDOG_USEC (the period) and, when the watchdog is meant for one process only,
    WATCHDOG_PID. A WATCHDOG_PID naming another process means the watchdog is not ours (e.g. we were
    forked by the main process). Pinging at half the period is what sd_watchdog_enabled(3) advises, so
    one late loop iteration does not get the unit killed.
    """
    env = os.environ if environ is None else environ
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    try:
        period_us = int(usec)
    except ValueError:
        return None
    if period_us <= 0:
        return None
    wpid = env.get("WATCHDOG_PID")
    if wpid:
        try:
            if int(wpid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    return period_us / 2e6


def format_message(fields: Mapping[str, str | int]) -> bytes:
    """`KEY=VALUE` lines; newlines inside a value would start a new (bogus) key, so they are flattened."""
    lines = []
    for key, value in fields.items():
        text = str(value).replace("\n", " ")
        lines.append(f"{key}={text}")
    return ("\n".join(lines) + "\n").encode()


class SystemdNotifier:
    """sd_notify for the agent: ready(), watchdog(), status(text), stopping().

    Built from the environment once; `enabled` is False outside a `Type=notify` unit. All methods return
    True when a datagram was sent, and never raise.
    """

    def __init__(self, environ: Mapping[str, str] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        env = os.environ if environ is None else environ
        self._clock = clock
        self._last_ping: float | None = None
        raw = env.get("NOTIFY_SOCKET", "")
        self._address = parse_notify_address(raw) if raw else None
        self._watchdog_s = watchdog_interval_s(env)
        self._sock: socket.socket | None = None
        self.failures = 0
        """Sends that failed (each is retried by the next call)."""
        self._failing = False
        if raw and self._address is None:
            log.warning("NOTIFY_SOCKET=%r is not a unix socket address; systemd notifications disabled", raw)

    @property
    def enabled(self) -> bool:
        return self._address is not None

    def watchdog_interval_s(self) -> float | None:
        """How often to call watchdog() (half the WatchdogSec period), or None if no watchdog is armed."""
        return self._watchdog_s

    def notify(self, **fields: str | int) -> bool:
        """Send one datagram with the given fields (e.g. notify(READY=1, STATUS="flying"))."""
        if self._address is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                # A full or stuck receiver must not block the control loop.
                self._sock.setblocking(False)
            self._sock.sendto(format_message(fields), self._address)
        except OSError as exc:
            # Logged once per run of failures (not at the watchdog rate); the socket is reopened and
            # the next call retries.
            self.failures += 1
            if not self._failing:
                log.warning("systemd notification failed (%s); retrying on every call", exc)
            self._failing = True
            self.close()
            return False
        if self._failing:
            log.warning("systemd notifications work again after %d failures", self.failures)
            self._failing = False
        return True

    def ready(self, status: str | None = None) -> bool:
        fields: dict[str, str | int] = {"READY": 1}
        if status:
            fields["STATUS"] = status
        return self.notify(**fields)

    def watchdog(self) -> bool:
        """Ping the watchdog; calls closer together than min_ping_interval_s are dropped (return False).

        The agent calls this on every control tick that ran, late or not (50 Hz): the watchdog means
        "the loop makes progress", not "the loop is fast" (stalls have their own thread,
        agent/io/realtime.py). systemd only needs one ping per half period, and a datagram per tick
        would be pure overhead on a small companion computer.
        """
        now = self._clock()
        if self._last_ping is not None and now - self._last_ping < self.min_ping_interval_s():
            return False
        sent = self.notify(WATCHDOG=1)
        if sent:
            self._last_ping = now
        return sent

    def min_ping_interval_s(self) -> float:
        # A quarter of the period (half of the advised ping interval): one late ping still fits twice.
        return self._watchdog_s / 2 if self._watchdog_s is not None else 0.5

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text)

    def stopping(self, status: str | None = None) -> bool:
        fields: dict[str, str | int] = {"STOPPING": 1}
        if status:
            fields["STATUS"] = status
        return self.notify(**fields)

    def close(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None

    def __enter__(self) -> SystemdNotifier:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
