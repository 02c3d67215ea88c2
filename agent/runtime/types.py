"""Plain data the runtime exchanges with the outside: peer states, leader states, swarm commands.

These are the domain types; agent/io/messages.py only turns them into bytes and back, so the pure
runtime never imports an I/O module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

NO_PATH = 255
"""hops_to_leader value meaning 'no fresh path to the leader'."""


class Phase(IntEnum):
    """Flight states of one agent (also what it reports to the swarm)."""

    CONNECTING = 0
    WAIT_HEALTHY = 1
    READY = 2
    ARMING = 3
    TAKEOFF = 4
    HOVER = 5
    FORMATION = 6
    FAILSAFE_HOLD = 7
    HOLD = 8
    LANDING = 9
    LANDED = 10
    ABORTED = 11
    PILOT = 12
    """PX4 left the agent's mode for a pilot mode (Position, Altitude, Manual...): the agent sends
    nothing and waits for an operator's command."""
    AUTOPILOT = 13
    """PX4 left the agent's mode by itself (RTL, Land, Hold after a failsafe, geofence, a mission)."""


AIRBORNE = frozenset({Phase.TAKEOFF, Phase.HOVER, Phase.FORMATION, Phase.FAILSAFE_HOLD, Phase.HOLD,
                      Phase.LANDING, Phase.PILOT, Phase.AUTOPILOT})
REFERENCE = AIRBORNE - {Phase.PILOT, Phase.AUTOPILOT}
"""Phases in which a drone's state is a formation reference (and its hops a path); a drone flown by
its pilot or PX4 is only an obstacle."""
PILOT_MODES = frozenset({"MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED", "RATTITUDE"})
"""MAVSDK flight-mode names (telemetry FlightMode) a pilot selects with the RC mode switch."""


class CommandKind(IntEnum):
    """Swarm commands. TAKEOFF/START/HOLD/LAND are a *level* (the mode the swarm should be in, re-sent
    periodically so a lost packet costs nothing); FORMATION carries new offsets."""

    TAKEOFF = 1
    START = 2
    HOLD = 3
    LAND = 4
    FORMATION = 5


Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class StateMsg:
    drone_id: int
    seq: int
    t: float
    position: Vec3
    velocity: Vec3
    flight_state: Phase
    hops_to_leader: int
    """1 when this drone hears the leader, 1 + min over fresh neighbours otherwise, NO_PATH if none."""
    controller_ok: bool
    saturated: bool
    epoch: int = 0
    """The sender's process epoch (new at every start): a restarted sender is heard at once."""
    path_t: float = 0.0
    """Sender wall stamp of the leader state its hops_to_leader rests on (0: no path): a path claim
    older than the leader timeout plus a neighbour timeout per hop is not believed."""


@dataclass(frozen=True)
class LeaderMsg:
    seq: int
    t: float
    trajectory_t: float
    """Seconds since the leader started its trajectory (negative: not started, holding the start)."""
    position: Vec3
    velocity: Vec3
    epoch: int = 0


class CommandSender(IntEnum):
    """Who issued a command: the leader process or a ground tool (`ddsmc swarm`)."""

    LEADER = 1
    GROUND = 2


@dataclass(frozen=True)
class DiagMsg:
    """A drone's controller diagnostics for the ground station (about 10 Hz, best effort)."""

    drone_id: int
    seq: int
    t: float
    """Sender wall clock."""
    phase: int
    jitter_ms: float
    phi: tuple[float, ...]
    d_hat: tuple[float, ...]
    s: tuple[float, ...]
    u_sw: tuple[float, ...]
    command: tuple[float, float, float]
    link_age_ms: tuple[tuple[int, float], ...] = ()
    """(neighbour id, age of its state at the tick in ms) for every neighbour heard."""
    version: str = ""
    """The sender's build (agent/version.py): the dashboard shows it, the leader compares them."""
    clock_offset_ms: float = math.nan
    """The sender's wall clock minus its autopilot's GPS time (NaN: not measured)."""
    px4_mode: str = ""
    armed: bool = False
    battery_v: float = math.nan
    battery_pct: float = math.nan
    gps_fix: int = 0
    satellites: int = 0
    ekf_ok: bool = False
    failsafe_level: int = 0
    failsafe_cause: str = ""
    warnings: str = ""
    """The failsafe warnings of the tick ('; '-joined; empty: none)."""


@dataclass(frozen=True)
class CommandMsg:
    seq: int
    t: float
    kind: CommandKind
    offsets: tuple[tuple[int, Vec3], ...] = ()
    """FORMATION only: (drone id, offset NED) for every drone of the swarm."""
    epoch: int = 0
    sender: CommandSender = CommandSender.LEADER
    target: int = 0
    """The one drone this command is for; 0 = every drone."""

    def offsets_dict(self) -> dict[int, Vec3]:
        return dict(self.offsets)


@dataclass(frozen=True)
class GraphMsg:
    """The formation graph in force from this epoch on (the leader re-plans it when drones leave,
    agent/control/replan.py), re-sent like a level. Only the drones named fly it; a drone left out
    has left the formation."""

    seq: int
    t: float
    epoch: int
    """Generation of the graph; an agent adopts a graph only with an epoch above the one it flies."""
    sources: tuple[tuple[int, bool, tuple[int, ...]], ...]
    """(drone id, hears the leader, sorted ids it hears) for every drone of the formation, by id."""

    def row(self, drone_id: int) -> tuple[bool, tuple[int, ...]] | None:
        for i, lead, nbrs in self.sources:
            if i == drone_id:
                return lead, nbrs
        return None
