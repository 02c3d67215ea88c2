"""The real agent process under a fake systemd: READY=1, STATUS=…, WATCHDOG=1 …, then STOPPING=1 on SIGTERM.

The agent flies nothing here (auto_takeoff off): it connects to one SITL stub vehicle, waits for a
command, and must keep its watchdog fed from the control loop until systemd (SIGTERM) stops it.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]

pytest.importorskip("agent.app", reason="agent/app.py (the flight agent) not present")

AGENT = """
import asyncio, logging, sys, time
from agent.app import run_agent
from agent.config import load_config
from agent.io.notify import SystemdNotifier
from agent.runtime.core import AgentCore
logging.basicConfig(level=logging.INFO)
if sys.argv[2] == "slow":
    # A throttled CPU: every tick takes longer than the 20 ms period (every tick overruns).
    tick = AgentCore.tick
    AgentCore.tick = lambda self, inputs: (time.sleep(0.025), tick(self, inputs))[1]
sys.exit(asyncio.run(run_agent(load_config(sys.argv[1]), notifier=SystemdNotifier())))
"""


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _drain(sock: socket.socket, until: float, out: list[str], stop_when=None) -> None:
    while time.monotonic() < until:
        sock.settimeout(max(0.01, until - time.monotonic()))
        try:
            out.append(sock.recv(4096).decode())
        except TimeoutError:
            return
        if stop_when is not None and stop_when(out):
            return


@pytest.mark.sitl
@pytest.mark.timeout(60)
@pytest.mark.parametrize("speed", ["normal", "slow"])
def test_agent_speaks_sd_notify(tmp_path: Path, speed: str):
    """`slow`: the watchdog means alive, not fast: an agent whose every tick overruns (thermal
    throttling, a flood on a neighbour key) still pings, or systemd would kill it in flight."""
    port = _free_udp_port()
    cfg = {
        "swarm": "notifytest", "drone_id": 1,
        "mavlink": {"url": f"udpin://0.0.0.0:{port}", "connect_timeout_s": 20},
        "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{_free_tcp_port()}"]},
        "formation": {"drones": [{"id": 1, "offset_m": [0, 0, 0], "sees_leader": True}]},
    }
    cfg_path = tmp_path / "drone-1.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    notify_path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify_path))
    env = {**os.environ, "NOTIFY_SOCKET": str(notify_path), "WATCHDOG_USEC": "2000000", "PYTHONUNBUFFERED": "1"}
    env.pop("WATCHDOG_PID", None)
    sitl = subprocess.Popen([sys.executable, "-m", "sitl", "--count", "1", "--base-port", str(port)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={k: v for k, v in env.items() if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC")})
    agent = None
    got: list[str] = []
    try:
        agent = subprocess.Popen([sys.executable, "-c", AGENT, str(cfg_path), speed], cwd=REPO, env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        _drain(sock, time.monotonic() + 30, got, lambda out: any("READY=1" in m for m in out))
        assert any("READY=1" in m for m in got), f"no READY=1; got {got}"
        ready_at = time.monotonic()
        _drain(sock, ready_at + 2.5, got)  # 2.5 s of control loop
        agent.send_signal(signal.SIGTERM)
        _drain(sock, time.monotonic() + 15, got, lambda out: any("STOPPING=1" in m for m in out))
        rc = agent.wait(timeout=20)
        output = agent.stdout.read() if agent.stdout else ""
        assert rc == 0, output
    finally:
        for p in (agent, sitl):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT if p is sitl else signal.SIGKILL)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        sock.close()

    first = {key: next((k for k, m in enumerate(got) if key in m), None)
             for key in ("READY=1", "STATUS=", "WATCHDOG=1", "STOPPING=1")}
    assert None not in first.values(), got
    assert first["READY=1"] < first["WATCHDOG=1"] < first["STOPPING=1"], got
    after_ready = got[first["READY=1"]:]
    assert any(m.startswith("STATUS=") for m in after_ready), got
    # WatchdogSec=2s: pings at least every second while the loop runs (rate limit: at most one per 0.5 s).
    pings = sum(1 for m in got if m == "WATCHDOG=1\n")
    assert 3 <= pings <= 8, got
    assert "STOPPING=1" in got[-1] or any("STOPPING=1" in m for m in got[-3:]), got
