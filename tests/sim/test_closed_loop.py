"""Closed-loop behaviour of the laws on the batch simulator (short flights, a few seeds).

PX4's default plant throughout; the estimate is RTK-grade (centimetres) so each test sees the law's
behaviour rather than PX4 SITL's estimator error, which the estimate tests cover (test_estimate.py).
"""

from pathlib import Path

import numpy as np
import pytest

from sitl.batch import simulate
from sitl.scenario import parse_scenario

SMALL = {
    "name": "small", "duration_s": 20, "seeds": [11, 12],
    "leader": {"trajectory": {"type": "line", "speed_mps": 1.0, "altitude_m": 10}},
    "drones": [
        {"id": 1, "offset_m": [0, -2, 0], "start_m": [2, -4, 0.5], "sees_leader": True},
        {"id": 2, "offset_m": [-1.2, -4, 0], "start_m": [-3, -5, -0.5], "neighbours": [1]},
        {"id": 3, "offset_m": [1.2, -4, 0], "start_m": [3, -3, 0.4], "neighbours": [1, 2]},
    ],
    "wind": {"mean_mps": 2, "max_mps": 3, "direction_deg": 45},
    "estimate": {"preset": "rtk"},
}


@pytest.mark.parametrize("kind", ["ddsmc", "baseline"])
def test_small_swarm_converges(kind: str) -> None:
    res = simulate(parse_scenario(SMALL), kind)
    m = res.metrics
    assert res.errors[:, 0].mean() > 2.0                  # it really started out of formation
    assert not m["diverged"]
    assert m["settle_time_s"] is not None and m["settle_time_s"] < 10.0   # the paper's bar
    assert m["steady_error_m"] < 0.1


def test_standard_mfac_reads_the_formations_motion_as_a_smaller_gain() -> None:
    """The comparison the paper makes: the standard estimator regresses the raw formation-error
    increment, which lacks the neighbours' displacement the paper's data model adds to the output,
    so on a formation moving along x it sees drones that move less than commanded along x: its
    along-track Φ̂ sits near its floor (0.5) where DDSMC's stays near 1, and its steady error is
    larger (0.073 against 0.046 m). It still converges. (Both laws with their own tuned gains.)"""
    sc = parse_scenario(SMALL)
    res = {k: simulate(sc, k, record=True) for k in ("ddsmc", "mfac")}
    late = res["mfac"].t > 10.0
    along = {k: np.nanmean(r.phi[late][:, :, 0], axis=0) for k, r in res.items()}  # per drone
    assert np.all(along["mfac"] < 0.7), along["mfac"]
    assert np.all(along["ddsmc"] > 0.85), along["ddsmc"]
    m = {k: r.metrics for k, r in res.items()}
    assert not m["mfac"]["diverged"] and m["mfac"]["settle_time_s"] is not None
    assert m["mfac"]["steady_error_m"] > m["ddsmc"]["steady_error_m"]


def test_seeds_are_independent_of_the_batch() -> None:
    sc = parse_scenario(SMALL)
    alone = simulate(sc, "ddsmc", seeds=[12]).errors[0]
    together = simulate(sc, "ddsmc", seeds=[11, 12]).errors[1]
    assert np.array_equal(alone, together)


def test_the_eso_rejects_a_drag_offset_the_inner_loop_does_not() -> None:
    """No velocity integrator and twice the drag in steady wind: the ESO removes most of the offset
    a PD keeps (0.08 against 0.42 m), and so does the same observer as the PD's integral path (0.10
    against 0.65 m): the comparator has what the law has."""
    from agent.control.baseline import BASELINE_I_GAINS

    data = dict(SMALL, duration_s=30, plant={"velocity_integral_gain": 0.0, "drag_per_s": 2.0})
    sc = parse_scenario(data)
    with_eso = simulate(sc, "ddsmc").metrics["steady_error_m"]
    without = simulate(sc, "ddsmc", gains={"h_p": 0.0}).metrics["steady_error_m"]
    assert with_eso < 0.6 * without
    pd = simulate(sc, "baseline").metrics["steady_error_m"]
    pd_i = simulate(sc, "baseline", gains=BASELINE_I_GAINS).metrics["steady_error_m"]
    assert pd_i < 0.2 * pd


def test_formation_change_reconverges() -> None:
    """Back under 0.1 m within the paper's 5 s after the formation halves (2.8 s here; the PD and
    the standard MFAC take 9.7 s)."""
    data = dict(SMALL, duration_s=30, formation_changes=[{"t_s": 12, "scale": 0.5}])
    m = simulate(parse_scenario(data), "ddsmc").metrics
    assert m["reconverge_time_s"][0] is not None and m["reconverge_time_s"][0] < 5.0


def test_experiment_cli_writes_metrics_and_plots(tmp_path: Path) -> None:
    import json

    import yaml
    from typer.testing import CliRunner

    from agent.cli import app

    scen = tmp_path / "s.yaml"
    scen.write_text(yaml.safe_dump(dict(SMALL, duration_s=6, seeds=[1])))
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["experiment", str(scen), "--out", str(out), "--controller", "baseline"])
    assert result.exit_code == 0, result.output
    m = json.loads((out / "metrics.json").read_text())
    for key in ("error_at_s", "settle_time_s", "steady_error_m", "peak_gust_error_m", "reconverge_time_s",
                "per_seed", "diverged"):
        assert key in m
    assert set(m["error_at_s"]) == {"2", "5", "10", "30", "50", "70"}
    assert m["controller"] == "baseline"
    for png in ("error.png", "trajectories.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nduration_s: 5\ndrones: []\n")
    result = CliRunner().invoke(app, ["experiment", str(bad), "--out", str(out)])
    assert result.exit_code == 2 and "drones" in result.output


def test_the_guarded_batch_keeps_the_agents_separation_where_the_formation_would_break_it() -> None:
    """`simulate(guard=...)` flies each command through the agents' own last filter: a formation
    whose slots are 0.6 m apart is parked at min + margin instead of flown to, as the stack does."""
    from agent.runtime.guard import GuardSettings

    data = dict(SMALL, duration_s=15)
    data["drones"] = [dict(d) for d in SMALL["drones"]]
    data["drones"][2]["offset_m"] = [-0.6, -4, 0]  # 0.6 m from drone 2's slot
    sc = parse_scenario(data)
    bare = simulate(sc, "ddsmc", seeds=[11], record=True)
    guard = GuardSettings(min_separation_m=1.0, margin_m=0.5, max_speed_mps=sc.limits.max_speed_mps,
                          max_vertical_speed_mps=sc.limits.max_vertical_speed_mps)
    kept = simulate(sc, "ddsmc", seeds=[11], record=True, guard=guard)

    def gap(r) -> np.ndarray:  # distance between drones 2 and 3 over the last 5 s
        return np.linalg.norm(r.positions[-250:, 1] - r.positions[-250:, 2], axis=1)

    assert gap(bare).max() < 0.8
    assert gap(kept).min() > 1.0
    # A barrier that never binds (nobody within activate_m) changes nothing, to the last bit: the
    # limits it applies after it are the law's own.
    from dataclasses import replace

    idle = simulate(sc, "ddsmc", seeds=[11], guard=replace(guard, activate_m=1e-3))
    assert np.array_equal(idle.errors, bare.errors)
