"""The leader under a fake systemd (Type=notify, WatchdogSec): READY once Zenoh is up, WATCHDOG from its
publisher loop, STATUS on the swarm mode, STOPPING at the end; a frozen loop stops the pings."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import socket
import threading
import time
from pathlib import Path

import pytest

from agent.config import ZenohSpec
from agent.io.notify import SystemdNotifier
from agent.leader import LeaderCore, run_leader
from agent.runtime.types import Phase, StateMsg
from agent.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def notify_socket(tmp_path: Path):
    path = tmp_path / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(0.05)
    got: list[tuple[float, str]] = []
    done = threading.Event()

    def read() -> None:  # a reader as systemd is: the datagram queue is only ~10 deep
        while not done.is_set():
            with contextlib.suppress(TimeoutError):
                got.append((time.monotonic(), sock.recv(4096).decode()))

    th = threading.Thread(target=read, daemon=True)
    th.start()
    yield path, got
    done.set()
    th.join()
    sock.close()


class RecordingNotifier(SystemdNotifier):
    """Also notes when each watchdog ping was sent (the reader thread's receive times lag under load)."""

    sent_pings: list[float]

    def watchdog(self) -> bool:
        sent = super().watchdog()
        if sent:
            self.sent_pings.append(time.monotonic())
        return sent


def test_leader_notifies_and_stops_pinging_when_frozen(notify_socket):
    path, msgs = notify_socket
    scn = load_scenario(REPO / "configs/field/swarm.yaml")
    notifier = RecordingNotifier({"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "400000"})
    notifier.sent_pings = []
    spec = ZenohSpec(listen=[f"tcp/127.0.0.1:{_free_tcp_port()}"])
    frozen: list[float] = []

    def tick(core: LeaderCore, now: float) -> None:
        for i in core.ids:  # every drone READY: the leader sends TAKEOFF only then
            core.on_state(StateMsg(i, 1, time.time(), (0, 0, 0), (0, 0, 0), Phase.READY, 255, True, False))
        if not frozen and now - start > 1.0:
            frozen.append(time.monotonic())
            time.sleep(0.6)  # the publisher loop stalls: longer than the 0.4 s watchdog period
            frozen.append(time.monotonic())

    async def main() -> dict:
        stop = asyncio.Event()
        asyncio.get_running_loop().call_later(2.0, stop.set)
        return await run_leader(scn, "notifytest", spec, stop=stop, on_tick=tick, notifier=notifier)

    start = time.monotonic()
    asyncio.run(main())
    time.sleep(0.2)
    texts = [m for _, m in msgs]
    assert texts[0].startswith("READY=1") and "waiting for 3 drones" in texts[0]
    assert any(m.startswith("STATUS=swarm TAKEOFF") for m in texts)
    assert texts[-1].startswith("STOPPING=1")
    assert len([m for m in texts if m == "WATCHDOG=1\n"]) == len(notifier.sent_pings) >= 5
    pings = notifier.sent_pings
    # No ping while the loop was frozen: systemd would kill it after WatchdogSec.
    assert not [t for t in pings if frozen[0] < t < frozen[1]]
    gaps = [b - a for a, b in itertools.pairwise(pings)]
    assert max(gaps) > 0.55
