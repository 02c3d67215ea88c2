"""The catalogue's records: a fault's plan (what to inject, when, what counts as passing), what the
runner samples, what it concludes, and the table it prints. sitl/chaos/runner.py flies and judges them;
sitl/chaos/catalogue.py lists the faults."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.commands.swarm import GroundSession
from agent.config import SafetySpec
from agent.leader import LeaderCore
from agent.runtime.types import Phase
from sitl.launcher import Launcher
from sitl.modes import FlightMode
from sitl.scenario import Scenario
from sitl.stack import StackFlight

HOLD_BEFORE_LAND_S = 6.0
"""Shorter than the 30 s default so the LAND layer shows within a chaos flight."""
COM_OF_LOSS_T = 1.0
STALE_SETPOINT_MARGIN_S = 0.1
"""One telemetry/physics period on top of COM_OF_LOSS_T for sampling."""
MIN_SEPARATION_M = SafetySpec().min_separation_m
KEEPOUT_M = MIN_SEPARATION_M + SafetySpec().separation_margin_m
"""The separation guard keeps every drone this far from another (min_separation_m + separation_margin_m)."""

@dataclass
class Sample:
    t: float
    """Formation time (s since START)."""
    wall: float
    p: np.ndarray
    """(n, 3) true positions, swarm frame."""
    modes: list[FlightMode]
    sp_velocity: list[tuple[float, float, float] | None]
    sp_age: list[float]
    """Sim seconds since the vehicle last received an offboard setpoint (inf: never)."""
    p0: np.ndarray
    d: np.ndarray
    phases: dict[int, Phase]


@dataclass
class Flight:
    """Everything a fault's inject/clear hooks may touch: the stack flight, its stub vehicles (fault
    hooks: launcher.set_fault / kill / set_wind), the agents, their chaos files, the leader's publisher."""

    stack: StackFlight
    launcher: Launcher
    leader_publishing: bool = True
    background: list[Any] = field(default_factory=list)
    """Objects with .stop() started by faults (foreign publishers), stopped at the end."""
    leader: LeaderCore | None = None  # the leader loop's core, once up: operator requests go to it
    ground: list[GroundSession] = field(default_factory=list)
    """`ddsmc swarm` sessions a fault ran (what each drone did with the ground's command)."""

    @property
    def scenario(self) -> Scenario:
        return self.stack.scenario

    @property
    def swarm(self) -> str:
        return self.stack.swarm

    @property
    def out(self) -> Path:
        return self.stack.out

    @property
    def leader_endpoint(self) -> str:
        return self.stack.leader_endpoint

    def set_chaos(self, drone: int, **spec: Any) -> None:
        self.stack.set_chaos(drone, **spec)

    def start_agent(self, drone: int) -> None:
        self.stack.agents[drone].start()

    def kill_agent(self, drone: int) -> None:
        self.stack.agents[drone].kill()

    def silence_leader(self) -> None:
        """Every leader and command message stops (the leader process is gone, as far as the swarm can tell)."""
        self.leader_publishing = False


Hook = Callable[[Flight], None]
Setup = Callable[[StackFlight], Callable[[], None]]


class ChaosSkipError(Exception):
    """A fault's setup cannot run on this host (e.g. mount not permitted): the row is skipped, with the reason."""


