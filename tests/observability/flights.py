"""Flights for the observability tests: the stepped agent harness (real AgentCores, simulated
vehicles), every drone's tick records into its FlightLog in FLIGHT_DIR, as the agent does."""

from __future__ import annotations

import time
from pathlib import Path

from agent.control.trajectory import LeaderTrajectory
from agent.io.flight_log import FlightLog
from agent.runtime.core import AgentCore
from agent.runtime.types import CommandKind
from agent.scenario import Scenario, load_scenario
from tests.agent.stepped import SteppedSwarm

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "configs/experiments/paper-gust-7.yaml"
WALL0 = 1_800_000_000.0
"""Fake wall clock at the harness's monotonic 100 s (the harness has no wall clock)."""
CIRCLE = LeaderTrajectory(kind="circle", altitude_m=10, speed_mps=1.0, radius_m=20)


def wall_of(now: float) -> float:
    return WALL0 + (now - 100.0)


def open_log(flight_dir: Path, core: AgentCore, flight_id: str, **kw: object) -> FlightLog:
    """A drone's FlightLog as the agent opens it (its controller and state in the first header)."""
    return FlightLog(flight_dir, core.s.drone_id, flight_id, core.controller_info(), core.controller_snapshot(),
                     neighbours=core.s.neighbours, **kw)  # type: ignore[arg-type]


class LoggedSwarm:
    def __init__(self, flight_dir: Path, flight_id: str = "test-flight", rrd: bool | None = None,
                 traj: LeaderTrajectory | None = None, pace_s: float = 0.0, scn: Scenario | None = None,
                 **logger_kw: object) -> None:
        """pace_s: wall time to sleep per step (the harness runs far faster than real time; tests of
        writer-side behaviour such as rotation need the writer to keep up as it does at 50 Hz)."""
        self.pace_s = pace_s
        self.truth: list[tuple[float, float]] = []
        """(formation time, true formation error) after every step once the trajectory started."""
        self.swarm = SteppedSwarm(scn or load_scenario(PAPER), traj=traj or CIRCLE, wall=wall_of)
        self.loggers = {i: open_log(flight_dir, core, flight_id, rrd=rrd, clock=lambda: self.swarm.now,
                                    wall=lambda: wall_of(self.swarm.now), **logger_kw)
                        for i, core in self.swarm.cores.items()}

    def step(self) -> None:
        s = self.swarm
        now = s.now
        for i, lg in self.loggers.items():
            if lg.wants_snapshot():  # between two ticks, as the agent's loop hands it over
                lg.snapshot(now, wall_of(now), s.cores[i].controller_snapshot())
        s.step()
        for i, lg in self.loggers.items():
            lg.put(s.outputs[i])
        if s.t0 is not None:
            self.truth.append((now - s.t0, s.error()))  # vehicles as they were during tick `now`
        if self.pace_s:
            time.sleep(self.pace_s)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.swarm.dt)):
            self.step()

    def fly(self, formation_s: float) -> None:
        s = self.swarm
        self.run(0.5)
        s.command(CommandKind.TAKEOFF)
        while not all(p.name == "HOVER" for p in s.phases().values()):
            self.step()
        s.command(CommandKind.START)
        s.t0 = s.now
        self.run(formation_s)

    def close(self) -> None:
        for lg in self.loggers.values():
            lg.close()


def in_formation(scn: Scenario | None = None) -> SteppedSwarm:
    """A stepped swarm already flying in formation (nothing logged on the way there)."""
    s = SteppedSwarm(scn or load_scenario(PAPER), traj=CIRCLE, wall=wall_of)
    s.fly_to_formation()
    return s
