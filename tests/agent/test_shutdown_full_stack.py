"""SIGTERM in formation flight: the agent process zeroes its setpoint, stops offboard (the vehicle
goes to Hold), exits 0, and the vehicle is left hovering, not flying on at the last velocity."""

from __future__ import annotations

import asyncio
import signal
import time

import pytest

from agent.leader import LeaderCore
from agent.runtime.types import CommandKind
from sitl.scenario import parse_scenario
from sitl.stack import StackFlight
from sitl.vehicles import StubVehicles

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(90)]


def test_sigterm_in_formation_holds_and_exits_cleanly(tmp_path):
    scn = parse_scenario({"name": "one", "duration_s": 60,
                          "leader": {"trajectory": {"type": "line", "speed_mps": 2.0, "altitude_m": 5}},
                          "drones": [{"id": 1, "offset_m": [0, -2, 0], "start_m": [0, -2, 0], "sees_leader": True}]})
    vehicles = StubVehicles(scn, seed=1, wind=False, estimate=False)  # calm, exact: only the agent moves it
    stop = asyncio.Event()
    seen: dict[str, float] = {}
    with StackFlight(scn, tmp_path, vehicles=vehicles, swarm="sig", flight_log=False) as flight:
        agent = flight.agents[1]

        def on_tick(core: LeaderCore, now: float) -> None:
            if core.mode is CommandKind.START and core.trajectory_t(now) > 4.0 and "term" not in seen:
                seen["term"] = now
                agent.send_signal(signal.SIGTERM)
            if "term" in seen and not agent.running:
                stop.set()

        asyncio.run(flight.fly(on_tick, stop=stop, up_timeout_s=40))
        assert "term" in seen, "never reached formation"
        assert agent.wait(time.monotonic() + 10) == 0
        st = vehicles.launcher.state(1)
        assert st["mode"] == "HOLD" and st["armed"]
        p0 = st["swarm_ned"]
        time.sleep(1.5)                 # nobody streams the 2 m/s formation velocity any more
        p1 = vehicles.launcher.state(1)["swarm_ned"]
        # PX4 brakes over about a second (its 0.55 s velocity loop): well short of the 3 m that flying
        # on at 2 m/s would cover.
        assert abs(p1[0] - p0[0]) < 1.0, (p0, p1)
        text = agent.log_path.read_text()
        assert "shutdown requested: hold" in text
