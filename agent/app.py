"""The flight agent process: the I/O shell around the pure AgentCore. No policy lives here.

    MAVSDK telemetry --(swarm frame)--> AgentCore <-- Zenoh neighbour/leader/command slots
                                           |  tick(TickInputs) at rate_hz, planned by TickPlanner
                                           v
                                       TickRecord --> offboard velocity setpoint (MAVSDK)
                                                  --> own state on <swarm>/drone/<id>/state
                                                  --> autopilot actions (one at a time, each awaits its ACK)
                                                  --> flight log (its writer: the .rrd, the diag message)

Every decision is the core's or the planner's (agent/runtime/): when to tick, what to send, when to
fail safe. The shell drains its inputs, carries out the record, and keeps the loop's statistics.

Three guards keep a stalled agent from flying on: the core holds on stale inputs; a watchdog
*thread* (it runs even if the event loop is stuck) zeroes MAVSDK's re-sent setpoint when no tick
has happened for timeouts.loop_stall_s; and PX4's own COM_OF_LOSS_T if the whole process dies.

Notifier hook: `ready()` once MAVSDK is connected, Zenoh is up and the config is valid;
`watchdog()` from the control loop on every tick that ran (alive, not fast); `status(text)` on every
transition; `stopping()` on shutdown. agent/io/notify.py (sd_notify) plugs in here.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import zenoh

from agent.config import SwarmPlan
from agent.control.replan import full_rate_sources
from agent.io.chaos_bus import maybe_wrap
from agent.io.durable import apply_retention
from agent.io.flight_log import FlightLog
from agent.io.flight_logs_zenoh import decode_flight_id, serve_logs
from agent.io.keys import command_key, diag_key, flight_key, leader_key, proximity_key, state_key
from agent.io.log_format import new_flight_id
from agent.io.mavsdk_link import MavsdkLink, relative_takeoff_altitude
from agent.io.messages import CommandMsg, GraphMsg, LeaderMsg, StateMsg, new_epoch
from agent.io.realtime import LoopWatchdog, freeze_startup_objects, sleep_until
from agent.io.vehicle_watch import VehicleWatch
from agent.io.zenoh_bus import NodeIdentity, ZenohBus
from agent.io.zenoh_security import drone_cn
from agent.preflight_gate import PreflightGate
from agent.records.publish import state_message
from agent.records.slots import RateSlots
from agent.records.tick import TickInputs, TickRecord
from agent.runtime.core import AgentCore
from agent.runtime.loop import OverrunReport, Run, TickPlanner, TickScheduler, percentile
from agent.runtime.neighbours import is_newer, transit_time
from agent.runtime.state_machine import Action, ActionKind, VehicleStatus
from agent.runtime.types import Phase

log = logging.getLogger("ddsmc.agent")

STATS_WINDOW = 30_000
"""Latency samples kept for the exit summary (10 min of 50 Hz ticks)."""


class Notifier(Protocol):
    """What the agent tells its supervisor (agent/io/notify.py: systemd); return values are ignored."""

    def ready(self) -> object: ...
    def watchdog(self) -> object: ...
    def status(self, text: str) -> object: ...
    def stopping(self) -> object: ...


class NullNotifier:
    def ready(self) -> None: ...
    def watchdog(self) -> None: ...
    def status(self, text: str) -> None: ...
    def stopping(self) -> None: ...


@dataclass
class AgentStats:
    """Measured while flying; printed at exit and read by bench.bench_agent (via --stats FILE).

    Bounded (the newest STATS_WINDOW samples): an unbounded list grows ~0.4 MB/min per agent, which
    a long flight (the soak, bench.soak) sees as a leak."""

    latency_s: deque[float] = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))
    """Own-position receipt -> setpoint handed to MAVSDK, per FORMATION tick."""
    zenoh_oneway_s: deque[float] = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))
    """Sender wall time -> receive time of neighbour/leader states (same-host clocks)."""
    sample_age_s: deque[float] = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))
    """Age at the FORMATION tick of the older of the own position/velocity samples it used. Above
    half a period the tick ran on the previous period's sample (it arrived after the tick began)."""
    period_s: float = 0.02
    sample_waits: int = 0
    """Ticks that waited (timing.late_sample_wait_s) for a late own-state sample."""
    watchdog_trips: int = 0

    def summary(self, sched: TickScheduler) -> dict[str, Any]:
        s: dict[str, Any] = dict(sched.stats())
        s["latency_p50_ms"] = percentile(self.latency_s, 50) * 1e3
        s["latency_p99_ms"] = percentile(self.latency_s, 99) * 1e3
        s["sample_age_p50_ms"] = percentile(self.sample_age_s, 50) * 1e3
        s["sample_age_p99_ms"] = percentile(self.sample_age_s, 99) * 1e3
        ages = list(self.sample_age_s)
        s["sample_waits"] = self.sample_waits
        s["previous_sample_pct"] = (100.0 * sum(a > 0.5 * self.period_s for a in ages) / len(ages)
                                    if ages else float("nan"))
        s["zenoh_p50_ms"] = percentile(self.zenoh_oneway_s, 50) * 1e3
        s["zenoh_p99_ms"] = percentile(self.zenoh_oneway_s, 99) * 1e3
        s["watchdog_trips"] = self.watchdog_trips
        return s


