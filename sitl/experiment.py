"""Experiments: one scenario to metrics.json and plots (the paper suite is sitl/paper_suite.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agent.control.factory import LawFactory
from sitl.batch import BatchResult, simulate
from sitl.report import PAPER_TABLE, plot_error, plot_estimates, plot_trajectories
from sitl.scenario import Scenario


def write_metrics(path: Path, metrics: dict[str, Any]) -> None:
    path.write_text(json.dumps(metrics, indent=2, default=float))


def run_scenario(sc: Scenario, out: Path, controller: str | None = None, console: Any = None) -> dict[str, Any]:
    """Fly all seeds, write out/metrics.json and out/{error,trajectories,estimates}.png."""
    out.mkdir(parents=True, exist_ok=True)
    res = simulate_with_progress(sc, controller, None, console, f"{sc.name} ({controller or sc.controller.type})")
    write_metrics(out / "metrics.json", res.metrics)
    write_plots(res, out)
    return res.metrics


def write_plots(res: BatchResult, out: Path) -> None:
    sc = res.scenario
    gust = [g.t_s for g in sc.wind.all_gusts()]
    peak = sc.wind.gust.peak_mps if sc.wind.gust else None
    paper = PAPER_TABLE.get(round(peak)) if peak is not None and abs(peak - round(peak)) < 1e-9 else None
    est = res.errors_estimate if res.errors_estimate is not None else res.errors
    curves = {f"seed {s}": est[k] for k, s in enumerate(res.metrics["seeds"])}
    curves["mean (estimates)"] = est.mean(axis=0)
    curves["mean (truth)"] = res.errors.mean(axis=0)
    plot_error(out / "error.png", res.t, curves, f"{sc.name}: formation error ({res.controller})", paper,
               events=sorted(set(gust + sc.event_times())))
    if res.positions is not None and res.leader is not None and res.offsets is not None:
        plot_trajectories(out / "trajectories.png", res.positions, res.leader, res.offsets, sc.ids,
                          f"{sc.name}: seed {res.metrics['seeds'][0]}")
        if res.phi is not None and res.d_hat is not None and np.isfinite(res.phi).any():
            plot_estimates(out / "estimates.png", res.t, res.phi, res.d_hat, sc.ids, f"{sc.name}: Φ̂ and d̂")


def simulate_with_progress(sc: Scenario, controller: str | None, gains: dict[str, Any] | None, console: Any,
                            label: str, seeds: list[int] | None = None,
                            law_factory: LawFactory | None = None) -> BatchResult:
    if console is None:
        return simulate(sc, controller, gains=gains, seeds=seeds, record=True, law_factory=law_factory)
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=console, transient=True) as bar:
        task = bar.add_task(label, total=sc.duration_s)
        return simulate(sc, controller, gains=gains, seeds=seeds, record=True,
                        progress=lambda t: bar.update(task, completed=t), law_factory=law_factory)
