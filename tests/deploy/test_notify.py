"""sd_notify against a real unix datagram socket standing in for systemd."""

from __future__ import annotations

import os
import socket
import uuid
from pathlib import Path

import pytest

from agent.io.notify import SystemdNotifier, format_message, parse_notify_address, watchdog_interval_s


@pytest.fixture
def fake_systemd(tmp_path: Path):
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(1.0)
    yield str(path), sock
    sock.close()


def _recv_all(sock: socket.socket) -> list[bytes]:
    out = []
    sock.settimeout(0.2)
    try:
        while True:
            out.append(sock.recv(4096))
    except TimeoutError:
        return out


def test_datagrams_for_each_call(fake_systemd):
    path, sock = fake_systemd
    n = SystemdNotifier({"NOTIFY_SOCKET": path})
    assert n.enabled
    assert n.ready()
    assert n.status("connecting to autopilot")
    assert n.watchdog()
    assert n.stopping()
    n.close()
    assert _recv_all(sock) == [b"READY=1\n", b"STATUS=connecting to autopilot\n", b"WATCHDOG=1\n", b"STOPPING=1\n"]


def test_ready_with_status_is_one_datagram(fake_systemd):
    path, sock = fake_systemd
    with SystemdNotifier({"NOTIFY_SOCKET": path}) as n:
        n.ready("flying")
    assert _recv_all(sock) == [b"READY=1\nSTATUS=flying\n"]


def test_abstract_socket():
    name = f"ddsmc-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    try:
        with SystemdNotifier({"NOTIFY_SOCKET": "@" + name}) as n:
            assert n.watchdog()
        sock.settimeout(1.0)
        assert sock.recv(100) == b"WATCHDOG=1\n"
    finally:
        sock.close()


def test_noop_without_notify_socket():
    n = SystemdNotifier({})
    assert not n.enabled
    assert not n.ready() and not n.watchdog() and not n.status("x") and not n.stopping()
    assert n.watchdog_interval_s() is None


def test_missing_socket_never_raises_and_logs_once(tmp_path, caplog):
    n = SystemdNotifier({"NOTIFY_SOCKET": str(tmp_path / "nobody-listens")})
    with caplog.at_level("WARNING"):
        for _ in range(50):
            assert n.watchdog() is False
    assert len([r for r in caplog.records if "notification failed" in r.message]) == 1
    assert n.failures == 50 and n.enabled


def test_a_failed_send_is_retried_not_latched_off(tmp_path, caplog):
    """One OSError on the notify socket used to turn notifications off for good: systemd's watchdog then
    killed the flying agent. The socket comes back: so do the pings."""
    path = tmp_path / "notify.sock"
    n = SystemdNotifier({"NOTIFY_SOCKET": str(path)})
    with caplog.at_level("WARNING"):
        assert n.status("before systemd listens") is False
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        sock.bind(str(path))
        try:
            assert n.status("flying") is True
            assert _recv_all(sock) == [b"STATUS=flying\n"]
        finally:
            sock.close()
            n.close()
    assert "work again after 1 failures" in caplog.text


def test_unsupported_address_is_disabled(caplog):
    with caplog.at_level("WARNING"):
        n = SystemdNotifier({"NOTIFY_SOCKET": "vsock:2:1234"})
    assert not n.enabled and not n.ready()
    assert "not a unix socket" in caplog.text


def test_parse_address():
    assert parse_notify_address("/run/systemd/notify") == "/run/systemd/notify"
    assert parse_notify_address("@abc") == b"\0abc"
    assert parse_notify_address("@") is None
    assert parse_notify_address("relative/path") is None


def test_watchdog_interval():
    me = os.getpid()
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000"}) == pytest.approx(1.0)
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(me)}) == pytest.approx(1.0)
    # Armed for another process (e.g. our parent): not ours to ping.
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(me + 1)}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "0"}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "junk"}) is None
    assert watchdog_interval_s({}) is None
    n = SystemdNotifier({"WATCHDOG_USEC": "500000"})
    assert n.watchdog_interval_s() == pytest.approx(0.25)


def test_newlines_in_status_cannot_inject_keys():
    assert format_message({"STATUS": "a\nREADY=1"}) == b"STATUS=a READY=1\n"


def test_watchdog_pings_are_rate_limited(fake_systemd):
    path, sock = fake_systemd
    now = [100.0]
    # WatchdogSec=2s -> ping every 1 s advised; at most one ping per 0.5 s is sent.
    n = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"}, clock=lambda: now[0])
    sent = []
    for _ in range(100):  # 2 s of a 50 Hz control loop
        sent.append(n.watchdog())
        now[0] += 0.02
    n.close()
    assert sum(sent) == 4  # t = 0, 0.5, 1.0, 1.5
    assert _recv_all(sock) == [b"WATCHDOG=1\n"] * 4
