"""The whole agent minus its sockets: steppable with a fake clock and plain inputs.

`AgentCore` owns the neighbour slots, the state machine, the failsafe ladder and the controller.
The app (agent/app.py) feeds it telemetry, decoded Zenoh messages and action results, calls
`tick(now)` at the control rate and carries out what the tick returns: a velocity setpoint (only
in FORMATION), actions for the autopilot, and the state message to publish. Tests drive the same
object with a simulated vehicle and hand-delivered messages (tests/agent/stepped.py).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from agent.control.drone import DroneCommand, DroneController
from agent.control.law import CommandLimits
from agent.runtime.failsafe import Assessment, Level, Verdict, assess_inputs, battery_verdict, escalate
from agent.runtime.guard import GuardResult, GuardSettings, guard_setpoint
from agent.runtime.neighbours import LeaderWatch, NeighbourTable, PeerSlot, Slot, hops_to_leader, is_newer
from agent.runtime.state_machine import Action, ActionKind, FlightStateMachine, Transition, VehicleStatus
from agent.runtime.types import AIRBORNE, NO_PATH, CommandKind, CommandMsg, LeaderMsg, Phase, StateMsg
from agent.runtime.velocity_consistency import VelocityConsistency

log = logging.getLogger("ddsmc.agent")

MODE_COMMANDS = frozenset({CommandKind.TAKEOFF, CommandKind.START, CommandKind.HOLD, CommandKind.LAND})


@dataclass(frozen=True)
class CoreSettings:
    drone_id: int
    ids: tuple[int, ...]
    neighbours: tuple[int, ...]
    sees_leader: bool
    offsets: Mapping[int, np.ndarray]
    controller: str
    gains: Mapping[str, object]
    limits: CommandLimits
    rate_hz: float
    takeoff_altitude_m: float
    neighbour_timeout_s: float = 0.5
    own_timeout_s: float = 0.3
    leader_timeout_s: float = 0.5
    healthy_timeout_s: float = 60.0
    hold_before_land_s: float = 30.0
    recover_s: float = 0.5
    auto_takeoff: bool = False
    guard: GuardSettings = field(default_factory=GuardSettings)
    """Separation / geofence / speed limits applied to every formation setpoint (runtime/guard.py)."""
    proximity_timeout_s: float = 0.5
    """States of *any* swarm drone (not only graph neighbours) count for separation this long."""
    land_battery_pct: float = 0.0
    """LAND below this battery percentage (0: off)."""
    obstacle_memory_s: float = 300.0
    """A drone silent for longer than proximity_timeout_s stays a still obstacle at its last position this long."""
    velocity_consistency_s: float = 0.25
    """The own velocity is pulled onto the derivative of the own position over this time
    (agent/runtime/velocity_consistency.py); 0: the autopilot's velocity as reported."""
    velocity_feedforward: bool = True
    """The filter's bias is added to every formation setpoint (docs/decisions/0042)."""


@dataclass
class TickOutput:
    phase: Phase
    setpoint: np.ndarray | None
    """NED velocity to send this tick (FORMATION only; zeros when the controller output is invalid)."""
    actions: list[Action]
    state: StateMsg
    assessment: Assessment
    transitions: list[Transition]
    command: DroneCommand | None = None
    level: Level = Level.OK
    guard: GuardResult | None = None


@dataclass
class _Own:
    p: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    q: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    p_t: float | None = None
    q_t: float | None = None
    changed_t: float | None = None
    """Last receive time at which position or velocity differed from the sample before."""


