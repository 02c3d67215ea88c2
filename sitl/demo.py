"""`ddsmc demo`: the full stack on one machine (sitl/stack.py), judged and printed.

1. N PX4-like SITL vehicles start on the ground below their scenario start_m (calm air), one
   `ddsmc agent` process per drone (real MAVSDK, real Zenoh over loopback; with `--tls` over mutual
   TLS with the swarm ACL), the leader in this process.
2. The leader commands TAKEOFF; when every drone hovers at its starting slot it sends START and the
   trajectory clock starts: formation t = 0. The scenario's wind (gusts at their formation times) is
   switched on then, as the batch simulator has it from t = 0.
3. Every leader tick the vehicles' states give the formation error (sitl/truth.py, the one
   definition in sitl/metrics.py), on what their estimators report (what the agents fly on) and on
   the truth; after duration_s, LAND.
4. The table of the error at t = 2/5/10/30/50/70 s: paper / batch simulator / full stack. The
   batch flies the same seed: the same starts, gust times, turbulence and estimate errors.

Exit code 0 only if every drone came up, flew and landed, no agent failed, nothing diverged, the
formation held (mean error on the estimates over t >= 15 s below HELD_LIMIT_M) and, with the batch
comparison, the stack flew what the batch simulator predicts for the same seed: its mean error over
t >= 10 s (the second half of a shorter flight) on the estimates within AGREEMENT of the batch's
(+ 1 cm). On PX4's plant and PX4 SITL's estimate the paper's 0.1 m is not a bar the stack can be
held to by itself: the batch's own figure for the scenario is the reference
(the paper suite says where it stands against the paper).
"""

from __future__ import annotations

import asyncio
import json
import os
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.config import guard_settings, load_config
from agent.leader import LeaderCore
from agent.runtime.guard import GuardSettings
from sitl.geo import DEFAULT_SWARM_ORIGIN
from sitl.metrics import ERROR_TIMES_S, flight_metrics
from sitl.scenario import Scenario, load_scenario, resize_scenario, with_duration
from sitl.stack import ROOT, StackFlight, TickHook
from sitl.truth import FormationTruth
from sitl.vehicles import ExternalVehicles

DEFAULT_SCENARIO = ROOT / "configs/experiments/paper-gust-7.yaml"
HELD_LIMIT_M = 0.3
"""The demo fails if the mean formation error on the estimates over t >= 15 s is not below this (a
formation held off its slots, e.g. by forged states; healthy: about a decimetre)."""
AGREEMENT = 0.2
"""... or if the stack's mean error over the agreement window is not within 20 % (+ 1 cm) of the
batch's."""
AGREEMENT_FROM_S = 10.0
"""The agreement window: t >= 10 s, or the flight's second half if that is shorter (a 2 s window of
a 12 s flight is mostly noise)."""


def agreement_from(duration_s: float) -> float:
    """Formation time from which the stack's and the batch's mean errors are compared."""
    return min(AGREEMENT_FROM_S, duration_s / 2.0)
PAPER_GUST_7 = {"2": 1.842, "5": 0.760, "10": 0.098, "30": 0.089, "50": 0.085, "70": 0.082}
"""The paper's formation-error row for the 7 m/s gust (its table, metres)."""


@dataclass
class DemoResult:
    ok: bool
    metrics: dict[str, Any]
    batch: dict[str, Any] | None
    reasons: list[str]
    summary: dict[str, Any]


def stack_metrics(scn: Scenario, truth: FormationTruth, seed: int) -> dict[str, Any]:
    """metrics.json of a stack flight: the experiment CLI's keys, from the truth samples (and, under
    "estimate", the same on what the vehicles reported, where the backend knows it)."""
    if not truth.t:
        return {"error_at_s": {str(T): None for T in ERROR_TIMES_S}, "diverged": True}
    t = np.array(truth.t)
    changes, gusts = [c.t_s for c in scn.formation_changes], [g.t_s for g in scn.wind.all_gusts()]
    m = flight_metrics(t, np.array(truth.errors)[None], [seed], scn.event_times(), changes, gusts, scn.duration_s)
    est = np.array(truth.errors_estimate)
    if est.size and np.isfinite(est).all():
        m["estimate"] = flight_metrics(t, est[None], [seed], scn.event_times(), changes, gusts, scn.duration_s)
    m["controller"] = scn.controller.type
    m["scenario"] = scn.name
    m["seeds"] = [seed]
    return m


def agent_guard(config_path: Path) -> GuardSettings:
    """The separation guard and limits an agent flies with, read from the config it was given
    (resolved as the agent resolves it: its `safety` section under its plan's limits)."""
    plan = load_config(config_path)
    return guard_settings(plan.config.safety, plan.limits)


