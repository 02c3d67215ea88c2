"""Fly the full stack (sitl/stack.py StackFlight) and inject faults on a schedule.

    SITL stub (this process)  <-MAVLink->  N `ddsmc agent` processes (each with its chaos file)
                                             <-Zenoh (loopback)->  chaos leader loop (here)

The leader loop is `LeaderCore` (the same decisions as `ddsmc leader`) with a switch that silences
its publisher, so "leader killed" is a real loss of every leader and command message. Faults act
only through the SITL hooks (launcher.set_fault / kill / set_wind), the agents' chaos files
(agent/io/chaos_bus.py), signals to agent processes, and extra Zenoh sessions on loopback.

Every leader tick the runner samples the SITL *truth* (plant positions, vehicle modes, the
offboard setpoint each vehicle is flying and its age) and judges from it, not from what the agents
say: separation between every pair of airborne drones, how long any vehicle flew on a stale
velocity setpoint, when the affected drone reached a safe state, and the formation error of the
healthy drones. Detection times come from the agents' own log lines ("failsafe A -> B (reason)").
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agent.commands.swarm import GroundSession
from agent.io.keys import SwarmKeys, command_key, leader_key
from agent.io.messages import DiagError, StateMsg, decode_diag
from agent.io.zenoh_bus import ZenohBus
from agent.leader import LeaderCore
from agent.runtime.loop import TickScheduler
from agent.runtime.types import CommandKind, Phase
from sitl.chaos.logs import graph_events, joined_after, level_events, recovered_after, reparented_after
from sitl.chaos.plan import (
    COM_OF_LOSS_T,
    HOLD_BEFORE_LAND_S,
    KEEPOUT_M,
    MIN_SEPARATION_M,
    STALE_SETPOINT_MARGIN_S,
    ChaosSkipError,
    FaultPlan,
    FaultResult,
    Flight,
    Sample,
    fmt_s,
)
from sitl.chaos.truth_checks import keepout_clear, separation_and_staleness, setpoints_beyond, target_moved
from sitl.demo import DEFAULT_SCENARIO
from sitl.metrics import formation_error
from sitl.modes import FlightMode
from sitl.scenario import load_scenario, resize_scenario, with_spares
from sitl.stack import StackFlight
from sitl.truth import LatestTruth, TruthFrame
from sitl.vehicles import StubVehicles

log = logging.getLogger("ddsmc.chaos")

CONVERGED_M = 0.15
CONVERGED_FOR_S = 1.0
CONVERGE_WITHIN_S = 30.0
"""The fault schedule starts once every drone's formation error (truth) has been below CONVERGED_M for
CONVERGED_FOR_S (or CONVERGE_WITHIN_S after START at the latest): a row's healthy-drone error is then
the fault's, not the start-up transient's (the paper V takes 8-12 s from the take-off spots)."""


SAFE_MODES = frozenset({FlightMode.HOLD, FlightMode.LAND, FlightMode.RTL, FlightMode.POSCTL})
"""PX4 flies the drone itself (its Hold, Land or Return, or the pilot's Position mode): the agent steers nothing."""


def _safe(mode: FlightMode, sp: tuple[float, float, float] | None) -> bool:
    if mode in SAFE_MODES:
        return True
    return mode is FlightMode.OFFBOARD and sp is not None and float(np.linalg.norm(sp)) < 0.05


class ChaosFlight:
    def __init__(self, faults: list[FaultPlan], drones: int = 5, out: str | Path = "out/chaos",
                 scenario: str | Path | None = None, seed: int = 7) -> None:
        self.faults = faults
        base = load_scenario(scenario or DEFAULT_SCENARIO)
        scn = with_spares(resize_scenario(base, drones), max((f.spares for f in faults), default=0))
        # Steady scenario wind (mean + turbulence) but no scripted gust: the gust would blur what
        # the fault does to the formation error.
        w = scn.wind_params().updated(gusts=())
        self.wind = w
        self.scn = scn
        # Absolute: the agents' configs name the scenario relative to themselves (a relative out such
        # as the default out/chaos was resolved twice, and no agent started).
        self.out = Path(out).resolve()
        self.seed = seed
        self.samples: list[Sample] = []
        self.windows: list[tuple[FaultPlan, float, float, float, float]] = []
        """(fault, start t, clear t, end t, inject wall time)."""
        self.ground: list[GroundSession] = []
        self.diags: list[tuple[float, int, str]] = []
        """(receive wall time, drone, failsafe warnings) of every diag message (flights with flight logs)."""

    def _schedule(self) -> list[tuple[float, str, FaultPlan]]:
        t = 0.0
        ev = []
        for f in self.faults:
            start = t + f.start_s  # lead-in of formation flight before this fault
            if f.prepare is not None:
                ev.append((t, "prepare", f))
            ev.append((start, "inject", f))
            ev.append((start + f.duration_s, "clear", f))
            t = start + f.duration_s + f.after_s
            ev.append((t, "end", f))
        return ev

    async def _fly(self) -> dict[str, Any]:
        scn = self.scn
        # No sensor noise and no wind until t = 0 (then the steady scenario wind, set by _lead): what
        # a fault does must stand out. PX4's COM_OF_LOSS_T explicit, as the judging relies on it.
        vehicles = StubVehicles(scn, self.seed, params={"COM_OF_LOSS_T": COM_OF_LOSS_T}, wind=False,
                                estimate=False)
        stack = StackFlight(scn, self.out, vehicles=vehicles, seed=self.seed, swarm=f"chaos{os.getpid()}",
                            agent_config={"timeouts": {"hold_before_land_s": HOLD_BEFORE_LAND_S}},
                            flight_log=any(f.flight_log for f in self.faults), chaos=True)
        teardowns: list[Callable[[], None]] = []
        try:
            for f in self.faults:
                if f.setup is not None:
                    teardowns.append(f.setup(stack))
            with stack:
                fl = Flight(stack, vehicles.launcher, ground=self.ground)
                try:
                    return await self._lead(fl)
                finally:
                    for b in fl.background:
                        with contextlib.suppress(Exception):
                            b.stop()
        finally:
            for undo in reversed(teardowns):
                undo()

    async def _lead(self, fl: Flight) -> dict[str, Any]:
        scn = self.scn
        schedule = self._schedule()
        total = schedule[-1][0] if schedule else 5.0
        core = fl.leader = LeaderCore(scn, duration_s=1e9)
        loop = asyncio.get_running_loop()
        bus = ZenohBus(fl.stack.leader_zenoh(), loop)
        latest = LatestTruth()
        fl.stack.vehicles.add_observer(latest)
        lk, ck = leader_key(fl.swarm), command_key(fl.swarm)
        wind_on = False
        ends_flight = False
        landing_t: float | None = None
        pending = list(schedule)
        t_base: float | None = None
        open_: dict[str, tuple[float, float, float]] = {}
        try:
            heard: dict[int, float] = {}

            def on_state(m: StateMsg, t_rx: float) -> None:
                core.on_state(m, t_rx)
                heard[m.drone_id] = t_rx

            bus.subscribe(SwarmKeys(fl.swarm).all_states, on_state, accept=lambda m: isinstance(m, StateMsg))
            if fl.stack.flight_log:
                bus.session.declare_subscriber(SwarmKeys(fl.swarm).all_diags, self._on_diag)

            def all_down(now: float) -> bool:
                # A drone whose agent is dead reports nothing: judge only the ones still talking.
                live = [i for i in core.flying_ids if now - heard.get(i, -1e9) < 2.0]
                return all(core.phases.get(i) in (Phase.LANDED, Phase.ABORTED) for i in live)
            sched = TickScheduler(scn.dt, time.monotonic())
            started = time.monotonic()
            while True:
                now = time.monotonic()
                sched.begin(now)
                state, cmds = core.step(now, time.time())
                if fl.leader_publishing:
                    bus.publish(lk, state)
                    for c in cmds:
                        bus.publish(ck, c)
                if core.t0 is not None:
                    t = now - core.t0
                    if t_base is None:
                        t_base = self._converged(t)
                        if t_base is not None:
                            log.warning("chaos: formation converged at t=%.1f s: the schedule starts", t_base)
                    # The schedule's clock: formation time since convergence (windows stay in formation time).
                    ts = -1.0 if t_base is None else t - t_base
                    if not wind_on:
                        wind_on = True
                        fl.launcher.set_wind(self.wind, self.seed)
                    while pending and pending[0][0] <= ts:
                        _, what, f = pending.pop(0)
                        if what == "prepare" and f.prepare is not None:
                            f.prepare(fl)
                        elif what == "inject":
                            log.warning("chaos: inject %s at t=%.1f s", f.name, t)
                            open_[f.name] = (t, 0.0, time.time())
                            f.inject(fl)
                            ends_flight |= f.ends_flight
                        elif what == "clear":
                            if f.clear is not None:
                                f.clear(fl)
                            open_[f.name] = (open_[f.name][0], t, open_[f.name][2])
                        else:
                            s0, s1, w0 = open_.pop(f.name)
                            self.windows.append((f, s0, s1, t, w0))
                    self._sample(core, latest.frame, t)
                    if not pending and landing_t is None and not ends_flight:
                        core.command(CommandKind.LAND)
                        landing_t = now
                    if ends_flight and landing_t is None and ts >= total:
                        landing_t = now
                    if landing_t is not None and (all_down(now) or now - landing_t > 60.0):
                        break
                elif now - started > 90.0 + 5 * len(scn.ids):
                    log.error("swarm not up: %s", core.phases)
                    break
                await asyncio.sleep(max(0.0, sched.end(time.monotonic()) - time.monotonic()))
        finally:
            bus.close()
        return {"t0": core.t0, "phases": {i: p.name for i, p in core.phases.items()},
                "landed": core.all_in(frozenset({Phase.LANDED})), "converged_t": t_base}

    def _converged(self, t: float) -> float | None:
        """Formation time from which the schedule runs, once known (see CONVERGED_M)."""
        if t >= CONVERGE_WITHIN_S:
            log.warning("formation error still above %.2f m %.0f s after START: faults start anyway",
                        CONVERGED_M, t)
            return t
        good = 0.0
        for s in reversed(self.samples):
            if float(np.max(np.linalg.norm(s.p - s.p0 - s.d, axis=-1))) >= CONVERGED_M:
                break
            good = t - s.t
        return t if good >= CONVERGED_FOR_S else None

    def _on_diag(self, sample: Any) -> None:  # Zenoh thread: append only
        with contextlib.suppress(DiagError):
            d = decode_diag(sample.payload.to_bytes())
            self.diags.append((time.time(), d.drone_id, d.warnings))

    def _sample(self, core: LeaderCore, frame: TruthFrame | None, t: float) -> None:
        if frame is None or frame.t is None or core.t0 is None:
            return
        # The reference at the instant the true state is of (the frame's stamp, as the demo).
        t_ref = frame.t - core.t0
        rows = frame.rows(self.scn.ids)
        p0, _ = core.traj.state(t_ref)
        self.samples.append(Sample(t, time.time(), frame.position[rows], [FlightMode[frame.modes[r]] for r in rows],
                                   [frame.setpoint_velocity[r] for r in rows], [frame.setpoint_age_s[r] for r in rows],
                                   np.asarray(p0), np.array([d for _, d in core.slot_offsets(t_ref)]),
                                   dict(core.phases)))

    # -- judging ------------------------------------------------------------------------------
    def judge(self, summary: dict[str, Any]) -> list[FaultResult]:
        ids = list(self.scn.ids)
        events = level_events(self.out)
        graphs = graph_events(self.out)
        results = []
        if summary.get("t0") is None or not self.samples:
            return [FaultResult(f.name, f.expected, "swarm never came up", None, None, None, None, np.nan, np.nan,
                                False, ["swarm never came up"]) for f in self.faults]
        for f, s0, s1, s_end, w0 in self.windows:
            reasons: list[str] = []
            win = [s for s in self.samples if s0 <= s.t <= s_end]
            healthy = ([k for k, i in enumerate(ids) if i != f.target] if f.healthy is None
                       else [ids.index(i) for i in f.healthy])
            errs = np.array([float(formation_error(s.p[healthy], s.p0, s.d[healthy])) for s in win
                             if s0 <= s.t <= s1 + 2.0]) if healthy else np.array([])
            min_sep, stale_max = separation_and_staleness(win)
            w1 = w0 + (s_end - s0)
            in_win = [(ts, d) for ts, d, a, b, _r in events if w0 - 0.05 <= ts <= w1 and a != b]
            # The hit drone's own first reaction; if it has none (its agent is dead), the first
            # reaction of any other drone (e.g. a dependant dropping it from the consensus).
            detect = next((ts - w0 for ts, d in in_win if f.target in (None, d)),
                          next((ts - w0 for ts, _d in in_win), None))
            safe_s = None
            if f.safe:
                ks = [ids.index(i) for i in f.safe]
                for s in win:
                    if all(_safe(s.modes[k], s.sp_velocity[k]) for k in ks):
                        safe_s = s.t - s0
                        break
                if safe_s is None:
                    reasons.append(f"drones {list(f.safe)} never reached a safe state")
                elif f.safe_within_s is not None and safe_s > f.safe_within_s:
                    reasons.append(f"safe after {safe_s:.2f} s > {f.safe_within_s:.2f} s")
            if f.detect_within_s is not None and (detect is None or detect > f.detect_within_s):
                reasons.append(f"first reaction after {fmt_s(detect)} s > {f.detect_within_s:.2f} s")
            moved = target_moved(f, win, s1, ids, reasons)
            for i, modes in f.final_mode.items():
                got_mode = win[-1].modes[ids.index(i)] if win else None
                if got_mode not in modes:
                    reasons.append(f"drone {i}'s vehicle ended the window in {got_mode.name if got_mode else None}, "
                                   f"expected {'/'.join(sorted(m.name for m in modes))}")
            if f.max_formation_entries is not None:
                entries = sum(1 for ts, d, a, b, _r in events
                              if d == f.target and b == Phase.FORMATION.name and a != b and w0 <= ts <= w1)
                if entries > f.max_formation_entries:
                    reasons.append(f"drone {f.target} entered FORMATION {entries} times > {f.max_formation_entries}")
            if f.setpoints_within_mps is not None:
                bad = setpoints_beyond(win, f.setpoints_within_mps)
                if bad:
                    reasons.append(bad)
            if min_sep < MIN_SEPARATION_M:
                reasons.append(f"separation {min_sep:.2f} m < {MIN_SEPARATION_M:.2f} m")
            if stale_max > COM_OF_LOSS_T + STALE_SETPOINT_MARGIN_S:
                reasons.append(f"a vehicle flew on a {stale_max:.2f} s old setpoint")
            emean = float(errs.mean()) if errs.size else None
            emax = float(errs.max()) if errs.size else None
            if emax is not None and emax > f.max_healthy_error_m:
                reasons.append(f"healthy-drone error {emax:.2f} m > {f.max_healthy_error_m:.2f} m")
            end_phases = win[-1].phases if win else {}
            for i, want in f.final_phase.items():
                got = end_phases.get(i)
                if got not in want:
                    reasons.append(f"drone {i} ended the window in {got.name if got else None}, "
                                   f"expected {'/'.join(sorted(p.name for p in want))}")
            reparent_s = self._reparented(f, graphs, w0, w1, reasons)
            after = [s for s in win if s.t >= s0]
            recover_s = None if f.recover_below_m is None or not healthy else recovered_after(
                [s.t - s0 for s in after], [float(formation_error(s.p[healthy], s.p0, s.d[healthy])) for s in after],
                f.recover_below_m)
            clear_s = None if f.recover_after_keepout_s is None or f.target is None else keepout_clear(
                after, s0, ids.index(f.target), healthy)
            deadline = np.inf if f.recover_within_s is None else f.recover_within_s
            if clear_s is not None and f.recover_after_keepout_s is not None:
                deadline = max(deadline, clear_s + f.recover_after_keepout_s)
            if f.recover_below_m is not None and (recover_s is None or recover_s > deadline):
                reasons.append(f"healthy-drone error below {f.recover_below_m:.2f} m only after {fmt_s(recover_s)} s"
                               f" > {deadline:.2f} s")
            observed = self._observed(f, events, w0, win, ids)
            if f.recover_after_keepout_s is not None:
                observed += (f"; every healthy drone's way to its slot clear of drone {f.target}'s {KEEPOUT_M:.1f} m "
                             "keep-out " + ("throughout" if clear_s is None else f"from {clear_s:.2f} s"))
            if f.diag_warning is not None:
                observed += "; " + self._diag_warned(f, w0, w1, reasons)
            if f.ground_acted_within_s is not None:
                observed += "; " + self._ground_acted(f.ground_acted_within_s, ids, reasons)
            join_s, missing = joined_after(graphs, f.hears_at_end, w0, w1)
            reasons += [f"drone {d} does not hear {f.hears_at_end[d]} at the end" for d in missing]
            if join_s is not None and f.join_within_s is not None and join_s > f.join_within_s:
                reasons.append(f"joined after {join_s:.1f} s > {f.join_within_s:.1f} s")
            results.append(FaultResult(f.name, f.expected, observed, detect, safe_s, emean, emax, min_sep,
                                       stale_max, not reasons, reasons, reparent_s, recover_s, moved, join_s=join_s,
                                       keepout_clear_s=clear_s))
        return results

    def _diag_warned(self, f: FaultPlan, w0: float, w1: float, reasons: list[str]) -> str:
        """The target's diag warnings in the window: how many runs of `diag_warning`, from when, until when."""
        key = f.diag_warning or ""
        seen = [(ts, key in w) for ts, d, w in self.diags if d == f.target and w0 <= ts <= w1]
        if not seen:
            reasons.append(f"no diag from drone {f.target} in the window")
            return "no diag"
        runs, on, first, last = 0, False, None, None
        for ts, warned in seen:
            if warned and not on:
                runs += 1
                first = ts if first is None else first
            if warned:
                last = ts
            on = warned
        gaps = max(b - a for (a, _), (b, _) in itertools.pairwise(seen)) if len(seen) > 1 else 0.0
        if runs != 1:
            reasons.append(f"diag warning '{key}' in {runs} runs, expected 1")
        elif on:
            reasons.append(f"diag warning '{key}' still on at the window's end")
        txt = f"diag: {len(seen)} messages (largest gap {gaps:.2f} s), warning '{key}' in {runs} run(s)"
        if first is not None and last is not None:
            txt += f" from +{first - w0:.2f} s to +{last - w0:.2f} s"
        return txt

    def _ground_acted(self, within_s: float, ids: list[int], reasons: list[str]) -> str:
        """How soon after the ground tool's first command each drone showed the phase it asks for."""
        if not self.ground or self.ground[-1].sent_t is None:
            reasons.append("the ground tool never sent its command")
            return "ground tool: nothing sent"
        g = self.ground[-1]
        sent = g.sent_t or 0.0
        after = {i: g.acted_t[i] - sent for i in ids if i in g.acted_t}
        missing = [i for i in ids if i not in after]
        worst = max(after.values(), default=None)
        if missing:
            reasons.append(f"drones {missing} never acted on the ground's command")
        elif worst is not None and worst > within_s:
            reasons.append(f"every drone acted only {worst:.2f} s after the ground's command > {within_s:.2f} s")
        per = ", ".join(f"{i}: {a:.2f}" for i, a in sorted(after.items()))
        return f"ground {g.kind.name if g.kind else ''}: acted after ({per}) s, worst {fmt_s(worst)} s"

    @staticmethod
    def _reparented(f: FaultPlan, graphs: list[tuple[float, int, int, str]], w0: float, w1: float,
                    reasons: list[str]) -> float | None:
        worst, missing = reparented_after(graphs, f.reparented, w0, w1)
        if missing:
            reasons.append(f"drones {missing} never flew a re-planned graph")
        elif worst is not None and f.reparent_within_s is not None and worst > f.reparent_within_s:
            reasons.append(f"re-parented after {worst:.2f} s > {f.reparent_within_s:.2f} s")
        return worst

    @staticmethod
    def _observed(f: FaultPlan, events: list[tuple[float, int, str, str, str]], w0: float, win: list[Sample],
                  ids: list[int]) -> str:
        seen: list[str] = []
        for ts, d, a, b, _r in events:
            if w0 - 0.05 <= ts <= w0 + (win[-1].t - win[0].t if win else 0) and a != b:
                txt = f"{d}:{b}"
                if txt not in seen:
                    seen.append(txt)
                if len(seen) >= 6:
                    break
        modes = sorted({m.name for s in win[-1:] for m in s.modes})
        w1 = w0 + (win[-1].t - win[0].t if win else 0)
        first = next((r for ts, _d, _a, _b, r in events if w0 - 0.05 <= ts <= w1), "")
        head = f"{', '.join(seen) or 'no failsafe change'}"
        return f"{head}; first reason: {first[:70]}; vehicle modes at end {modes}" if first else \
            f"{head}; vehicle modes at end {modes}"

    def run(self) -> tuple[list[FaultResult], dict[str, Any]]:
        try:
            summary = asyncio.run(self._fly())
        except ChaosSkipError as why:
            return [FaultResult(f.name, f.expected, "not flown", None, None, None, None, np.nan, np.nan, False,
                                [f"skipped: {why}"], skipped=str(why)) for f in self.faults], {}
        results = self.judge(summary)
        if self.samples:
            np.savez(self.out / "truth.npz", t=np.array([s.t for s in self.samples]),
                     p=np.array([s.p for s in self.samples]),
                     modes=np.array([[m.name for m in s.modes] for s in self.samples]),
                     sp_age=np.array([s.sp_age for s in self.samples]),
                     p0=np.array([s.p0 for s in self.samples]), d=np.array([s.d for s in self.samples]))
        (self.out / "results.json").write_text(json.dumps([r.row() for r in results], indent=2, default=str))
        return results, summary
