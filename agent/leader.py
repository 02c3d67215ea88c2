"""The virtual leader: publishes p0(t), q0(t) at the control rate on <swarm>/leader/state, the swarm
mode (TAKEOFF / START / LAND, re-sent every MODE_REPEAT_S) and the formation offsets (on every
change, including each step of a smooth transition, and every FORMATION_REPEAT_S) on
<swarm>/command.

`LeaderCore` is pure (time passed in): it decides what to publish each tick from the scenario and
the phases the drones report. `run_leader` is the asyncio shell around it (Zenoh in/out).

Sequence (orchestrate=True): nothing until every drone reports READY (a readiness table is logged
while waiting), then TAKEOFF until every drone reports HOVER (or FORMATION), then START and the
trajectory clock starts (t = 0); after duration_s, LAND; done when every drone reports LANDED.
A leader that starts above a swarm in mid-mission (a restarted leader: some drone in FORMATION or a
hold) sends HOLD and leaves the swarm to the operator. The leader sends LAND when its wait for the
drones times out and when it is stopped (SIGTERM) before the swarm has landed. Every message
carries the leader's epoch (new per process start), so a restarted leader is heard at once
(agent/runtime/neighbours.py, is_newer).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from zenoh import Priority

from agent.config import SafetySpec, ZenohSpec
from agent.control.graph import FormationChange, FormationSchedule, GraphError
from agent.control.transition import blend_duration, change_problems
from agent.io.flight_logs_zenoh import encode_flight_id
from agent.io.keys import SwarmKeys, command_key, flight_key, formation_request_key, leader_key
from agent.io.log_format import new_flight_id
from agent.io.messages import CommandMsg, DiagError, GraphMsg, LeaderMsg, StateMsg, decode_diag, new_epoch
from agent.io.notify import SystemdNotifier
from agent.io.zenoh_bus import NodeIdentity, ZenohBus
from agent.io.zenoh_security import LEADER_CN
from agent.records.codec import encode
from agent.runtime.joining import Joining
from agent.runtime.loop import TickScheduler
from agent.runtime.membership import Membership
from agent.runtime.types import AIRBORNE, CommandKind, Phase
from agent.scenario import Scenario, leader_trajectory
from agent.version import version

log = logging.getLogger("ddsmc.leader")

MODE_REPEAT_S = 0.5
ACTIVATION_S = 0.5
"""A commanded formation change starts this long after the leader accepts it (trajectory time)."""
RUNTIME_TRANSITION_S = 2.0
"""Its shortest blend, when the scenario sets no formation_transition_s (a larger change blends longer:
transition.blend_duration)."""
FORMATION_REPEAT_S = 1.0
FLIGHT_ID_REPEAT_S = 1.0
UP = frozenset({Phase.HOVER, Phase.FORMATION, Phase.HOLD})
READY = frozenset({Phase.READY})
READINESS_LOG_S = 2.0
LAND_ON_STOP_S = 1.0
"""How long a stopped leader keeps sending LAND (every MODE_REPEAT_S / 5) before it exits."""


@dataclass
class LeaderCore:
    scenario: Scenario
    duration_s: float
    orchestrate: bool = True
    t0: float | None = None
    """Monotonic time at which the trajectory started (formation t = 0)."""
    mode: CommandKind | None = None
    phases: dict[int, Phase] = field(default_factory=dict)
    states: dict[int, StateMsg] = field(default_factory=dict)
    """Each drone's latest state message (its own estimate): what a ground observer can see."""
    landed_at: float | None = None
    own_version: str | None = None
    """This build (agent/version.py); None: no version check (unit tests of the sequence)."""
    versions: dict[int, str] = field(default_factory=dict)
    """Each drone's build, from its diag messages."""
    version_wait_s: float = 1.0
    """How long TAKEOFF waits for every drone's version (drones without diagnostics are not heard)."""
    refused: str | None = None
    """Why the leader will not fly this swarm (mixed versions); the shell stops."""
    _first_step: float | None = None
    epoch: int = field(default_factory=new_epoch)
    _seq: int = 0
    _readiness_t: float = -1e9
    _last_mode_t: float = -1e9
    _last_formation: tuple[tuple[int, tuple[float, float, float]], ...] | None = None
    _last_formation_t: float = -1e9
    _order_t: dict[tuple[int, CommandKind], float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.traj = leader_trajectory(self.scenario)
        self.formation = self.scenario.formation()
        self.ids = self.scenario.ids
        self.membership = membership_of(self.scenario)
        self.joining = Joining(self.scenario.spare_ids)

    @property
    def flying_ids(self) -> tuple[int, ...]:
        """The drones the swarm's sequence waits for: the crew and the spares that were sent up."""
        joined = set(self.joining.joining)
        return tuple(i for i in self.ids if i in self.scenario.crew_ids or i in joined)

    def on_state(self, msg: StateMsg, recv_t: float | None = None) -> None:
        """A drone's state; with its receive time (monotonic) it also counts for membership."""
        if msg.drone_id in self.ids:
            self.phases[msg.drone_id] = msg.flight_state
            self.states[msg.drone_id] = msg
            if recv_t is not None:
                self.membership.on_state(msg, recv_t)

    def on_version(self, drone_id: int, version: str) -> None:
        if drone_id in self.ids and version:
            self.versions[drone_id] = version

    def _version_gate(self, now: float) -> bool:
        """True when TAKEOFF may go out: no drone runs another build, and every drone's build is known
        (or version_wait_s has passed: then the unheard ones are only warned about)."""
        if self.own_version is None:
            return True
        if self._first_step is None:
            self._first_step = now
        other = {i: v for i, v in sorted(self.versions.items()) if v != self.own_version}
        if other:
            self.refused = (f"mixed-version swarm: the leader runs {self.own_version}, drones "
                            + ", ".join(f"{i} run {v}" for i, v in other.items()) + "; install one build everywhere")
            log.error("%s", self.refused)
            return False
        unheard = sorted(set(self.ids) - set(self.versions))
        if unheard and now - self._first_step < self.version_wait_s:
            return False
        if unheard:
            log.warning("no version heard from drones %s (diagnostics off?): cannot check they run %s",
                        unheard, self.own_version)
        return True

    def trajectory_t(self, now: float) -> float:
        return -1.0 if self.t0 is None else now - self.t0

    def all_in(self, phases: frozenset[Phase]) -> bool:
        return all(self.phases.get(i) in phases for i in self.flying_ids)

    @property
    def finished(self) -> bool:
        return self.landed_at is not None

    def next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def step(self, now: float, wall: float) -> tuple[LeaderMsg, list[CommandMsg | GraphMsg]]:
        """What to publish at `now`: the leader state and any commands due (on the command key)."""
        out: list[CommandMsg | GraphMsg] = []
        if self.orchestrate:
            mode = self.mode
            if mode is None and self._version_gate(now):
                mode = self._first_mode(now)
            elif mode is CommandKind.TAKEOFF and self.all_in(UP):
                mode = CommandKind.START
                self.t0 = now
                log.info("all %d drones up: START, trajectory t = 0", len(self.ids))
            elif mode is CommandKind.START and self.trajectory_t(now) >= self.duration_s:
                mode = CommandKind.LAND
                log.info("trajectory done after %.1f s: LAND", self.duration_s)
            if mode is not self.mode:
                self.mode = mode
                self._last_mode_t = -1e9
        if self.mode is CommandKind.LAND and self.landed_at is None and self.all_down():
            self.landed_at = now
        if self.mode is not None and now - self._last_mode_t >= MODE_REPEAT_S:
            out.append(CommandMsg(self.next_seq(), wall, self.mode, epoch=self.epoch))
            self._last_mode_t = now
        offs = self.slot_offsets(max(0.0, self.trajectory_t(now)))
        if offs != self._last_formation or now - self._last_formation_t >= FORMATION_REPEAT_S:
            out.append(CommandMsg(self.next_seq(), wall, CommandKind.FORMATION, offs, epoch=self.epoch))
            self._last_formation, self._last_formation_t = offs, now
        self._join(now, wall, out)
        self._replan(now, wall, out)
        p0, q0 = self.traj.state(self.trajectory_t(now))
        state = LeaderMsg(self.next_seq(), wall, self.trajectory_t(now), _t3(p0), _t3(q0), self.epoch)
        return state, out

    def slot_offsets(self, t: float) -> tuple[tuple[int, tuple[float, float, float]], ...]:
        """The FORMATION table at trajectory time t: every drone's offset, an admitted spare flying the
        slot of the drone whose place it took."""
        d = self.formation.offsets(t)
        k = {i: n for n, i in enumerate(self.ids)}
        return tuple((i, _t3(d[k[self.joining.slot_of(i)]])) for i in self.ids)

    def off_slot_m(self, drone_id: int, now: float) -> float | None:
        """How far the drone's reported position is from its slot now (None: not heard)."""
        msg = self.states.get(drone_id)
        if msg is None:
            return None
        t = max(0.0, self.trajectory_t(now))
        p0, _ = self.traj.state(t)
        slot = np.asarray(p0) + np.asarray(dict(self.slot_offsets(t))[drone_id])
        return float(np.linalg.norm(np.asarray(msg.position) - slot))

    def _join(self, now: float, wall: float, out: list[CommandMsg | GraphMsg]) -> None:
        """Spares taking departed drones' places (agent/runtime/joining.py): their own levels, re-sent
        every MODE_REPEAT_S, and the admissions, logged as replayable events (the graph goes out below)."""
        if not self.joining.stage:
            return
        orders, events = self.joining.step(now, self.mode, self.membership, self.phases, self.versions,
                                           self.own_version, lambda i: self.off_slot_m(i, now))
        for ev in events:
            log.warning("graph epoch %d: spare %d %s the place of %s; event %s", ev.epoch, ev.drone_id,
                        "in" if ev.followers else "flies to", ev.replaces, json.dumps(encode(ev)))
        for o in orders:
            key = (o.drone_id, o.kind)
            if now - self._order_t.get(key, -1e9) >= MODE_REPEAT_S:
                self._order_t[key] = now
                out.append(CommandMsg(self.next_seq(), wall, o.kind, epoch=self.epoch, target=o.drone_id))

    def _replan(self, now: float, wall: float, out: list[CommandMsg | GraphMsg]) -> None:
        """Drones that left: the re-planned graph, logged as one replayable event, then broadcast."""
        event = self.membership.step(now, self.mode)
        if event is not None:
            log.warning("graph epoch %d: %s left; re-parented %s; event %s", event.epoch,
                        [f"{d.drone_id} ({d.reason.value})" for d in event.departed],
                        {i: (list(n), lead) for i, n, lead in event.reparented}, json.dumps(encode(event)))
        if self.membership.due(now):
            out.append(self.membership.message(self.next_seq(), now, wall))

    def restart(self, then: CommandKind) -> None:
        """As a new leader process would be: a new epoch, the sequence counter from 0, sending `then`
        (chaos tests)."""
        self.epoch = new_epoch()
        self._seq = 0
        self.command(then)

    def all_down(self) -> bool:
        """Every drone heard and none airborne (landed, or never took off)."""
        return all(i in self.phases for i in self.flying_ids) and not any(p in AIRBORNE for p in self.phases.values())

    def readiness(self) -> str:
        """`1 READY, 2 WAIT_HEALTHY, 3 not heard`: what the leader waits for."""
        return ", ".join(f"{i} {self.phases[i].name if i in self.phases else 'not heard'}" for i in self.flying_ids)

    def _first_mode(self, now: float) -> CommandKind | None:
        if self.all_in(UP) and any(self.phases[i] is not Phase.HOVER for i in self.flying_ids):
            # A leader (re)started above a swarm in mid-mission: hold it and leave it to the
            # operator; a fresh trajectory would fly every drone back to its start. (A swarm that
            # only hovers is waiting for a START: TAKEOFF, then START, as usual.)
            log.warning("swarm already airborne (%s): HOLD, orchestration off", self.readiness())
            self.orchestrate = False
            return CommandKind.HOLD
        if self.all_in(READY | UP):
            log.info("all %d drones ready: TAKEOFF", len(self.ids))
            return CommandKind.TAKEOFF
        if now - self._readiness_t >= READINESS_LOG_S:
            log.info("waiting for every drone to be READY: %s", self.readiness())
            self._readiness_t = now
        return None

    def request_formation(self, now: float, offsets: dict[int, tuple[float, float, float]],
                          min_separation_m: float) -> list[str]:
        """An operator's formation change: refused with the reasons, or flown from ACTIVATION_S on, blended
        over the scenario's transition (RUNTIME_TRANSITION_S if none) or longer, so that no slot moves faster
        than MAX_SLOT_RATE_MPS; later scripted changes are dropped."""
        t_a = max(0.0, self.trajectory_t(now)) + ACTIVATION_S
        d = self.formation.offsets(t_a)
        current = {i: (float(d[k, 0]), float(d[k, 1]), float(d[k, 2])) for k, i in enumerate(self.ids)}
        problems = change_problems(current, offsets, self.ids, self.membership.plan.ids, min_separation_m)
        try:
            self.membership.plan.graph()
        except GraphError as exc:
            problems.append(str(exc))
        if problems:
            log.warning("formation change refused: %s", "; ".join(problems))
            return problems
        target = np.array([offsets[i] for i in self.ids], float)
        blend_s = blend_duration(current, offsets, self.scenario.formation_transition_s or RUNTIME_TRANSITION_S)
        self.formation = FormationSchedule(base=d, changes=(FormationChange(t_a, offsets=target),),
                                           transition_s=blend_s)
        log.warning("formation change accepted: from trajectory t = %.2f s over %.1f s", t_a,
                    self.formation.transition_s)
        return []

    def command(self, kind: CommandKind) -> None:
        """Operator override (e.g. from a CLI key or a test): takes over the level sent."""
        self.mode = kind
        self._last_mode_t = -1e9
        self.orchestrate = False


REQUEST_SEPARATION_M = SafetySpec().min_separation_m + SafetySpec().separation_margin_m
"""Along a commanded transition no two formation slots come closer than where the guard starts bending."""


def membership_of(scenario: Scenario) -> Membership:
    """The crew's graph (the spares join it later, agent/runtime/joining.py)."""
    crew = [d for d in scenario.drones if not d.spare]
    return Membership({d.id: d.neighbours for d in crew}, [d.id for d in crew if d.sees_leader])


def _t3(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


TickHook = Callable[[LeaderCore, float], None]


async def _land_on_stop(core: LeaderCore, bus: ZenohBus, key: str) -> None:
    """A leader stopped before the swarm landed leaves it landing, not following a frozen leader."""
    log.warning("leader stopped before the swarm landed (%s): sending LAND", core.readiness())
    end = time.monotonic() + LAND_ON_STOP_S
    while time.monotonic() < end:
        bus.publish(key, CommandMsg(core.next_seq(), time.time(), CommandKind.LAND, epoch=core.epoch))
        await asyncio.sleep(MODE_REPEAT_S / 5)


async def run_leader(scenario: Scenario, swarm: str, zenoh: ZenohSpec, duration_s: float | None = None,
                     orchestrate: bool = True, stop: asyncio.Event | None = None,
                     on_tick: TickHook | None = None, land_timeout_s: float = 60.0,
                     up_timeout_s: float = 120.0, notifier: SystemdNotifier | None = None,
                     flight_id: str | None = None) -> dict[str, Any]:
    """Publish until the swarm has landed (or `stop` is set); returns a small summary.

    `notifier` (systemd, Type=notify): READY once Zenoh is up, WATCHDOG from every tick that kept its
    deadline (a frozen publisher loop gets the unit killed: the drones then see the leader go stale
    and hold), STATUS on every swarm mode change, STOPPING at the end.

    `flight_id` (default a new <swarm>-<UTC time> id) goes out on <swarm>/flight every FLIGHT_ID_REPEAT_S
    from the first tick: agents still on the ground log the mission under it (one folder per flight)."""
    loop = asyncio.get_running_loop()
    notifier = notifier or SystemdNotifier({})
    flight_id = flight_id or new_flight_id(swarm)
    core = LeaderCore(scenario, scenario.duration_s if duration_s is None else duration_s, orchestrate,
                      own_version=version())
    stop = stop or asyncio.Event()
    rx: list[int] = [0]

    def on_state(msg: StateMsg, recv_t: float) -> None:
        rx[0] += 1
        core.on_state(msg, recv_t)

    last_request: list[int] = [-1]

    def on_request(msg: CommandMsg, _t: float) -> None:
        if msg.seq != last_request[0]:  # a tool repeats its request (the first puts may be lost)
            last_request[0] = msg.seq
            core.request_formation(time.monotonic(), msg.offsets_dict(), REQUEST_SEPARATION_M)

    bus = ZenohBus(zenoh, loop, NodeIdentity(swarm, LEADER_CN, tuple(scenario.ids)))
    diag_sub: Any = None
    try:
        bus.subscribe(SwarmKeys(swarm).all_states, on_state, accept=lambda m: isinstance(m, StateMsg))

        def on_diag(sample: Any) -> None:  # Zenoh thread; the versions dict is only read on the loop
            with contextlib.suppress(DiagError):
                d = decode_diag(sample.payload.to_bytes())
                loop.call_soon_threadsafe(core.on_version, d.drone_id, d.version)

        diag_sub = bus.session.declare_subscriber(SwarmKeys(swarm).all_diags, on_diag)
        # On the commands' priority: in order with them on every link (agent/io/zenoh_bus.py publishes REAL_TIME).
        flight_pub = bus.session.declare_publisher(flight_key(swarm), priority=Priority.REAL_TIME)
        last_flight_t = -1e9
        bus.subscribe(formation_request_key(swarm), on_request, queue=True,
                      accept=lambda m: isinstance(m, CommandMsg) and m.kind is CommandKind.FORMATION)
        sched = TickScheduler(scenario.dt, time.monotonic())
        started = time.monotonic()
        lk, ck = leader_key(swarm), command_key(swarm)
        land_started: float | None = None
        notifier.ready(f"leader of {swarm}: waiting for {len(scenario.ids)} drones")
        sent_mode = core.mode
        while not stop.is_set():
            now = time.monotonic()
            sched.begin(now)
            state, cmds = core.step(now, time.time())
            bus.publish(lk, state)
            if cmds or now - last_flight_t >= FLIGHT_ID_REPEAT_S:
                # Ahead of every command too: drones ready before the leader started must hold its id before
                # a TAKEOFF takes them off the ground (the puts of the first ~0.5 s after open may be lost).
                flight_pub.put(encode_flight_id(flight_id))
                last_flight_t = now
            for c in cmds:
                bus.publish(ck, c)
            if on_tick is not None:
                on_tick(core, now)
            if core.mode is not sent_mode:
                sent_mode = core.mode
                notifier.status(f"swarm {sent_mode.name if sent_mode else '-'}")
            if core.mode is CommandKind.LAND and land_started is None:
                land_started = now
            if core.finished and now - (core.landed_at or now) > 0.5:
                break
            if core.refused is not None:
                break
            if land_started is not None and now - land_started > land_timeout_s:
                log.error("swarm did not land within %.0f s: %s", land_timeout_s, core.phases)
                break
            if core.t0 is None and core.orchestrate and now - started > up_timeout_s:
                log.error("swarm not up within %.0f s (%s): LAND", up_timeout_s, core.readiness())
                core.command(CommandKind.LAND)
            missed = sched.missed
            nxt = sched.end(time.monotonic())
            if sched.missed == missed:
                notifier.watchdog()
            await asyncio.sleep(max(0.0, nxt - time.monotonic()))
        if stop.is_set() and not core.finished:
            await _land_on_stop(core, bus, ck)
    finally:
        notifier.stopping()
        if diag_sub is not None:
            with contextlib.suppress(Exception):  # closing goes on whatever one entity says
                diag_sub.undeclare()
        bus.close()
    return {"t0": core.t0, "landed": core.finished, "refused": core.refused, "versions": dict(core.versions),
            "flight_id": flight_id,
            "phases": {i: p.name for i, p in core.phases.items()},
            "ticks": sched.ticks, "missed": sched.missed, "states_received": rx[0]}
