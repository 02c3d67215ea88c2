"""The whole agent minus its sockets: steppable with a fake clock and plain inputs.

`AgentCore` owns the neighbour slots, the state machine, the failsafe ladder and the controller.
The app (agent/app.py) hands it telemetry (on_position, on_velocity), decoded Zenoh messages
(on_peer, on_proximity, on_leader, on_command) and action results (action_done) as they arrive,
and at the control rate calls `tick(TickInputs)`, which returns the tick's whole outcome as one
TickRecord (agent/records/tick.py): the setpoint (FORMATION only), actions for the autopilot,
what to publish, the failsafe verdict and the controller's inputs and outputs. Tests drive the
same object with a simulated vehicle and hand-delivered messages (tests/agent/stepped.py).

Long on purpose: every input a tick judges (own state, neighbours, leader, commands, the graph
epoch) lands in this one object, and the plain-float helpers the tick's profile asked for sit
beside it (docs/decisions/0020).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.control.drone import DroneCommand, DroneController
from agent.control.law import CommandLimits
from agent.records.tick import (
    ControlInputs,
    ControlOutput,
    ControlStep,
    Failsafe,
    GuardOutcome,
    HeardState,
    LawDiagnostics,
    OwnSample,
    State,
    TickInputs,
    TickRecord,
    Vec3,
)
from agent.runtime.failsafe import Assessment, Level, Verdict, assess_inputs, battery_verdict, escalate
from agent.runtime.guard import GuardSettings, guard_setpoint
from agent.runtime.neighbours import (
    LeaderWatch,
    NeighbourTable,
    PeerSlot,
    Slot,
    hops_to_leader,
    is_newer,
    obstacle_state,
)
from agent.runtime.own_state import OwnState
from agent.runtime.state_machine import Action, ActionKind, FlightStateMachine, VehicleStatus
from agent.runtime.types import AIRBORNE, NO_PATH, CommandKind, CommandMsg, GraphMsg, LeaderMsg, Phase, StateMsg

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
    """A drone silent for longer than proximity_timeout_s stays a still obstacle this long ..."""
    obstacle_coast_s: float = 1.0
    """... where it is after coasting this long on its last velocity (PX4's COM_OF_LOSS_T)."""
    velocity_consistency_s: float = 0.25
    """The own velocity is pulled onto the derivative of the own position over this time
    (agent/runtime/velocity_consistency.py); 0: the autopilot's velocity as reported."""
    velocity_feedforward: bool = True
    """The filter's bias is added to every formation setpoint (docs/decisions/0042)."""


class AgentCore:
    def __init__(self, s: CoreSettings) -> None:
        self.s = s
        self.neighbours = NeighbourTable(s.neighbours, s.neighbour_timeout_s)
        self.sees_leader = s.sees_leader
        self.graph_epoch = 0
        self.leader = LeaderWatch(s.leader_timeout_s)
        self.sm = FlightStateMachine(takeoff_altitude_m=s.takeoff_altitude_m, auto_takeoff=s.auto_takeoff,
                                     healthy_timeout_s=s.healthy_timeout_s, recover_s=s.recover_s)
        self.controller = DroneController(s.drone_id, s.controller, dict(s.gains), 1.0 / s.rate_hz, s.limits)
        self.offsets: dict[int, np.ndarray] = {}
        self._offsets_rec: dict[int, Vec3] = {}
        self._set_offsets(s.offsets)
        self.vehicle = VehicleStatus()
        self.mode: CommandKind | None = None
        self._own = OwnState(s.velocity_consistency_s)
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
        self._steps = 0
        self._reset_pending = False

    # -- inputs -------------------------------------------------------------------------------
    def on_position(self, p: np.ndarray, t: float) -> None:
        """Own position in the swarm frame (from GPS), received at monotonic time t."""
        self._own.on_position(p, t)

    def on_velocity(self, q: np.ndarray, t: float) -> None:
        self._own.on_velocity(q, t)

    @property
    def position_t(self) -> float | None:
        """Arrival time of the newest own-position sample (None before the first)."""
        return self._own.p_t

    @property
    def velocity_t(self) -> float | None:
        """Arrival time of the newest own-velocity sample (None before the first)."""
        return self._own.q_t

    def on_proximity(self, msg: StateMsg, recv_t: float) -> bool:
        """Any swarm drone's state, for the separation guard only (never for the consensus)."""
        if msg.drone_id == self.s.drone_id or msg.drone_id not in self.s.ids:
            return False
        old = self.proximity.get(msg.drone_id)
        if old is not None and not is_newer(msg.seq, msg.t, old.msg.seq, old.msg.t):
            return False
        self.proximity[msg.drone_id] = Slot(msg, recv_t)
        return True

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
            self._set_offsets(offs)
            return True
        self._cmd_seq = msg.seq
        if msg.kind is not self.mode:
            log.info("drone %d: swarm command %s", self.s.drone_id, msg.kind.name)
        self.mode = msg.kind
        return True

    def on_graph(self, msg: GraphMsg, recv_t: float) -> bool:
        """The leader's re-planned graph (agent/runtime/membership.py): fly this drone's row from now on.
        Older epochs and repeats change nothing; a graph without this drone (it has left the
        formation, as far as the leader can tell) only moves the epoch on."""
        if msg.epoch <= self.graph_epoch:
            return False
        self.graph_epoch, row = msg.epoch, msg.row(self.s.drone_id)
        if row is not None:
            self.sees_leader, nbrs = row
            self.neighbours.rewatch([j for j in nbrs if j in self.s.ids], self.proximity)
        log.warning("drone %d: graph epoch %d: hears %s%s", self.s.drone_id, msg.epoch,
                    "nothing (left out)" if row is None else sorted(self.neighbours.watched),
                    " and the leader" if row is not None and self.sees_leader else "")
        return True

    def action_done(self, now: float, kind: ActionKind, ok: bool, detail: str = "") -> None:
        self.sm.action_done(now, kind, ok, detail)

    def _set_offsets(self, offsets: Mapping[int, np.ndarray | Vec3]) -> None:
        self.offsets = {i: np.asarray(d, float) for i, d in offsets.items()}
        self._offsets_rec = {i: _tuple3(d) for i, d in self.offsets.items()}

    def controller_snapshot(self) -> dict[str, Any]:
        """The controller's state between two ticks (a flight-log segment starts from it)."""
        return self.controller.snapshot()

    def controller_info(self) -> dict[str, Any]:
        """What rebuilds an identical controller (replay): id, law, sample period, gains, limits."""
        return {"drone_id": int(self.s.drone_id), "kind": str(self.s.controller), "dt": float(self.controller.dt),
                "gains": dict(self.s.gains), "limits": [float(self.s.limits.max_speed_mps),
                                                        float(self.s.limits.max_vertical_speed_mps)]}

    # -- derived --------------------------------------------------------------------------------
    def own_state(self, now: float) -> tuple[np.ndarray, np.ndarray, float | None]:
        """(p, q, age) of the own state (agent/runtime/own_state.py)."""
        return self._own.state(now)

    def own_age(self, now: float) -> float | None:
        return self._own.age(now)

    def altitude(self) -> float | None:
        return self._own.altitude()

    def climb_rate(self) -> float | None:
        return self._own.climb_rate()

    # -- the tick -------------------------------------------------------------------------------
    def tick(self, inputs: TickInputs) -> TickRecord:
        """One control tick at inputs.now: judge the inputs, step the state machine and (in FORMATION)
        the controller and the guard; the whole outcome as one record."""
        now = inputs.now
        self.vehicle = inputs.vehicle
        self.battery_pct = inputs.battery_pct
        p, q, age = self.own_state(now)
        # Only airborne neighbours count: a drone on the ground (or without a position yet) is
        # neither a formation reference nor a path to the leader.
        fresh = {i: sl for i, sl in self.neighbours.fresh(now).items() if sl.msg.flight_state in AIRBORNE}
        lead = self.leader.fresh(now)
        hops = hops_to_leader(self.sees_leader, lead is not None,
                              {i: sl.msg.hops_to_leader for i, sl in fresh.items()}, len(self.s.ids))
        if self.sm.phase is not Phase.FORMATION:
            # Re-judged on the next formation entry; otherwise an invalid output would latch the hold.
            self._controller_ok = True
        stale = set(self.neighbours.watched) - set(fresh)
        frozen = self._frozen_for(now)
        inputs_ok = assess_inputs(age, [*p, *q], self.s.own_timeout_s, hops, stale,
                                  lead is not None, self.sees_leader, self._controller_ok, frozen)
        low = battery_verdict(self.battery_pct, self.s.land_battery_pct)
        flying = self.sm.phase in (Phase.FORMATION, Phase.FAILSAFE_HOLD)
        if inputs_ok.ok or not flying:
            self._bad_since = None
        elif self._bad_since is None:
            self._bad_since = now
        verdict = escalate(inputs_ok, self._bad_since, now, self.s.hold_before_land_s)
        if low is not None and flying:
            verdict = low
        vehicle = VehicleStatus(self.vehicle.connected, self.vehicle.healthy, self.vehicle.armed,
                                self.vehicle.in_air, self.altitude(), self.climb_rate())
        actions = self.sm.step(now, vehicle, self.mode, verdict)
        setpoint: np.ndarray | None = None
        step: ControlStep | None = None
        guard: GuardOutcome | None = None
        if self.sm.phase is Phase.FORMATION:
            if self.sm.entered_formation != self._formation_entries:
                # A fresh entry (first time or after a hold): no estimator history spans the gap.
                self._formation_entries = self.sm.entered_formation
                self.controller.reset()
                self._reset_pending = True
            if verdict.verdict is Verdict.OK:
                setpoint, step, guard = self._control(now, p, q, fresh, lead)
            else:
                setpoint = np.zeros(3)
        if setpoint is not None and math.hypot(*setpoint.tolist()) > 0.05:
            self._moving_since = now if self._moving_since is None else self._moving_since
        else:
            self._moving_since = None
        previous = self.level
        self._update_level(now, stale, verdict)
        self._seq += 1
        own = OwnSample(_tuple3(p), _tuple3(q), self._own.p_t, self._own.q_t, age)
        if _finite3(p):
            self._last_finite_p = p.copy()
        elif self._last_finite_p is not None:
            # Own position lost (NaN, GPS gone): the vehicle holds where it last knew it was, and
            # the others' separation guards must keep avoiding that spot, not the origin.
            p, q = self._last_finite_p, np.zeros(3)
        transitions = self.sm.drain_transitions()
        for tr in transitions:
            log.info("drone %d: %s -> %s (%s)", self.s.drone_id, tr.source.name, tr.target.name, tr.reason)
        return TickRecord(
            drone_id=self.s.drone_id, seq=self._seq, t=now, wall=inputs.wall, late_s=inputs.late_s,
            phase=self.sm.phase, own=own, neighbours=self._heard_neighbours(now, fresh),
            leader=self._heard_leader(now, lead is not None), hops_to_leader=hops if hops <= NO_PATH else NO_PATH,
            failsafe=Failsafe(verdict.verdict, verdict.reason, self.level, self.level_reason, previous),
            control=step, setpoint=None if setpoint is None else _tuple3(setpoint), guard=guard,
            report=(_finite_tuple3(p), _finite_tuple3(q)), controller_ok=self._controller_ok, saturated=self._saturated,
            transitions=tuple(transitions), actions=tuple(actions), battery_pct=self.battery_pct,
            graph_epoch=self.graph_epoch)

    def _frozen_for(self, now: float) -> float | None:
        """How long own telemetry has repeated bit-identical values while the drone was commanded to
        move (None: not judged). Frozen telemetry keeps arriving (fresh receive times); a still drone in
        calm air may legitimately repeat its values, so it is judged only while moving."""
        changed = self._own.changed_t
        if self._frozen_at is not None and changed is not None and changed > self._frozen_at:
            self._frozen_at = None  # values move again
        if self._frozen_at is not None and changed is not None:
            # Latched: out of FORMATION nothing is commanded any more, and a sensor that froze
            # while moving must not look fine just because the drone now holds.
            return now - changed
        if self._moving_since is not None and changed is not None and self.sm.phase is Phase.FORMATION:
            frozen = now - max(changed, self._moving_since)
            if frozen > self.s.own_timeout_s:
                self._frozen_at = now
            return frozen
        return None

    def _control(self, now: float, p: np.ndarray, q: np.ndarray, fresh: Mapping[int, PeerSlot],
                 lead: Slot[LeaderMsg] | None) -> tuple[np.ndarray, ControlStep, GuardOutcome]:
        """The law's step and the guard: the setpoint sent, the step's record, what the guard did."""
        neighbours = {i: sl.extrapolated(now) for i, sl in fresh.items()}
        leader = lead.extrapolated(now) if (lead is not None and self.sees_leader) else None
        cmd = self.controller.step((p, q), neighbours, leader, self.offsets)
        self._controller_ok = cmd.valid and _finite3(cmd.velocity)
        self._saturated = cmd.saturated
        setpoint = cmd.velocity if self._controller_ok else np.zeros(3)
        if self._controller_ok and self.s.velocity_feedforward:
            # PX4 flies its velocity estimate, ahead of the reported position's motion by the filter's
            # bias: law + bias moves the reported position as the law asked (docs/decisions/0042).
            setpoint = setpoint + self._own.bias
        guarded = guard_setpoint(setpoint, p, self._proximity_states(now), self.s.guard)
        self.guard_active_ticks += guarded.separation_active
        self._steps += 1
        step = ControlStep(self._steps, self._reset_pending,
                           ControlInputs((_tuple3(p), _tuple3(q)), {i: _state(v) for i, v in neighbours.items()},
                                         None if leader is None else _state(leader), self._offsets_rec),
                           control_output(cmd))
        self._reset_pending = False
        return guarded.velocity, step, GuardOutcome(guarded.separation_active, guarded.fence_active, guarded.limited,
                                                    guarded.closest_m)

    def _heard_neighbours(self, now: float, fresh: Mapping[int, PeerSlot]) -> dict[int, HeardState]:
        out = {}
        for j in sorted(self.neighbours.watched):
            sl = self.neighbours.slot(j)
            if sl is not None:
                m = sl.msg
                out[j] = HeardState(m.seq, m.t, sl.recv_t, now - sl.recv_t, sl.transit_s, m.position, m.velocity,
                                    j in fresh, m.flight_state, m.hops_to_leader)
        return out

    def _heard_leader(self, now: float, fresh: bool) -> HeardState | None:
        sl = self.leader.slot()
        if sl is None:
            return None
        m = sl.msg
        return HeardState(m.seq, m.t, sl.recv_t, now - sl.recv_t, sl.transit_s, m.position, m.velocity, fresh,
                          trajectory_t=m.trajectory_t)

    def _proximity_states(self, now: float) -> list[tuple[np.ndarray, np.ndarray]]:
        # Only airborne drones: one on the ground below the swarm is not a collision partner, and
        # its zero-position report (no GPS yet) must not push anyone away.
        out = []
        for sl in self.proximity.values():
            if sl.msg.flight_state not in AIRBORNE:
                continue
            # A drone gone silent in the air most likely coasts on its last setpoint until PX4's
            # offboard-loss Hold parks it: keep avoiding where that leaves it.
            st = obstacle_state(sl, now, self.s.proximity_timeout_s, self.s.obstacle_coast_s, self.s.obstacle_memory_s)
            if st is not None:
                out.append(st)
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


def _finite_tuple3(v: np.ndarray) -> Vec3:
    # The wire format rejects non-finite values: a drone without a position reports zeros, and
    # its phase/hops tell the swarm not to trust it.
    if not _finite3(v):
        return (0.0, 0.0, 0.0)
    return _tuple3(v)


def _tuple3(v: np.ndarray | Vec3) -> Vec3:
    x, y, z = v.tolist() if isinstance(v, np.ndarray) else v
    return (float(x), float(y), float(z))


def _state(pq: tuple[np.ndarray, np.ndarray]) -> State:
    return (_tuple3(pq[0]), _tuple3(pq[1]))


def _floats(v: np.ndarray | list[float] | tuple[float, ...]) -> tuple[float, ...]:
    return tuple(v.tolist() if isinstance(v, np.ndarray) else (float(x) for x in v))


def _series(d: Mapping[str, Any], name: str) -> tuple[float, ...] | None:
    return _floats(d[name]) if name in d else None


def _flag(d: Mapping[str, Any], name: str) -> bool | None:
    """A per-drone flag: a number from the per-drone law, a one-element array from the vectorised one."""
    return bool(np.asarray(d[name]).reshape(-1)[0]) if name in d else None


def control_output(cmd: DroneCommand) -> ControlOutput:
    """The command as plain tuples (the law may reuse its arrays on the next step)."""
    d = cmd.diagnostics
    diag = LawDiagnostics(phi=_series(d, "phi"), d_hat=_series(d, "d_hat"), s=_series(d, "s"),
                          u_sw=_series(d, "u_sw"), u_eq=_series(d, "u_eq"),
                          phi_clamped=_flag(d, "phi_clamped"), d_hat_clamped=_flag(d, "d_hat_clamped"))
    return ControlOutput(_tuple3(cmd.velocity), bool(cmd.valid), bool(cmd.saturated), _floats(cmd.xi), diag)


# Checks on 3-vectors in plain floats: np.all/np.array_equal cost ~5-10 µs a call in numpy's
# dispatch, several times per tick (the tick's profile, docs/decisions/0020).
def _finite3(v: np.ndarray) -> bool:
    if v.shape != (3,):
        return bool(np.all(np.isfinite(v)))
    x, y, z = v.tolist()
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