@dataclass(frozen=True)
class FaultPlan:
    """One fault in a flight: when (formation time), how long, and what counts as passing."""

    name: str
    expected: str
    inject: Hook
    clear: Hook | None = None
    target: int | None = None
    """The drone the fault hits (None: the whole swarm); excluded from the healthy-drone error."""
    start_s: float = 6.0
    """Formation flight before the fault (after START, or after the previous fault's window)."""
    duration_s: float = 6.0
    after_s: float = 6.0
    """Formation flight after the fault is cleared, before the next fault or LAND."""
    safe: tuple[int, ...] = ()
    """Drones that must reach a safe state (hold/land, or a ~zero setpoint) ..."""
    safe_within_s: float | None = None
    """... this soon after the fault starts."""
    final_phase: dict[int, frozenset[Phase]] = field(default_factory=dict)
    """Reported phase required at the end of the window (e.g. re-joined: FORMATION)."""
    max_healthy_error_m: float = 1.0
    healthy: tuple[int, ...] | None = None
    """Drones whose formation error is reported (None: all but the target; (): none, e.g. leader lost)."""
    ends_flight: bool = False
    """The swarm lands by itself (leader gone): the runner waits for LANDED instead of sending LAND."""
    reparented: tuple[int, ...] = ()
    reparent_within_s: float | None = None
    """Drones that must fly a re-planned graph (their log's "graph epoch N") this soon after the fault starts."""
    recover_below_m: float | None = None
    recover_within_s: float | None = None
    """The healthy drones' error must be below recover_below_m, for good, this soon after the fault starts ..."""
    recover_after_keepout_s: float | None = None
    """... or, if later, this soon after every healthy drone's way to its slot (true position to slot) is
    clear of the target's keep-out (KEEPOUT_M around its true position): until then the guard must keep
    that drone off its slot, so no error bound can hold there (docs/decisions/0104)."""
    prepare: Hook | None = None
    """Run at the start of the lead-in, start_s before the injection (e.g. the operator's HOLD)."""
    detect_within_s: float | None = None
    """The first failsafe/phase change (as `detect_s`) must come this soon after the injection."""
    target_moved_max_m: float | None = None
    """The target's true position may move at most this far from where it was at the injection,
    until the fault is cleared (a drone that must hold, not chase a lie)."""
    final_mode: dict[int, frozenset[FlightMode]] = field(default_factory=dict)
    """PX4 mode required at the end of the window (e.g. the pilot's POSCTL: the agent did not take it back)."""
    max_formation_entries: int | None = None
    """The target may enter FORMATION at most this often in the window (its agent log)."""
    flight_log: bool = False
    """The agents write flight logs (and so the diag stream) in this fault's flight; off otherwise (CPU)."""
    setup: Setup | None = None
    """Run before the agents start (e.g. mount the target's log directory); returns the teardown, run
    after they stopped. Raises ChaosSkipError where the host cannot do it: the row is reported skipped."""
    ground_acted_within_s: float | None = None
    """Every drone must show the ground command's phase this soon after the ground tool first sent it."""
    diag_warning: str | None = None
    """The target's diag stream must carry a warning containing this, in exactly one run in the window,
    gone again by the window's end."""
    setpoints_within_mps: float | None = None
    """Every offboard setpoint a vehicle flies in the window is finite, horizontally within this."""
    spares: int = 0
    """Spares the flight carries (sitl/scenario.py with_spares: ids after the crew's, on the ground)."""
    hears_at_end: dict[int, int] = field(default_factory=dict)
    """drone -> a drone it must hear in the last graph it adopted (a spare in a departed drone's place) ..."""
    join_within_s: float | None = None
    """... this soon after the fault starts (the first graph in which it does)."""


@dataclass
class FaultResult:
    name: str
    expected: str
    observed: str
    detect_s: float | None
    safe_s: float | None
    healthy_error_mean_m: float | None
    healthy_error_max_m: float | None
    min_separation_m: float
    max_stale_setpoint_s: float
    passed: bool
    reasons: list[str]
    reparent_s: float | None = None
    recover_s: float | None = None
    """Fault start -> the last `reparented` drone flies its new graph; -> the error is below recover_below_m."""
    target_moved_m: float | None = None
    """How far the target's true position moved from the injection until the clear."""
    skipped: str | None = None
    """Why the row did not fly (ChaosSkipError); never counted as passed."""
    join_s: float | None = None
    """Fault start -> the last `hears_at_end` drone first hears the drone it must (a spare in its place)."""
    keepout_clear_s: float | None = None
    """Fault start -> the last instant a healthy drone's way to its slot crossed the target's keep-out (None: never)."""

    def row(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("name", "expected", "observed", "detect_s", "safe_s",
                                               "healthy_error_mean_m", "healthy_error_max_m", "min_separation_m",
                                               "max_stale_setpoint_s", "passed", "reasons", "reparent_s",
                                               "recover_s", "target_moved_m", "skipped", "join_s",
                                               "keepout_clear_s")}


def fmt_s(v: float | None) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.2f}"


def print_results(results: list[FaultResult]) -> None:
    """The catalogue's table: one row per fault, its figures and verdict."""
    from rich.console import Console
    from rich.table import Table

    tab = Table(title=f"fault catalogue (min separation {MIN_SEPARATION_M:.1f} m, stale setpoint <= COM_OF_LOSS_T)",
                show_lines=True)
    for col in ("fault", "expected", "observed", "detect (s)", "safe (s)", "re-parented / recovered (s)",
                "healthy err mean/max (m)", "min sep (m)", "max sp age (s)", "target moved (m)", "result"):
        tab.add_column(col, overflow="fold")
    for r in results:
        tab.add_row(r.name, r.expected, r.observed, fmt_s(r.detect_s), fmt_s(r.safe_s),
                    f"{fmt_s(r.reparent_s)} / {fmt_s(r.recover_s)}" + (f" / in {fmt_s(r.join_s)}" if r.join_s else ""),
                    f"{fmt_s(r.healthy_error_mean_m)} / {fmt_s(r.healthy_error_max_m)}", fmt_s(r.min_separation_m),
                    fmt_s(r.max_stale_setpoint_s), fmt_s(r.target_moved_m),
                    "[green]pass[/]" if r.passed else f"[yellow]SKIPPED[/]: {r.skipped}" if r.skipped
                    else f"[red]FAIL[/]: {'; '.join(r.reasons)}")
    Console(width=220).print(tab)
