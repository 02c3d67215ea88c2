"""SIGTERM in formation flight: the agent process zeroes its setpoint, stops offboard (the vehicle
goes to Hold), exits 0, and the vehicle is left hovering, not flying on at the last velocity."""

from __future__ import annotations

import asyncio
import signal
import subprocess
import sys
import time

import pytest

from agent.config import ZenohSpec, dump_config
from agent.demo import ROOT, agent_config, free_port_block
from agent.leader import LeaderCore, run_leader
from agent.runtime.types import CommandKind
from agent.scenario import parse_scenario
from sitl.launcher import Launcher, VehicleSpec

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(90)]


def test_sigterm_in_formation_holds_and_exits_cleanly(tmp_path):
    scn = parse_scenario({"name": "one", "duration_s": 60,
                          "leader": {"trajectory": {"type": "line", "speed_mps": 2.0, "altitude_m": 5}},
                          "drones": [{"id": 1, "offset_m": [0, -2, 0], "start_m": [0, -2, 0], "sees_leader": True}]})
    scn_path = tmp_path / "scn.yaml"
    import yaml

    scn_path.write_text(yaml.safe_dump(scn.model_dump(mode="json", exclude_none=True)))
    mav, zb = free_port_block(1, udp=True), free_port_block(2)
    launcher = Launcher([VehicleSpec(1, (0.0, -2.0, 0.0))], base_port=mav).start()
    cfg = tmp_path / "drone-1.yaml"
    cfg.write_text(dump_config(agent_config(scn_path, 1, "sig", launcher.url_of(1), zb, [], 50.0)))
    log = open(tmp_path / "agent.log", "wb")  # noqa: SIM115
    proc = subprocess.Popen([sys.executable, "-m", "agent.cli", "agent", "--config", str(cfg)],
                            stdout=log, stderr=subprocess.STDOUT, cwd=str(ROOT))
    stop = asyncio.Event()
    seen: dict[str, float] = {}

    def on_tick(core: LeaderCore, now: float) -> None:
        if core.mode is CommandKind.START and core.trajectory_t(now) > 4.0 and "term" not in seen:
            seen["term"] = now
            proc.send_signal(signal.SIGTERM)
        if "term" in seen and proc.poll() is not None:
            stop.set()

    try:
        asyncio.run(run_leader(scn, "sig", ZenohSpec(listen=[f"tcp/127.0.0.1:{zb}"]), on_tick=on_tick, stop=stop,
                               up_timeout_s=40))
        assert "term" in seen, "never reached formation"
        assert proc.wait(10) == 0
        st = launcher.state(1)
        assert st["mode"] == "HOLD" and st["armed"]
        p0 = st["swarm_ned"]
        time.sleep(1.5)                 # nobody streams the 2 m/s formation velocity any more
        p1 = launcher.state(1)["swarm_ned"]
        assert abs(p1[0] - p0[0]) < 0.5, (p0, p1)
        text = (tmp_path / "agent.log").read_text()
        assert "shutdown requested: hold" in text
    finally:
        if proc.poll() is None:
            proc.kill()
        launcher.stop()
