"""`ddsmc demo`: the full stack on one machine (sitl/stack.py), judged and printed.

1. N PX4-like SITL vehicles start on the ground below their scenario start_m (calm air), one
   `ddsmc agent` process per drone (real MAVSDK, real Zenoh over loopback; with `--tls` over mutual
   TLS with the swarm ACL), the leader in this process.
2. The leader commands TAKEOFF; when every drone hovers at its starting slot it sends START and the
   trajectory clock starts: formation t = 0. The scenario's wind (gusts at their formation times) is
   switched on then, as the batch simulator has it from t = 0.
3. Every leader tick the vehicles' TRUE states give the formation error (sitl/truth.py, the one
   definition in sitl/metrics.py); after duration_s, LAND.
4. The table of the error at t = 2/5/10/30/50/70 s: paper / batch simulator / full stack.

Exit code 0 only if every drone came up, flew and landed, no agent failed, nothing diverged and the
mean formation error over t >= 15 s stayed below STEADY_LIMIT_M.
"""

from __future__ import annotations

import asyncio
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.config import guard_settings, load_config
from agent.leader import LeaderCore
from agent.runtime.guard import GuardSettings
from sitl.metrics import ERROR_TIMES_S, flight_metrics
from sitl.scenario import Scenario, load_scenario, resize_scenario, with_duration
from sitl.stack import ROOT, StackFlight, TickHook
from sitl.truth import FormationTruth

DEFAULT_SCENARIO = ROOT / "configs/experiments/paper-gust-7.yaml"
STEADY_LIMIT_M = 0.1
"""The demo fails if the mean formation error over t >= 15 s is not below this."""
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
    """metrics.json of a stack flight: the experiment CLI's keys, from the truth samples."""
    if not truth.t:
        return {"error_at_s": {str(T): None for T in ERROR_TIMES_S}, "diverged": True}
    m = flight_metrics(np.array(truth.t), np.array(truth.errors)[None], [seed], scn.event_times(),
                       [c.t_s for c in scn.formation_changes], [g.t_s for g in scn.wind.all_gusts()], scn.duration_s)
    m["controller"] = scn.controller.type
    m["scenario"] = scn.name
    m["seeds"] = [seed]
    return m


def agent_guard(config_path: Path) -> GuardSettings:
    """The separation guard and limits an agent flies with, read from the config it was given
    (resolved as the agent resolves it: its `safety` section under its plan's limits)."""
    plan = load_config(config_path)
    return guard_settings(plan.config.safety, plan.limits)


def verdict(summary: dict[str, Any], codes: dict[int, int], metrics: dict[str, Any]) -> list[str]:
    """Why the flight failed (empty: it succeeded)."""
    reasons = []
    if summary.get("t0") is None:
        reasons.append("the swarm never came up")
    if not summary.get("landed"):
        reasons.append(f"not every drone landed: {summary.get('phases')}")
    if any(c != 0 for c in codes.values()):
        reasons.append(f"agent exit codes {list(codes.values())}")
    if metrics.get("diverged"):
        reasons.append("formation diverged")
    steady = metrics.get("steady_error_m")
    if steady is not None and not steady < STEADY_LIMIT_M:
        # "Diverged" is a 50 m test; a formation held 20 m off (e.g. by forged states) is a failure too.
        reasons.append(f"steady formation error {steady:.3f} m >= {STEADY_LIMIT_M} m")
    return reasons


def run_demo(drones: int = 5, scenario: str | Path | None = None, out: str | Path = "out/demo",
             duration_s: float | None = None, batch: bool = True, live: bool = True, tls: bool = False,
             hook: TickHook | None = None) -> DemoResult:
    """Fly the demo and print the table; `tls` secures Zenoh, `hook(core, now)` runs every leader tick."""
    from rich.console import Console

    console = Console()
    scn = with_duration(resize_scenario(load_scenario(scenario or DEFAULT_SCENARIO), drones), duration_s)
    seed = scn.seeds[0]
    out = Path(out)
    last = [0.0]

    console.print(f"demo: {len(scn.drones)} SITL vehicles + {len(scn.drones)} agent processes + leader, "
                  f"scenario {scn.name}, {scn.duration_s:.0f} s of formation, out {out}")
    if tls:
        console.print(f"zenoh: mutual TLS + access control, swarm CA and node certificates in {out / 'tls'}")
    with StackFlight(scn, out, seed=seed, swarm=f"demo{os.getpid()}", tls=tls) as flight:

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
    if batch:
        from sitl.batch import simulate

        # Like with like: the batch flies the agents' own last filter too (the separation guard
        # bends the converging swarm's first seconds; without it the batch settled 1.5 s sooner).
        bm = simulate(scn, guard=agent_guard(flight.config_path(scn.ids[0]))).metrics
    reasons = verdict(summary, codes, metrics)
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
    ok = not reasons
    console.print("[green]flight succeeded[/]" if ok else f"[red]flight FAILED[/]: {'; '.join(reasons)}")
    return DemoResult(ok, metrics, bm, reasons, summary)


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
    tab = Table(title=f"formation error (m), {scn.name}",
                caption="batch sim: the scenario's seeds (the stack flies the first), each command "
                        "through the agents' separation guard as in the stack" if batch else None)
    tab.add_column("t (s)", justify="right")
    if paper:
        tab.add_column("paper (7 m/s)", justify="right")
    if batch:
        tab.add_column("batch sim", justify="right")
    tab.add_column("full stack", justify="right")
    if batch:
        tab.add_column("stack / batch", justify="right")

    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    for T in ERROR_TIMES_S:
        k = str(T)
        row = [k]
        if paper:
            row.append(f(paper[k]))
        b = batch["error_at_s"].get(k) if batch else None
        d = metrics["error_at_s"].get(k)
        if batch:
            row.append(f(b))
        row.append(f(d))
        if batch:
            row.append("-" if (b is None or d is None or b == 0) else f"{d / b:.2f}")
        tab.add_row(*row)
    console.print(tab)
    for label, key in (("steady error (mean, t >= 15 s)", "steady_error_m"),
                       ("peak error after the gust", "peak_gust_error_m"), ("settle time (s)", "settle_time_s")):
        b = batch.get(key) if batch else None
        console.print(f"{label}: stack {f(metrics.get(key))}" + (f", batch {f(b)}" if batch else ""))