def _state_of(drone_id: int) -> Callable[[Any], bool]:
    """Accept only drone_id's own state messages on its key (a forged sender id is dropped)."""
    return lambda m: isinstance(m, StateMsg) and m.drone_id == drone_id


def _newer_msg(new: Any, held: Any) -> bool:
    """The bus slot's ordering: the core's own (sequence, or a restart's jump in time)."""
    return is_newer(new, held)


class Agent:
    """One drone's agent. `flight_id`: the id of this flight's log folder (default: a new one);
    `chaos_file`: `ddsmc chaos`'s fault-injection seam (agent/io/chaos_bus.py, loopback only)."""

    def __init__(self, plan: SwarmPlan, notifier: Notifier | None = None,
                 clock: Callable[[], float] = time.monotonic, *, flight_id: str | None = None,
                 chaos_file: str | None = None, environ: Mapping[str, str] | None = None) -> None:
        self.plan = plan
        self.cfg = plan.config
        self.notifier = notifier or NullNotifier()
        self.clock = clock
        self.core = AgentCore(plan.core_settings())
        self.epoch = new_epoch()
        """This process's sender epoch on every state message (a restart is heard at once)."""
        self.flight_id = flight_id or new_flight_id(self.cfg.swarm)
        self._flight_id_pinned = flight_id is not None
        """Given on the command line: kept. Otherwise the leader's id replaces it while on the ground."""
        self._log_entities: list[Any] = []
        self.chaos_file = chaos_file
        self.log_root = self.cfg.flight_log.root(os.environ if environ is None else environ)
        self.flight_log: FlightLog | None = None
        self.stats = AgentStats()
        self.stop_event = asyncio.Event()
        self.sched: TickScheduler | None = None
        self._vehicle: dict[str, bool] = {"connected": False, "healthy": False, "armed": False, "in_air": False}
        self.vehicle = VehicleWatch(plan.drone_id)
        """Battery, GPS, EKF, PX4 mode and the clock against GPS time, as the autopilot reports them."""
        self.preflight = PreflightGate(plan, self.cfg.mavlink.preflight, self.vehicle)
        self._action_task: asyncio.Task[None] | None = None
        self.link = MavsdkLink(self.cfg.mavlink.url, self.cfg.origin.as_tuple())
        self.bus: ZenohBus | None = None
        hz = self.cfg.zenoh.proximity_rate_hz  # the state also goes out on the proximity key (see run())
        self._proximity = RateSlots(hz if hz < self.cfg.rate_hz else None)

    # -- inputs ------------------------------------------------------------------------------
    def _on_status(self, key: str, value: Any) -> None:
        self._vehicle[key] = value

    def _recv_wall(self, recv_t: float) -> float:
        return time.time() - (self.clock() - recv_t)

    def _on_peer(self, msg: StateMsg, recv_t: float) -> None:
        wall = self._recv_wall(recv_t)
        if self.core.on_peer(msg, recv_t, transit_time(wall, msg.t, self._transit_max_s()), wall):
            self.stats.zenoh_oneway_s.append(wall - msg.t)

    def _on_leader(self, msg: LeaderMsg, recv_t: float) -> None:
        wall = self._recv_wall(recv_t)
        if self.core.on_leader(msg, recv_t, transit_time(wall, msg.t, self._transit_max_s()), wall):
            self.stats.zenoh_oneway_s.append(wall - msg.t)

    def _on_proximity(self, msg: StateMsg, recv_t: float) -> None:
        self.core.on_proximity(msg, recv_t, self._recv_wall(recv_t))

    def _on_command(self, msg: CommandMsg | GraphMsg, recv_t: float) -> None:
        if isinstance(msg, GraphMsg):
            self.core.on_graph(msg, recv_t)
        else:
            self.core.on_command(msg, recv_t)

    def _transit_max_s(self) -> float:
        return self.vehicle.clock.transit_max_s(self.cfg.transit_compensation_max_s)

    def _on_flight_id(self, flight_id: str) -> None:
        """The leader's id for this mission (<swarm>/flight): the log folder moves to it while on the ground."""
        if flight_id == self.flight_id or self._flight_id_pinned or self.log_root is None:
            return
        if self.core.sm.phase not in (Phase.CONNECTING, Phase.WAIT_HEALTHY, Phase.READY):
            return  # airborne: one folder per flight, never split mid-air
        log.info("drone %d: flight id %s from the leader (was %s)", self.plan.drone_id, flight_id, self.flight_id)
        old, self.flight_id = self.flight_log, flight_id
        self._open_flight_log()
        if old is not None:  # its writer thread flushes and joins off the loop
            asyncio.get_running_loop().run_in_executor(None, old.close)

    def _serve_logs(self, session: Any) -> None:
        """The flight-log queryable and the flight-id subscription (agent/io/flight_logs_zenoh.py)."""
        if self.log_root is None:
            return
        loop = asyncio.get_running_loop()

        def on_flight(sample: Any) -> None:  # Zenoh thread
            fid = decode_flight_id(sample.payload.to_bytes())
            if fid is not None:
                with contextlib.suppress(RuntimeError):  # the loop closed during shutdown
                    loop.call_soon_threadsafe(self._on_flight_id, fid)

        self._log_entities = [serve_logs(session, self.cfg.swarm, self.plan.drone_id, self.log_root / "flights"),
                              session.declare_subscriber(flight_key(self.cfg.swarm), on_flight)]

    def _inputs(self, now: float, late_s: float) -> TickInputs:
        v = self._vehicle
        mode = self.vehicle.mode or None  # PX4's mode: authoritative (PILOT / AUTOPILOT)
        return TickInputs(now, time.time(), VehicleStatus(v["connected"], v["healthy"], v["armed"], v["in_air"],
                                                          flight_mode=mode,
                                                          preflight=self.preflight.poll(now, v["healthy"])),
                          late_s, self.vehicle.battery_pct,
                          None if self.flight_log is None else self.flight_log.problem)

    # -- actions -----------------------------------------------------------------------------
    async def _run_action(self, a: Action) -> None:
        ok, detail = True, ""
        try:
            if a.kind is ActionKind.ARM:
                await self.link.arm()
            elif a.kind is ActionKind.TAKEOFF:
                p, _, _ = self.core.own_state(self.clock())
                await self.link.takeoff(relative_takeoff_altitude(a.altitude_m or 0.0, p))
            elif a.kind is ActionKind.START_OFFBOARD:
                await self.link.start_offboard()
            elif a.kind is ActionKind.HOLD:
                await self.link.hold()
            elif a.kind is ActionKind.LAND:
                await self.link.land()
            elif a.kind is ActionKind.RELEASE:
                await self.link.zero_velocity()  # PX4's mode is left as the pilot or PX4 set it
        except Exception as exc:
            ok, detail = False, f"{type(exc).__name__}: {exc}"
            log.warning("drone %d: %s failed: %s", self.plan.drone_id, a.kind.value, detail)
            if self.flight_log is not None:
                self.flight_log.fault(self.clock(), f"action {a.kind.value} failed", detail)
        self.core.action_done(self.clock(), a.kind, ok, detail)

    def _start_action(self, a: Action) -> None:
        log.info("drone %d: action %s", self.plan.drone_id, a.kind.value)
        self._action_task = asyncio.create_task(self._run_action(a), name=f"action-{a.kind.value}")

    async def _wait_action(self, timeout_s: float = 10.0) -> None:
        if self._action_task is not None and not self._action_task.done():
            with contextlib.suppress(asyncio.TimeoutError, Exception):
                await asyncio.wait_for(asyncio.shield(self._action_task), timeout_s)

    # -- the control loop ----------------------------------------------------------------------
    def _carry_out(self, rec: TickRecord) -> None:
        """Everything a tick's record asks of the outside world, most urgent first."""
        assert self.bus is not None
        if rec.setpoint is not None:
            self.link.set_velocity_now(rec.setpoint)
            p_t, age = rec.own.position_t, rec.own.age_s
            if p_t is not None:
                self.stats.latency_s.append(self.clock() - p_t)
                if age is not None:
                    self.stats.sample_age_s.append(age)
        self.bus.publish(state_key(self.cfg.swarm, self.plan.drone_id), msg := state_message(rec, self.epoch))
        if self._proximity.due(rec.wall):
            self.bus.publish(proximity_key(self.cfg.swarm, self.plan.drone_id), msg)
        if self.flight_log is not None:  # after the setpoint and the state message: on neither's path
            self.flight_log.put(rec)
        for a in rec.actions:
            self._start_action(a)
        for tr in rec.transitions:
            self.notifier.status(f"{tr.target.name}: {tr.reason}")

    async def _control_loop(self, watchdog: LoopWatchdog) -> None:
        timing = self.cfg.timing
        period = 1.0 / self.cfg.rate_hz
        sched = self.sched = TickScheduler(period, self.clock())
        planner = TickPlanner(period, timing.telemetry_rate_hz, timing.phase_lock, timing.late_sample_wait_s)
        overruns = OverrunReport()
        self.stats.period_s = period
        assert self.bus is not None
        while not self.stop_event.is_set():
            now = self.clock()
            sched.begin(now)
            late_s = sched.jitter_s[-1]
            self.link.drain_telemetry()
            while not isinstance(plan := planner.plan(self.clock(), self.core.position_t, self.core.velocity_t), Run):
                await asyncio.sleep(max(0.0, plan.until - self.clock()))
                self.link.drain_telemetry()
            if plan.waited:
                now = self.clock()
            if plan.align_to is not None:
                sched.align(plan.align_to, lead_s=timing.phase_lock_lead_s)
            self.bus.drain()
            lg = self.flight_log
            if lg is not None and lg.wants_snapshot():
                # Between two ticks: the controller's state the log's next segment starts from.
                lg.snapshot(now, time.time(), self.core.controller_snapshot())
            rec = self.core.tick(self._inputs(now, late_s))
            self._carry_out(rec)
            watchdog.last_tick = now
            self.stats.sample_waits = planner.waits
            if rec.phase is Phase.ABORTED:
                log.error("drone %d: aborted, agent exits", self.plan.drone_id)
                return
            nxt = sched.end(self.clock())
            _, warning = overruns.check(now, sched.overruns, sched.missed)
            if warning is not None:
                log.warning("drone %d: %s", self.plan.drone_id, warning)
            # The loop made progress: a late tick is still alive (a throttled CPU or a flooded key
            # must not get a flying agent killed); a loop that stops ticking stops pinging.
            self.notifier.watchdog()
            await sleep_until(nxt, self.clock, timing.wake_margin_s)

    def _open_flight_log(self) -> None:
        if self.log_root is None:
            return
        assert self.bus is not None
        cfg, spec = self.cfg, self.cfg.flight_log
        publish = None
        if spec.diag_rate_hz > 0:
            pub = self.bus.session.declare_publisher(diag_key(cfg.swarm, self.plan.drone_id),
                                                     congestion_control=zenoh.CongestionControl.DROP)
            publish = pub.put
        flights = self.log_root / "flights"
        apply_retention(flights, flights / self.flight_id, time.time(), int(spec.retain_gb * 2**30),
                        spec.retain_days * 86400.0)
        self.flight_log = FlightLog(flights / self.flight_id, self.plan.drone_id, self.flight_id,
                                    self.core.controller_info(), self.core.controller_snapshot(),
                                    neighbours=self.plan.neighbours, rrd=spec.rrd, publish=publish,
                                    diag_rate_hz=spec.diag_rate_hz, vehicle=self.vehicle.info,
                                    max_segment_bytes=int(spec.max_segment_mb * 2**20),
                                    max_rrd_bytes=int(spec.max_rrd_mb * 2**20),
                                    rrd_rate_hz=spec.rrd_rate_hz if spec.rrd_rate_hz < cfg.rate_hz else None)

    async def run(self) -> int:
        """Fly until stopped; returns the process exit code."""
        cfg, plan = self.cfg, self.plan
        loop = asyncio.get_running_loop()
        watchdog = LoopWatchdog(cfg.timeouts.loop_stall_s, self.link, self.stats)
        try:
            # Polled: the control tick drains the bus. Full rate from every drone this one may come to
            # hear when others leave (agent/control/replan.py: those upstream of it); the rest on their
            # proximity keys (zenoh.proximity_rate_hz): a 50 Hz state goes only to who needs it (0144).
            heard = full_rate_sources(plan.drone_id, plan.graph, plan.spares, plan.spare)
            others = [j for j in plan.ids if j != plan.drone_id and j not in heard]
            bus = ZenohBus(cfg.zenoh, loop, NodeIdentity(cfg.swarm, drone_cn(plan.drone_id), tuple(plan.ids)),
                           polled=True)
            # Fault-injection seam for `ddsmc chaos` (agent/io/chaos_bus.py): the bus itself unless a
            # chaos file is given, and then refused for any non-loopback endpoint.
            self.bus = maybe_wrap(bus, [*cfg.zenoh.listen, *cfg.zenoh.connect], loop, self.chaos_file)
            for j in heard:
                self.bus.subscribe(state_key(cfg.swarm, j), self._on_peer, accept=_state_of(j), newer=_newer_msg)
            # Every other drone, for the separation guard (one subscription a key: one slot a key, no race).
            for j in others:
                self.bus.subscribe(proximity_key(cfg.swarm, j), self._on_proximity, accept=_state_of(j),
                                   newer=_newer_msg)
            self.bus.subscribe(leader_key(cfg.swarm), self._on_leader, accept=lambda m: isinstance(m, LeaderMsg),
                               newer=_newer_msg)
            self.bus.subscribe(command_key(cfg.swarm), self._on_command,
                               accept=lambda m: isinstance(m, CommandMsg | GraphMsg), queue=True)
            self._open_flight_log()
            self._serve_logs(bus.session)
            log.info("drone %d: zenoh up (%s), connecting MAVLink %s", plan.drone_id, cfg.zenoh.mode, cfg.mavlink.url)
            await self.link.connect(cfg.mavlink.connect_timeout_s)
            self._vehicle["connected"] = True
            await self.link.start_telemetry(cfg.timing.telemetry_rate_hz, self.core.on_position,
                                            self.core.on_velocity, self._on_status)
            assert self.link.telemetry is not None
            self.vehicle.start(self.link.telemetry)
            self.preflight.start(self.link.system, self.clock)  # READY waits for its verdict
            self.notifier.ready()
            watchdog.start()
            freeze_startup_objects()
            await self._control_loop(watchdog)
            return 0 if self.core.sm.phase is not Phase.ABORTED else 3 if self.preflight.blocked else 1
        finally:
            self.notifier.stopping()
            if self.flight_log is not None:
                self.flight_log.close()
            self.vehicle.stop()
            self.preflight.stop()
            await self._shutdown()
            watchdog.stop()
            for ent in self._log_entities:
                with contextlib.suppress(Exception):  # closing goes on whatever one entity says
                    ent.undeclare()
            if self.bus is not None:
                self.bus.close()
            await self.link.close()
            if self.sched is not None:
                s = self.stats.summary(self.sched)
                log.info("drone %d: loop %d ticks, %d missed, jitter p99 %.2f ms, latency p50 %.2f p99 %.2f ms, "
                         "zenoh p99 %.2f ms, own sample age p50 %.2f p99 %.2f ms (%.1f %% of ticks on the previous "
                         "period's)", plan.drone_id, s["ticks"], s["missed"], s["jitter_p99_ms"],
                         s["latency_p50_ms"], s["latency_p99_ms"], s["zenoh_p99_ms"], s["sample_age_p50_ms"],
                         s["sample_age_p99_ms"], s["previous_sample_pct"])

    async def _shutdown(self) -> None:
        """Never leave MAVSDK streaming a formation velocity: zero it, then hold or land."""
        await self._wait_action()
        if self.link.action is None:
            return
        with contextlib.suppress(Exception):
            await self.link.zero_velocity()
        for a in self.core.shutdown(self.clock(), self.cfg.on_shutdown):
            self._start_action(a)
            await self._wait_action()
        if self.link.streaming:  # e.g. an ACK timed out above: at least stop re-sending
            with contextlib.suppress(Exception):
                await self.link.stop_offboard()


def write_stats(agent: Agent, path: str) -> None:
    import json

    if agent.sched is None:
        return
    s = agent.stats.summary(agent.sched)
    s["drone_id"] = agent.plan.drone_id
    s["cpu_s"] = time.process_time()
    with open(path, "w") as fh:
        json.dump({k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in s.items()}, fh)


async def run_agent(plan: SwarmPlan, notifier: Notifier | None = None, stats_path: str | None = None, *,
                    flight_id: str | None = None, chaos_file: str | None = None) -> int:
    # The flight-log writer and the Zenoh/MAVSDK callbacks share the GIL with the control loop;
    # a waiting tick gets it back within 1 ms instead of CPython's default 5 ms switch interval.
    sys.setswitchinterval(0.001)
    agent = Agent(plan, notifier, flight_id=flight_id, chaos_file=chaos_file)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, agent.stop_event.set)
    try:
        return await agent.run()
    finally:
        if stats_path:
            write_stats(agent, stats_path)