def verdict(summary: dict[str, Any], codes: dict[int, int], metrics: dict[str, Any],
            agreement: tuple[float, float] | None = None) -> list[str]:
    """Why the flight failed (empty: it succeeded). `agreement`: (stack, batch) mean estimate error
    over the agreement window."""
    reasons = []
    if summary.get("t0") is None:
        reasons.append("the swarm never came up")
    if not summary.get("landed"):
        reasons.append(f"not every drone landed: {summary.get('phases')}")
    if any(c != 0 for c in codes.values()):
        reasons.append(f"agent exit codes {list(codes.values())}")
    if metrics.get("diverged"):
        reasons.append("formation diverged")
    steady = metrics.get("estimate", metrics).get("steady_error_m")
    if steady is not None and not steady < HELD_LIMIT_M:
        # "Diverged" is a 50 m test; a formation held 20 m off (e.g. by forged states) is a failure too.
        reasons.append(f"steady formation error {steady:.3f} m >= {HELD_LIMIT_M} m")
    if agreement is not None:
        st, ba = agreement
        if not abs(st - ba) <= AGREEMENT * ba + 0.01:
            reasons.append(f"the stack's mean error, {st:.3f} m, is not within {AGREEMENT:.0%} of the "
                           f"batch's {ba:.3f} m")
    return reasons


def run_demo(drones: int = 5, scenario: str | Path | None = None, out: str | Path = "out/demo",
             duration_s: float | None = None, batch: bool = True, live: bool = True, tls: bool = False,
             hook: TickHook | None = None, px4: str | Path | None = None) -> DemoResult:
    """Fly the demo and print the table; `tls` secures Zenoh, `hook(core, now)` runs every leader tick.

    `px4`: a PX4 SITL build folder (sitl/px4.py): the drones are N real PX4 SIH instances powered up
    at the scenario's start positions instead of the stub, in calm air (SIH has no wind), judged on
    SIH's ground truth and on what PX4 reports; the batch column is then the scenario's seeds (the
    same estimate-error statistics, not the same draws)."""
    from rich.console import Console

    console = Console()
    base = with_duration(resize_scenario(load_scenario(scenario or DEFAULT_SCENARIO), drones), duration_s)
    if px4 is not None:
        base = calm(base)
    seed = base.seeds[0]
    # The flight of that seed: its own starts and gust times (Scenario.for_seed), as the batch flies it.
    scn = base.for_seed(seed)
    out = Path(out)
    last = [0.0]

    kind = "PX4 SITL (SIH)" if px4 is not None else "SITL"
    console.print(f"demo: {len(scn.drones)} {kind} vehicles + {len(scn.drones)} agent processes + leader, "
                  f"scenario {scn.name}, {scn.duration_s:.0f} s of formation, out {out}")
    if tls:
        console.print(f"zenoh: mutual TLS + access control, swarm CA and node certificates in {out / 'tls'}")
    with ExitStack() as stack:
        vehicles = None if px4 is None else stack.enter_context(px4_vehicles(Path(px4), scn, out / "px4"))
        flight = stack.enter_context(StackFlight(scn, out, seed=seed, swarm=f"demo{os.getpid()}", tls=tls,
                                                 vehicles=vehicles))

        def on_tick(core: LeaderCore, now: float) -> None:
            if hook is not None:
                hook(core, now)
            if live and now - last[0] >= 1.0:
                last[0] = now
                print_progress(console, scn, core, flight.truth, now)

        summary = asyncio.run(flight.fly(on_tick))
        codes = flight.stop_agents()
    metrics = stack_metrics(scn, flight.truth, seed)
    bm = None
    agreement: tuple[float, float] | None = None
    if batch:
        from sitl.batch import simulate

        # Like with like: the batch flies the agents' own last filter too (the separation guard
        # bends the converging swarm's first seconds; without it the batch settled 1.5 s sooner).
        seeds = list(base.seeds) if px4 is not None else [seed]
        bres = simulate(base if px4 is not None else scn, seeds=seeds,
                        guard=agent_guard(flight.config_path(scn.ids[0])))
        bm = bres.metrics
        t = np.array(flight.truth.t)
        est = np.array(flight.truth.errors_estimate)
        t_from = agreement_from(scn.duration_s)
        if bres.errors_estimate is not None and t.size and np.isfinite(est).all() and (t >= t_from).any():
            agreement = (float(est[t >= t_from].mean()),
                         float(bres.errors_estimate.mean(axis=0)[bres.t >= t_from].mean()))
    if agreement is not None:
        metrics["mean_estimate_error_window_m"] = {"from_s": agreement_from(scn.duration_s),
                                                   "stack": agreement[0], "batch": agreement[1]}
    reasons = verdict(summary, codes, metrics, agreement)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    if bm is not None:
        (out / "batch-metrics.json").write_text(json.dumps(bm, indent=2))
    # Per-drone deviations and the leader's velocity too: an along-track bias (a drone that lags
    # its slot by latency x speed) and noise look alike in the scalar error, not in these.
    flight.truth.save(out / "truth.npz")
    print_table(console, scn, metrics, bm)
    for fdir in sorted((out / "flights").glob("*")) if (out / "flights").is_dir() else []:
        console.print(f"flight logs: {fdir}\n  replay:  ddsmc replay {fdir} --verify\n"
                      f"  report:  ddsmc replay {fdir} --report\n  view:    ddsmc replay {fdir} --spawn")
    if agreement is not None:
        console.print(f"mean error on the estimates over t >= {agreement_from(scn.duration_s):.0f} s: "
                      f"stack {agreement[0]:.3f} m, batch "
                      f"{agreement[1]:.3f} m ({agreement[0] / agreement[1]:.2f}x)")
    ok = not reasons
    console.print("[green]flight succeeded[/]" if ok else f"[red]flight FAILED[/]: {'; '.join(reasons)}")
    return DemoResult(ok, metrics, bm, reasons, summary)


