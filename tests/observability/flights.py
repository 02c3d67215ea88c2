"""Flights for the observability tests: the stepped agent harness (real AgentCores, simulated
vehicles) with every controller wrapped in a RecordingController, logging into FLIGHT_DIR."""

from __future__ import annotations

import time
from pathlib import Path

from agent.control.trajectory import LeaderTrajectory
from agent.io.flight_log import FlightLogger, RecordingController
from agent.runtime.types import CommandKind
from agent.scenario import load_scenario
from tests.agent.stepped import SteppedSwarm

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "configs/experiments/paper-gust-7.yaml"
WALL0 = 1_800_000_000.0
"""Fake wall clock at the harness's monotonic 100 s (the harness has no wall clock)."""


class LoggedSwarm:
    def __init__(self, flight_dir: Path, flight_id: str = "test-flight", rrd: bool | None = None,
                 traj: LeaderTrajectory | None = None, pace_s: float = 0.0, **logger_kw: object) -> None:
        """pace_s: wall time to sleep per step (the harness runs far faster than real time; tests of
        writer-side behaviour such as rotation need the writer to keep up as it does at 50 Hz)."""
        self.pace_s = pace_s
        self.truth: list[tuple[float, float]] = []
        """(formation time, true formation error) after every step once the trajectory started."""
        scn = load_scenario(PAPER)
        self.swarm = SteppedSwarm(scn, traj=traj or LeaderTrajectory(kind="circle", altitude_m=10, speed_mps=1.0,
                                                                      radius_m=20))
        self.loggers: dict[int, FlightLogger] = {}
        for i, core in self.swarm.cores.items():
            lg = FlightLogger(flight_dir, i, flight_id, rrd=rrd, neighbours=tuple(core.s.neighbours),
                              clock=lambda: self.swarm.now, wall=lambda: self.wall(), **logger_kw)  # type: ignore[arg-type]
            core.controller = RecordingController(core.controller, lg)
            self.loggers[i] = lg

    def wall(self, now: float | None = None) -> float:
        return WALL0 + ((self.swarm.now if now is None else now) - 100.0)

    def step(self) -> None:
        s = self.swarm
        now, wall = s.now, self.wall()
        for core in s.cores.values():
            core.controller.set_time(now, wall)  # type: ignore[attr-defined]
        s.step()
        for i, core in s.cores.items():
            self.loggers[i].log_tick(now, s.outputs[i], core, wall)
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
