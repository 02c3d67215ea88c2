"""`ddsmc replay FLIGHT --report`: a logged flight as the experiment CLI reports a batch run.

The flight's arrays come from replay (agent/observability/replay.py flight_arrays: what the drones
reported, the leader as they heard it); the figures and plots are the experiment's (sitl/metrics.py,
sitl/report.py), so a field flight and a simulated one are judged alike.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from agent.observability.replay import flight_arrays, flight_id_of, load_flight
from agent.scenario import Scenario
from sitl.metrics import ERROR_TIMES_S, flight_metrics
from sitl.report import error_row, markdown_table, plot_error, plot_estimates, plot_trajectories


def write_report(flight_dir: str | Path, out_dir: str | Path | None = None,
                 scenario: Scenario | None = None) -> dict[str, Any]:
    """metrics.json, report.md (error table) and error/trajectories/estimates PNGs into out_dir."""
    flight_dir = Path(flight_dir)
    out = Path(out_dir) if out_dir is not None else flight_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    logs = load_flight(flight_dir)
    fid = flight_id_of(logs)
    fa = flight_arrays(logs)
    events: list[float] = []
    changes: list[float] = []
    gusts: list[float] = []
    if scenario is not None:
        events = list(scenario.event_times())
        changes = [c.t_s for c in scenario.formation_changes]
        gusts = [g.t_s for g in scenario.wind.all_gusts()]
    m = flight_metrics(fa.t, fa.error[None], [0], events, changes, gusts, float(fa.t[-1]))
    m["flight_id"] = fid
    m["drones"] = list(fa.ids)
    m["duration_s"] = float(fa.t[-1])
    (out / "metrics.json").write_text(json.dumps(m, indent=2))
    plot_error(out / "error.png", fa.t, {fid: fa.error}, f"formation error, {fid}", events=events)
    plot_trajectories(out / "trajectories.png", fa.positions, fa.leader, fa.offsets, fa.ids, f"trajectories, {fid}")
    if fa.phi is not None and fa.d_hat is not None:
        plot_estimates(out / "estimates.png", fa.t, fa.phi, fa.d_hat, fa.ids, f"estimates, {fid}")
    table = markdown_table(["flight", *[f"t={t} s" for t in ERROR_TIMES_S]], [[fid, *error_row(m)]])
    md = [f"# Flight {fid}", "", f"{len(fa.ids)} drones, {fa.t[-1]:.1f} s of formation flight.", "",
          "Formation error (m):", "", table, "",
          f"settle time: {m['settle_time_s']} s, steady error: {m['steady_error_m']}, diverged: {m['diverged']}", "",
          "![error](error.png)", "", "![trajectories](trajectories.png)", ""]
    if fa.phi is not None:
        md += ["![estimates](estimates.png)", ""]
    (out / "report.md").write_text("\n".join(md))
    m["report_dir"] = str(out)
    m["table"] = table
    return m