class AgentCore:
    def __init__(self, s: CoreSettings) -> None:
        self.s = s
        self.neighbours = NeighbourTable(s.neighbours, s.neighbour_timeout_s)
        self.leader = LeaderWatch(s.leader_timeout_s)
        self.sm = FlightStateMachine(takeoff_altitude_m=s.takeoff_altitude_m, auto_takeoff=s.auto_takeoff,
                                     healthy_timeout_s=s.healthy_timeout_s, recover_s=s.recover_s)
        self.controller = DroneController(s.drone_id, s.controller, dict(s.gains), 1.0 / s.rate_hz, s.limits)
        self.offsets: dict[int, np.ndarray] = {i: np.asarray(d, float) for i, d in s.offsets.items()}
        self.vehicle = VehicleStatus()
        self.mode: CommandKind | None = None
        self._own = _Own()
        self._velocity = VelocityConsistency(s.velocity_consistency_s)
        self._cmd_seq: int | None = None
        self._seq = 0
        self._bad_since: float | None = None
        self._controller_ok = True
        self._saturated = False
        self._formation_entries = 0
        self.rejected_commands = 0
        self.proximity: dict[int, PeerSlot] = {}
        self.battery_pct: float | None = None
        self.level = Level.OK
        self.level_reason = "start"
        self.level_log: list[tuple[float, Level, Level, str]] = []
        self.guard_active_ticks = 0
        self._moving_since: float | None = None
        self._frozen_at: float | None = None
        self._last_finite_p: np.ndarray | None = None

    # -- inputs -------------------------------------------------------------------------------
    def on_position(self, p: np.ndarray, t: float) -> None:
        """Own position in the swarm frame (from GPS), received at monotonic time t."""
        p = np.asarray(p, float)
        if self._own.changed_t is None or not _same3(p, self._own.p):
            self._own.changed_t = t
        if self._own.p_t is not None:
            self._velocity.update(p, self._own.q, t - self._own.p_t)
        self._own.p, self._own.p_t = p, t

    def on_velocity(self, q: np.ndarray, t: float) -> None:
        q = np.asarray(q, float)
        if self._own.changed_t is None or not _same3(q, self._own.q):
            self._own.changed_t = t
        self._own.q, self._own.q_t = q, t

    @property
    def position_t(self) -> float | None:
        """Arrival time of the newest own-position sample (None before the first)."""
        return self._own.p_t

    @property
    def velocity_t(self) -> float | None:
        """Arrival time of the newest own-velocity sample (None before the first)."""
        return self._own.q_t

    def on_battery(self, remaining_pct: float) -> None:
        self.battery_pct = float(remaining_pct)

    def on_proximity(self, msg: StateMsg, recv_t: float) -> bool:
        """Any swarm drone's state, for the separation guard only (never for the consensus)."""
        if msg.drone_id == self.s.drone_id or msg.drone_id not in self.s.ids:
            return False
        old = self.proximity.get(msg.drone_id)
        if old is not None and not is_newer(msg.seq, msg.t, old.msg.seq, old.msg.t):
            return False
        self.proximity[msg.drone_id] = Slot(msg, recv_t)
        return True

    def on_vehicle(self, status: VehicleStatus) -> None:
        self.vehicle = status

    def on_peer(self, msg: StateMsg, recv_t: float, transit_s: float = 0.0) -> bool:
        """A neighbour's state received at monotonic recv_t, `transit_s` after its sender stamped it
        (agent/runtime/neighbours.py, transit_time; 0 = unknown)."""
        self.on_proximity(msg, recv_t)
        return self.neighbours.update(msg, recv_t, transit_s)

    def on_leader(self, msg: LeaderMsg, recv_t: float, transit_s: float = 0.0) -> bool:
        return self.leader.update(msg, recv_t, transit_s)

    def on_command(self, msg: CommandMsg, recv_t: float) -> bool:
        if self._cmd_seq is not None and msg.seq <= self._cmd_seq and msg.kind is not CommandKind.FORMATION:
            return False
        if msg.kind is CommandKind.FORMATION:
            offs = msg.offsets_dict()
            if set(offs) != set(self.s.ids):
                self.rejected_commands += 1
                log.warning("drone %d: FORMATION command ignored: offsets for %s, swarm is %s",
                            self.s.drone_id, sorted(offs), list(self.s.ids))
                return False
            self.offsets = {i: np.asarray(d, float) for i, d in offs.items()}
            return True
        self._cmd_seq = msg.seq
        if msg.kind is not self.mode:
            log.info("drone %d: swarm command %s", self.s.drone_id, msg.kind.name)
        self.mode = msg.kind
        return True

    def action_done(self, now: float, kind: ActionKind, ok: bool, detail: str = "") -> None:
        self.sm.action_done(now, kind, ok, detail)

    # -- derived --------------------------------------------------------------------------------
    def own_state(self, now: float) -> tuple[np.ndarray, np.ndarray, float | None]:
        """(p, q, age): position carried forward to `now` by its age; age of the older stream. q is the
        autopilot's velocity made consistent with its position (agent/runtime/velocity_consistency.py)."""
        o = self._own
        age = self.own_age(now)
        q = o.q - self._velocity.bias[0]
        if age is None or o.p_t is None:
            return o.p, q, None
        return o.p + q * max(0.0, now - o.p_t), q, age

    def own_age(self, now: float) -> float | None:
        """Age of the older of the own position and velocity samples (None before both exist)."""
        o = self._own
        return None if o.p_t is None or o.q_t is None else now - min(o.p_t, o.q_t)

    def altitude(self) -> float | None:
        z = float(self._own.p[2])
        return -z if math.isfinite(z) else None

    def climb_rate(self) -> float | None:
        vz = float(self._own.q[2])
        return -vz if math.isfinite(vz) else None

    # -- the tick -------------------------------------------------------------------------------
    def tick(self, now: float, wall_t: float | None = None) -> TickOutput:
        p, q, age = self.own_state(now)
        # Only airborne neighbours count: a drone on the ground (or without a position yet) is
        # neither a formation reference nor a path to the leader.
        fresh = {i: sl for i, sl in self.neighbours.fresh(now).items() if sl.msg.flight_state in AIRBORNE}
        lead = self.leader.fresh(now)
        hops = hops_to_leader(self.s.sees_leader, lead is not None,
                              {i: sl.msg.hops_to_leader for i, sl in fresh.items()}, len(self.s.ids))
        if self.sm.phase is not Phase.FORMATION:
            # Re-judged on the next formation entry; otherwise an invalid output would latch the hold.
            self._controller_ok = True
        stale = set(self.s.neighbours) - set(fresh)
        # Frozen telemetry keeps arriving (fresh receive times) with bit-identical values; it is
        # only judged while the drone has been commanded to move, since a still drone in calm air
        # may legitimately repeat its values.
        frozen = None
        changed = self._own.changed_t
        if self._frozen_at is not None and changed is not None and changed > self._frozen_at:
            self._frozen_at = None  # values move again
        if self._frozen_at is not None and changed is not None:
            # Latched: out of FORMATION nothing is commanded any more, and a sensor that froze
            # while moving must not look fine just because the drone now holds.
            frozen = now - changed
        elif self._moving_since is not None and changed is not None and self.sm.phase is Phase.FORMATION:
            frozen = now - max(changed, self._moving_since)
            if frozen > self.s.own_timeout_s:
                self._frozen_at = now
        inputs = assess_inputs(age, [*p, *q], self.s.own_timeout_s, hops, stale,
                               lead is not None, self.s.sees_leader, self._controller_ok, frozen)
        low = battery_verdict(self.battery_pct, self.s.land_battery_pct)
        flying = self.sm.phase in (Phase.FORMATION, Phase.FAILSAFE_HOLD)
        if inputs.ok or not flying:
            self._bad_since = None
        elif self._bad_since is None:
            self._bad_since = now
        verdict = escalate(inputs, self._bad_since, now, self.s.hold_before_land_s)
        if low is not None and self.sm.phase in (Phase.FORMATION, Phase.FAILSAFE_HOLD):
            verdict = low
        vehicle = VehicleStatus(self.vehicle.connected, self.vehicle.healthy, self.vehicle.armed,
                                self.vehicle.in_air, self.altitude(), self.climb_rate())
        actions = self.sm.step(now, vehicle, self.mode, verdict)
        setpoint = None
        command = None
        guarded = None
        if self.sm.phase is Phase.FORMATION:
            if self.sm.entered_formation != self._formation_entries:
                # A fresh entry (first time or after a hold): no estimator history spans the gap.
                self._formation_entries = self.sm.entered_formation
                self.controller.reset()
            if verdict.verdict is Verdict.OK:
                neighbours = {i: sl.extrapolated(now) for i, sl in fresh.items()}
                leader = lead.extrapolated(now) if (lead is not None and self.s.sees_leader) else None
                command = self.controller.step((p, q), neighbours, leader, self.offsets)
                self._controller_ok = command.valid and _finite3(command.velocity)
                self._saturated = command.saturated
                setpoint = command.velocity if self._controller_ok else np.zeros(3)
                if self._controller_ok and self.s.velocity_feedforward:
                    # PX4 flies its velocity estimate, ahead of the reported position's motion by
                    # the filter's bias: law + bias moves the reported position as the law asked.
                    setpoint = setpoint + self._velocity.bias[0]
                guarded = guard_setpoint(setpoint, p, self._proximity_states(now), self.s.guard)
                setpoint = guarded.velocity
                self.guard_active_ticks += guarded.separation_active
            else:
                setpoint = np.zeros(3)
        if setpoint is not None and math.hypot(*setpoint.tolist()) > 0.05:
            self._moving_since = now if self._moving_since is None else self._moving_since
        else:
            self._moving_since = None
        self._update_level(now, stale, verdict)
        self._seq += 1
        if _finite3(p):
            self._last_finite_p = p.copy()
        elif self._last_finite_p is not None:
            # Own position lost (NaN, GPS gone): the vehicle holds where it last knew it was, and
            # the others' separation guards must keep avoiding that spot, not the origin.
            p, q = self._last_finite_p, np.zeros(3)
        state = StateMsg(drone_id=self.s.drone_id, seq=self._seq, t=now if wall_t is None else wall_t,
                         position=_tuple3(p), velocity=_tuple3(q), flight_state=self.sm.phase,
                         hops_to_leader=hops if hops <= NO_PATH else NO_PATH,
                         controller_ok=self._controller_ok, saturated=self._saturated)
        transitions = self.sm.drain_transitions()
        for tr in transitions:
            log.info("drone %d: %s -> %s (%s)", self.s.drone_id, tr.source.name, tr.target.name, tr.reason)
        return TickOutput(self.sm.phase, setpoint, actions, state, verdict, transitions, command, self.level,
                          guarded)

    def _proximity_states(self, now: float) -> list[tuple[np.ndarray, np.ndarray]]:
        # Only airborne drones: one on the ground below the swarm is not a collision partner, and
        # its zero-position report (no GPS yet) must not push anyone away.
        out = []
        for sl in self.proximity.values():
            if sl.msg.flight_state not in AIRBORNE:
                continue
            if sl.age(now) <= self.s.proximity_timeout_s:
                out.append(sl.extrapolated(now))
            elif sl.age(now) <= self.s.obstacle_memory_s:
                # A drone gone silent in the air is most likely parked by PX4's offboard-loss Hold
                # where it last reported: keep avoiding that spot as a still obstacle.
                out.append((np.array(sl.msg.position), np.zeros(3)))
        return out

    def _update_level(self, now: float, stale: set[int], verdict: Assessment) -> None:
        ph = self.sm.phase
        if ph is Phase.LANDING:
            level, reason = Level.LAND, verdict.reason if verdict.verdict is Verdict.LAND else "landing"
        elif ph is Phase.FAILSAFE_HOLD:
            level, reason = Level.HOLD, verdict.reason
        elif ph is Phase.FORMATION and stale:
            level, reason = Level.DEGRADED, f"neighbours {sorted(stale)} stale: dropped from the consensus"
        else:
            level, reason = Level.OK, "formation inputs complete" if ph is Phase.FORMATION else ph.name.lower()
        if level is not self.level:
            log.warning("drone %d: failsafe %s -> %s (%s)", self.s.drone_id, self.level.name, level.name, reason)
            self.level_log.append((now, self.level, level, reason))
            self.level, self.level_reason = level, reason

    def shutdown(self, now: float, how: str) -> list[Action]:
        actions = self.sm.shutdown(now, how)
        for tr in self.sm.drain_transitions():
            log.info("drone %d: %s -> %s (%s)", self.s.drone_id, tr.source.name, tr.target.name, tr.reason)
        return actions


def _tuple3(v: np.ndarray) -> tuple[float, float, float]:
    # The wire format rejects non-finite values: a drone without a position reports zeros, and
    # its phase/hops tell the swarm not to trust it.
    if not _finite3(v):
        return (0.0, 0.0, 0.0)
    return (float(v[0]), float(v[1]), float(v[2]))


# Checks on 3-vectors in plain floats: np.all/np.array_equal cost ~5-10 µs a call in numpy's
# dispatch, several times per tick (the tick's profile, docs/architecture.md "Stack vs batch").
def _finite3(v: np.ndarray) -> bool:
    if v.shape != (3,):
        return bool(np.all(np.isfinite(v)))
    x, y, z = v.tolist()
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)


def _same3(a: np.ndarray, b: np.ndarray) -> bool:
    """np.array_equal for two 3-vectors: equal element by element (NaN is never equal)."""
    if a.shape != (3,) or b.shape != (3,):
        return bool(np.array_equal(a, b))
    x, y, z = a.tolist()
    u, v, w = b.tolist()
    return bool(x == u and y == v and z == w)
