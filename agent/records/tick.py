"""One tick, one record: what a drone's agent knew, decided and sent at one control tick.

`AgentCore.tick(inputs) -> TickRecord` is the agent's whole output. The I/O shell only carries it
out: the setpoint to MAVSDK, the state message and the diagnostics to Zenoh, the record itself to
the flight log, whose writer draws it into the .rrd; replay re-runs the controller from the logged
`control.inputs` and compares `control.output` field by field. Nothing reads the core's internals.

Every field is immutable and typed (tuples of floats, not arrays): a record can be kept, queued to
another thread and logged without a copy, and agent/records/codec.py writes and reads it by field
name and type. A new field is a new attribute with a default here; older logs then read with the
default, and every consumer that does not use it is untouched. Why one record: docs/decisions/0002.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from agent.runtime.failsafe import Level, Verdict
from agent.runtime.plausibility import Exclusion
from agent.runtime.state_machine import Action, Transition, VehicleStatus
from agent.runtime.types import Phase

Vec3 = tuple[float, float, float]
State = tuple[Vec3, Vec3]
"""(position, velocity), swarm-frame NED."""


@dataclass(frozen=True, slots=True)
class TickInputs:
    """The snapshot one tick runs on, besides what arrived since the last tick (AgentCore.on_*)."""

    now: float
    """Monotonic clock (s): every age and timeout is judged on it."""
    wall: float
    """Wall clock (s): the stamp of what this tick publishes (the only clock drones share)."""
    vehicle: VehicleStatus
    late_s: float = 0.0
    """How late the tick started against its deadline (the loop's jitter)."""
    battery_pct: float | None = None
    """The autopilot's newest battery report (None: none yet)."""
    log_problem: str | None = None
    """Why the flight log is not being written (a full disk), None when it is: a failsafe warning."""


@dataclass(frozen=True, slots=True)
class OwnSample:
    position: Vec3
    """Swarm frame, carried forward from its sample to the tick by the velocity (what the law used)."""
    velocity: Vec3
    position_t: float | None
    """Receipt of the newest position sample (monotonic; None before the first)."""
    velocity_t: float | None
    age_s: float | None
    """Age at the tick of the older of the two samples (None before both exist)."""


@dataclass(frozen=True, slots=True)
class HeardState:
    """A neighbour's or the leader's newest state as this drone holds it at the tick."""

    seq: int
    sent_t: float
    """The sender's wall-clock stamp."""
    recv_t: float
    """Receipt on this drone's monotonic clock."""
    age_s: float
    """Since receipt, at the tick: what staleness is judged on."""
    transit_s: float
    """Sender stamp to receipt where the clocks allow it (agent/runtime/neighbours.py), else 0."""
    position: Vec3
    """As received (the law uses it carried forward: control.inputs)."""
    velocity: Vec3
    fresh: bool
    """Within its timeout (and, for a neighbour, airborne): this tick uses it."""
    phase: Phase | None = None
    """A neighbour's reported flight state (None for the leader)."""
    hops_to_leader: int | None = None
    trajectory_t: float | None = None
    """The leader's trajectory time (None for a neighbour)."""


@dataclass(frozen=True, slots=True)
class ControlInputs:
    """Exactly what DroneController.step was given."""

    own: State
    neighbours: Mapping[int, State]
    """Fresh airborne neighbours, each carried forward to the tick."""
    leader: State | None
    """Carried forward to the tick; only for a drone that hears the leader."""
    offsets: Mapping[int, Vec3]


@dataclass(frozen=True, slots=True)
class LawDiagnostics:
    """The law's internals per channel (p_n, p_e, p_d, q_n, q_e, q_d); None where a law has none (the PD
    baseline). Names as in agent/control/ddsmc.py."""

    phi: tuple[float, ...] | None = None
    """The estimated pseudo-Jacobian Φ̂."""
    d_hat: tuple[float, ...] | None = None
    """The observer's lumped disturbance d̂."""
    s: tuple[float, ...] | None = None
    """The sliding surface."""
    u_sw: tuple[float, ...] | None = None
    """The switching term."""
    u_eq: tuple[float, ...] | None = None
    """The equivalent control."""
    phi_clamped: bool | None = None
    """Φ̂ (position row) sits at a bound of `phi_bounds`."""
    d_hat_clamped: bool | None = None
    """d̂ sits at the observer's limit `eso_limit` on some channel."""


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """The command with its diagnostics (MRS's ControlOutput)."""

    velocity: Vec3
    """The law's setpoint (before the separation guard); zeros when not valid."""
    valid: bool
    saturated: bool
    xi: tuple[float, ...]
    """The distributed formation errors ξ_p, ξ_q (6)."""
    diagnostics: LawDiagnostics


@dataclass(frozen=True, slots=True)
class ControlStep:
    n: int
    """The controller's step count (1, 2, ...): a gap in it is a gap in the log."""
    reset: bool
    """The controller was reset since its previous step (a fresh FORMATION entry)."""
    inputs: ControlInputs
    output: ControlOutput


@dataclass(frozen=True, slots=True)
class GuardOutcome:
    """What the last filter (agent/runtime/guard.py) did to the law's command."""

    separation_active: bool
    fence_active: bool
    limited: bool
    closest_m: float
    """Distance to the closest other drone considered (inf if none)."""


@dataclass(frozen=True, slots=True)
class Failsafe:
    verdict: Verdict
    """What this tick's inputs allow (OK, HOLD, LAND)."""
    reason: str
    level: Level
    """The failsafe layer after the tick."""
    cause: str
    """Why the drone is in `level`."""
    previous_level: Level
    """The layer before the tick: a change is level != previous_level."""
    warnings: tuple[str, ...] = ()
    """Causes that do not act yet (battery low, no battery reading): agent/runtime/ladder.py."""


@dataclass(frozen=True, slots=True)
class TickRecord:
    drone_id: int
    seq: int
    """Tick number (1, 2, ...); the state message carries it."""
    t: float
    """Monotonic (s)."""
    wall: float
    late_s: float
    phase: Phase
    """After this tick's transitions."""
    own: OwnSample
    neighbours: Mapping[int, HeardState]
    """Every neighbour of the graph row heard so far, fresh or stale."""
    leader: HeardState | None
    hops_to_leader: int
    failsafe: Failsafe
    control: ControlStep | None
    """The law's inputs and outputs (FORMATION ticks whose verdict is OK)."""
    setpoint: Vec3 | None
    """The velocity sent to the autopilot (after the guard); FORMATION only, zeros on hold."""
    guard: GuardOutcome | None
    report: State
    """What this drone publishes about itself: its state, or where it last knew it was (finite)."""
    controller_ok: bool
    saturated: bool
    transitions: tuple[Transition, ...] = ()
    actions: tuple[Action, ...] = ()
    battery_pct: float | None = None
    graph_epoch: int = 0
    """The formation graph flown (0: the configured one; the leader's re-planned ones count up)."""
    path_t: float = 0.0
    """Wall stamp of the leader state this drone's path to the leader rests on (0: no path)."""
    excluded: tuple[Exclusion, ...] = ()
    """Neighbours that are not formation references this tick, and why (agent/runtime/plausibility.py)."""