def calm(scn: Scenario) -> Scenario:
    """The scenario without wind (PX4's SIH simulates none)."""
    wind = scn.wind.model_copy(update={"mean_mps": 0.0, "max_mps": 0.0, "turbulence_mps": 0.0, "gust": None,
                                       "gusts": []})
    return scn.model_copy(update={"wind": wind, "name": f"{scn.name}-calm"})


@contextmanager
def px4_vehicles(build_dir: Path, scn: Scenario, workdir: Path) -> Iterator[ExternalVehicles]:
    """One PX4 SITL (SIH) instance per drone, powered up at its start position on the ground, with the
    field's offboard-loss action (COM_OBL_RC_ACT 5: hold); their ground truth as the flight's truth."""
    from sitl.geo import SwarmFrame
    from sitl.px4 import Px4Build, SwarmTruth, px4_instances

    build = Px4Build.find(build_dir)
    frame = SwarmFrame(DEFAULT_SWARM_ORIGIN)
    lead = scn.leader_start_m()
    homes: list[tuple[float, float, float] | None] = []
    for d in scn.drones:
        g = frame.to_geodetic([float(lead[0] + d.start_m[0]), float(lead[1] + d.start_m[1]), 0.0])
        homes.append((g.lat_deg, g.lon_deg, g.alt_m))
    with px4_instances(build, workdir, homes, params={"COM_OBL_RC_ACT": 5}) as insts:
        truth = SwarmTruth({d.id: px for d, px in zip(scn.drones, insts, strict=True)}, frame)
        try:
            yield ExternalVehicles({d.id: px.url for d, px in zip(scn.drones, insts, strict=True)}, truth=truth.add)
        finally:
            truth.close()


def print_progress(console: Any, scn: Scenario, core: LeaderCore, truth: FormationTruth, now: float) -> None:
    counts: dict[str, int] = {}
    for p in core.phases.values():
        counts[p.name] = counts.get(p.name, 0) + 1
    err = truth.current()
    console.print(f"[bold]{core.mode.name if core.mode else '-':8s}[/] t={core.trajectory_t(now):6.1f}/"
                  f"{scn.duration_s:.0f} s  error={'-' if err is None else f'{err:.3f} m':>9s}  "
                  + " ".join(f"{k}:{v}" for k, v in sorted(counts.items())))


def print_table(console: Any, scn: Scenario, metrics: dict[str, Any], batch: dict[str, Any] | None) -> None:
    from rich.table import Table

    paper = PAPER_GUST_7 if scn.name.startswith("paper-gust-7") and len(scn.drones) == 5 else None
    est = metrics.get("estimate")
    best = None if batch is None else batch.get("estimate")
    tab = Table(title=f"formation error (m), {scn.name}",
                caption="on the estimates the drones fly on, and on the truth; batch sim: the same seed "
                        "(starts, gusts, turbulence, estimate errors), each command through the agents' "
                        "separation guard as in the stack")
    tab.add_column("t (s)", justify="right")
    if paper:
        tab.add_column("paper (7 m/s)", justify="right")
    cols: list[tuple[str, dict[str, Any] | None]] = []
    if est is not None:
        cols += [("batch, estimate", best), ("stack, estimate", est)]
    cols += [("batch, truth", batch), ("stack, truth", metrics)]
    cols = [(label, m) for label, m in cols if not (label.startswith("batch") and batch is None)]
    for label, _ in cols:
        tab.add_column(label, justify="right")
    judged_stack, judged_batch = (est, best) if est is not None else (metrics, batch)
    if judged_batch is not None:
        tab.add_column("stack / batch", justify="right")

    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    for T in ERROR_TIMES_S:
        k = str(T)
        row = [k]
        if paper:
            row.append(f(paper[k]))
        for _, m in cols:
            row.append(f(m["error_at_s"].get(k) if m else None))
        if judged_batch is not None:
            b, d = judged_batch["error_at_s"].get(k), judged_stack["error_at_s"].get(k)
            row.append("-" if (b is None or d is None or b == 0) else f"{d / b:.2f}")
        tab.add_row(*row)
    console.print(tab)
    for label, key in (("steady error (mean, t >= 15 s)", "steady_error_m"),
                       ("peak error after the gust", "peak_gust_error_m"), ("settle time (s)", "settle_time_s")):
        line = f"{label}: stack {f(judged_stack.get(key))}"
        if judged_batch is not None:
            line += f", batch {f(judged_batch.get(key))}"
        if est is not None:
            line += f" (truth: stack {f(metrics.get(key))}" + (f", batch {f(batch.get(key))})" if batch else ")")
        console.print(line)
