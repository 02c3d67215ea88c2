"""The whole agent minus its sockets: steppable with a fake clock and plain inputs.

`AgentCore` owns the neighbour slots, the state machine, the failsafe ladder (runtime/ladder.py),
the plausibility checks (runtime/plausibility.py) and the controller.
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

import dataclasses
import logging
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from agent.control.drone import DroneController
from agent.records.tick import (
    ControlInputs,
    ControlStep,
    Failsafe,
    GuardOutcome,
    HeardState,
    OwnSample,
    TickInputs,
    TickRecord,
    Vec3,
)
from agent.runtime.commands import CommandLevels
from agent.runtime.failsafe import Assessment, Level, Verdict, assess_inputs
from agent.runtime.guard import guard_setpoint
from agent.runtime.ladder import FailsafeLadder, LadderSettings, most_severe
from agent.runtime.neighbours import (
    LeaderWatch,
    NeighbourTable,
    PeerSlot,
    Slot,
    hops_to_leader,
    is_newer,
    obstacle_state,
    path_claims,
)
from agent.runtime.own_state import OwnState
from agent.runtime.plausibility import Exclusion, ImplausibleDrops, OwnTrack, PeerTrack
from agent.runtime.settings import CoreSettings
from agent.runtime.state_machine import Action, ActionKind, FlightStateMachine, VehicleStatus
from agent.runtime.tick_values import control_output, finite3, finite_tuple3, state_of, tuple3
from agent.runtime.types import (
    AIRBORNE,
    NO_PATH,
    REFERENCE,
    CommandKind,
    CommandMsg,
    CommandSender,
    GraphMsg,
    LeaderMsg,
    Phase,
    StateMsg,
)

log = logging.getLogger("ddsmc.agent")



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
        self.commands = CommandLevels()
        self.mode_source: CommandSender | None = None
        self._seq = 0
        self.ladder = FailsafeLadder(LadderSettings(s.hold_before_land_s, s.land_battery_pct, s.takeoff_timeout_s))
        self.warnings: tuple[str, ...] = ()
        self.own_track = OwnTrack(s.plausibility.jump_m)
        self.peer_track = PeerTrack(s.plausibility)
        self.drops = ImplausibleDrops(s.plausibility)
        self.excluded: dict[int, Exclusion] = {}
        self._stale_path_logged: set[int] = set()
        self._controller_ok = True
        self._saturated = False
        self._formation_entries = 0
        self.rejected_commands = 0
        self.waiting_spare = s.spare
        """A spare not admitted yet (agent/runtime/joining.py): deaf to the swarm's TAKEOFF and START."""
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
        """Own position in the swarm frame (from GPS), received at monotonic time t. In the air a fix
        that jumps off the dead-reckoned track is not used (the track is: the drone holds on it)."""
        p = np.asarray(p, float)
        if self.sm.phase in AIRBORNE:
            before = self.own_track.glitch_m
            p = self.own_track.accept(p, self._own.q, t)
            if self.own_track.glitch_m is not None and before is None:
                log.warning("drone %d: own position jumped %.1f m off its dead-reckoned track: not followed",
                            self.s.drone_id, self.own_track.glitch_m)
        else:
            self.own_track.reset()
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

    def _implausible(self, msg: StateMsg | LeaderMsg, recv_wall: float | None) -> bool:
        problem = self.drops.check(msg, recv_wall)
        if problem is not None:
            log.warning("drone %d: %s", self.s.drone_id, problem)
        return self.drops.dropped_last

    def on_proximity(self, msg: StateMsg, recv_t: float, recv_wall: float | None = None) -> bool:
        """Any swarm drone's state, for the separation guard only (never for the consensus);
        `recv_wall`: the receiver's wall clock at receipt (None: the stamp window is not judged)."""
        if self._implausible(msg, recv_wall):
            return self._store_obstacle_only(msg, recv_t, recv_wall)
        return self._store_proximity(msg, recv_t)

    def _store_obstacle_only(self, msg: StateMsg, recv_t: float, recv_wall: float | None) -> bool:
        """A state refused for its stamp alone still places the drone for the guard: restamped with the
        receiver's clock (ordering then runs on receipt, so a forged far stamp wins nothing) and without
        its path claim (it rests on the sender's clock), in case a re-planned graph seeds a slot from it."""
        if not self.drops.stamp_only or recv_wall is None:
            return False
        return self._store_proximity(dataclasses.replace(msg, t=recv_wall, hops_to_leader=NO_PATH, path_t=0.0),
                                     recv_t)

    def _store_proximity(self, msg: StateMsg, recv_t: float) -> bool:
        if msg.drone_id == self.s.drone_id or msg.drone_id not in self.s.ids:
            return False
        old = self.proximity.get(msg.drone_id)
        if old is not None and not is_newer(msg, old.msg):
            return False
        self.proximity[msg.drone_id] = Slot(msg, recv_t)
        return True

    def on_peer(self, msg: StateMsg, recv_t: float, transit_s: float = 0.0, recv_wall: float | None = None) -> bool:
        """A neighbour's state received at monotonic recv_t, `transit_s` after its sender stamped it
        (agent/runtime/neighbours.py, transit_time; 0 = unknown)."""
        if self._implausible(msg, recv_wall):
            self._store_obstacle_only(msg, recv_t, recv_wall)
            return False
        self._store_proximity(msg, recv_t)
        if not self.neighbours.update(msg, recv_t, transit_s):
            return False
        self.peer_track.on_state(msg, recv_t)
        return True

    def on_leader(self, msg: LeaderMsg, recv_t: float, transit_s: float = 0.0, recv_wall: float | None = None) -> bool:
        if self._implausible(msg, recv_wall):
            return False
        return self.leader.update(msg, recv_t, transit_s)

    def on_command(self, msg: CommandMsg, recv_t: float) -> bool:
        """A swarm command. Mode commands are levels re-sent by their sender; the drone's mode follows
        the latest *change* of any sender's level (a ground LAND is not undone by the leader re-sending
        START; a restarted sender's first level is a change). Ordered per sender by epoch and sequence
        (is_newer), so neither a restart nor one forged sequence number can silence a sender."""
        if msg.target not in (0, self.s.drone_id):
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
        if self.waiting_spare and not self._admits(msg):
            return False
        if not self.commands.accept(msg, recv_t):
            self.rejected_commands += 1
            return False
        if self.commands.mode is not self.mode:
            log.info("drone %d: swarm command %s from %s", self.s.drone_id, msg.kind.name, msg.sender.name.lower())
        self.mode, self.mode_source = self.commands.mode, self.commands.source
        return True

    def _admits(self, msg: CommandMsg) -> bool:
        """A spare on the ground follows only what is meant for it: a TAKEOFF or START for it alone (its
        admission), and any HOLD or LAND (the operator's and the leader's safety levels reach it too)."""
        if msg.kind in (CommandKind.HOLD, CommandKind.LAND):
            return True
        if msg.target != self.s.drone_id:
            return False
        if msg.kind is CommandKind.START:
            self.waiting_spare = False
            log.warning("drone %d: admitted by the leader (START for this spare)", self.s.drone_id)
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
        self._offsets_rec = {i: tuple3(d) for i, d in self.offsets.items()}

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
        heard = {i: sl for i, sl in self.neighbours.fresh(now).items() if sl.msg.flight_state in REFERENCE}
        # A neighbour that jumped off its own track or sits far from its slot is no reference (it stays
        # an obstacle for the guard: its state is still in `proximity`).
        positions = {i: sl.extrapolated(now)[0] for i, sl in heard.items()}
        lead = self.leader.fresh(now)
        self.excluded = self.peer_track.judge(now, p, self.offsets, self.s.drone_id, positions,
                                              None if lead is None else lead.extrapolated(now)[0]) \
            if self.sm.phase in AIRBORNE else {}
        fresh = {i: sl for i, sl in heard.items() if i not in self.excluded}
        claims = self._path_claims(inputs.wall, fresh)
        hops = hops_to_leader(self.sees_leader, lead is not None, claims, len(self.s.ids))
        if self.sees_leader and lead is not None:
            path_t = lead.msg.t
        else:
            path_t = max((fresh[i].msg.path_t for i, h in claims.items() if h != NO_PATH and h + 1 == hops),
                         default=0.0)
        if self.sm.phase is not Phase.FORMATION:
            # Re-judged on the next formation entry; otherwise an invalid output would latch the hold.
            self._controller_ok = True
        stale = set(self.neighbours.watched) - set(heard)
        frozen = self._frozen_for(now)
        inputs_ok = assess_inputs(age, [*p, *q], self.s.own_timeout_s, hops, stale, lead is not None,
                                  self.sees_leader, self._controller_ok, frozen, implausible=self.excluded)
        glitch = self.own_track.glitch_m
        if glitch is not None:
            inputs_ok = most_severe(inputs_ok, Assessment(Verdict.HOLD, f"own position jumped {glitch:.1f} m off its "
                                                                        "dead-reckoned track: holding on the track"))
        outcome = self.ladder.judge(now, self.sm.phase, self.sm.entered_t, inputs_ok, self.battery_pct)
        verdict = outcome.assessment
        warnings = outcome.warnings if inputs.log_problem is None else (*outcome.warnings, inputs.log_problem)
        if warnings != self.warnings:
            for w in set(warnings) - set(self.warnings):
                log.warning("drone %d: %s", self.s.drone_id, w)
            self.warnings = warnings
        vehicle = dataclasses.replace(self.vehicle, altitude_m=self.altitude(), climb_rate_mps=self.climb_rate())
        actions = self.sm.step(now, vehicle, self.mode, verdict, self.commands.changed_t)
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
        self._update_level(now, stale, verdict, self.excluded)
        self._seq += 1
        own = OwnSample(tuple3(p), tuple3(q), self._own.p_t, self._own.q_t, age)
        if finite3(p):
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
            failsafe=Failsafe(verdict.verdict, verdict.reason, self.level, self.level_reason, previous, self.warnings),
            control=step, setpoint=None if setpoint is None else tuple3(setpoint), guard=guard,
            report=(finite_tuple3(p), finite_tuple3(q)), controller_ok=self._controller_ok, saturated=self._saturated,
            transitions=tuple(transitions), actions=tuple(actions), battery_pct=self.battery_pct,
            graph_epoch=self.graph_epoch, path_t=path_t if hops < NO_PATH else 0.0,
            excluded=tuple(self.excluded[j] for j in sorted(self.excluded)))

    def _path_claims(self, wall: float, fresh: Mapping[int, PeerSlot]) -> dict[int, int]:
        s = self.s
        claims, stale = path_claims(wall, fresh, s.leader_timeout_s, s.neighbour_timeout_s,
                                    s.plausibility.clock_window_s)
        for i, age in stale.items():
            if i not in self._stale_path_logged:
                log.warning("drone %d: neighbour %d claims %d hops on a leader state %.1f s old: no path",
                            s.drone_id, i, fresh[i].msg.hops_to_leader, age)
        self._stale_path_logged = set(stale)
        return claims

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
        self._controller_ok = cmd.valid and finite3(cmd.velocity)
        self._saturated = cmd.saturated
        setpoint = cmd.velocity if self._controller_ok else np.zeros(3)
        if self._controller_ok and self.s.velocity_feedforward:
            # PX4 flies its velocity estimate, ahead of the reported position's motion by the filter's
            # bias: law + bias moves the reported position as the law asked (docs/decisions/0042).
            setpoint = setpoint + self._own.bias
        # The barrier is on the setpoint alone: counting the tracking deficit (guard.TrackingDeficit)
        # spread the full-stack error from 1.25x the batch to 1.27-7.3x (docs/decisions/0104).
        guarded = guard_setpoint(setpoint, p, self._proximity_states(now, tuple3(p)), self.s.guard)
        self.guard_active_ticks += guarded.separation_active
        self._steps += 1
        step = ControlStep(self._steps, self._reset_pending,
                           ControlInputs((tuple3(p), tuple3(q)), {i: state_of(v) for i, v in neighbours.items()},
                                         None if leader is None else state_of(leader), self._offsets_rec),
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

    def _proximity_states(self, now: float, own_p: tuple[float, float, float] | None = None
                          ) -> list[tuple[np.ndarray, np.ndarray]]:
        # Only airborne drones: one on the ground below the swarm is not a collision partner, and
        # its zero-position report (no GPS yet) must not push anyone away.
        out = []
        for sl in self.proximity.values():
            if sl.msg.flight_state not in AIRBORNE:
                continue
            # A drone gone silent in the air most likely coasts on its last setpoint until PX4's
            # offboard-loss Hold parks it: keep avoiding where that leaves it.
            st = obstacle_state(sl, now, self.s.proximity_timeout_s, self.s.obstacle_coast_s, self.s.obstacle_memory_s,
                                self.s.obstacle_brake_s, own_p)
            if st is not None:
                out.append(st)
        return out

    def _update_level(self, now: float, stale: set[int], verdict: Assessment,
                      excluded: Mapping[int, Exclusion]) -> None:
        ph = self.sm.phase
        if ph is Phase.LANDING:
            level, reason = Level.LAND, verdict.reason if verdict.verdict is Verdict.LAND else "landing"
        elif ph is Phase.FAILSAFE_HOLD or (ph in (Phase.HOVER, Phase.HOLD) and not verdict.ok):
            level, reason = Level.HOLD, verdict.reason
        elif ph in (Phase.PILOT, Phase.AUTOPILOT):
            level, reason = Level.HOLD, f"{ph.name.lower()}: PX4 in {self.vehicle.flight_mode}, the agent sends nothing"
        elif ph is Phase.FORMATION and (stale or excluded):
            parts = [f"neighbours {sorted(stale)} stale"] if stale else []
            parts += [f"neighbour {j} implausible ({e.reason})" for j, e in sorted(excluded.items())]
            level, reason = Level.DEGRADED, "; ".join(parts) + ": dropped from the consensus"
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
