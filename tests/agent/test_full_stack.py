"""Full stack in CI: SITL stub (in-process) <-MAVLink-> real MAVSDK in separate agent processes
<-real Zenoh-> the leader. 3 drones, a few seconds of formation, then land."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl.batch import simulate
from sitl.demo import run_demo
from sitl.scenario import load_scenario

pytestmark = [pytest.mark.sitl, pytest.mark.slow]


@pytest.mark.timeout(150)
def test_three_drone_full_stack_flight_matches_the_batch_simulator(tmp_path, monkeypatch):
    # A relative --out, as `make demo` uses (out/demo): it once reached the agents resolved twice.
    monkeypatch.chdir(tmp_path.parent)
    res = run_demo(drones=3, duration_s=12.0, out=Path(tmp_path.name), live=False)
    assert res.ok, res.reasons
    assert res.summary["landed"]
    stack, batch = res.metrics["estimate"], res.batch["estimate"]  # type: ignore[index]
    assert stack["error_at_s"]["2"] is not None and stack["error_at_s"]["10"] is not None
    # Formation reached and held: the error the batch simulator gives for the same seed (starts,
    # gusts, turbulence, estimate errors) within 20 % + 1 cm, on the estimates the agents fly on and on
    # the truth. Compared as means over t in [6, 12] s, not single samples (one sample is mostly
    # noise; a single-sample version of this check failed under CPU load with a healthy flight).
    truth = np.load(tmp_path / "truth.npz")
    window = (truth["t"] >= 6.0) & (truth["t"] <= 12.0)
    sim = simulate(load_scenario(tmp_path / "configs" / "scenario.yaml"), seeds=[res.batch["seeds"][0]])
    sim_window = (sim.t >= 6.0) & (sim.t <= 12.0)
    assert sim.errors_estimate is not None
    pairs = ((truth["error_estimate"], sim.errors_estimate[0]), (truth["error"], sim.errors[0]))
    for stack_curve, batch_curve in pairs:
        s_mean, b_mean = float(np.mean(stack_curve[window])), float(np.mean(batch_curve[sim_window]))
        assert abs(s_mean - b_mean) <= 0.2 * b_mean + 0.01, (s_mean, b_mean)
    assert stack["error_at_s"]["10"] < 0.15 and batch["error_at_s"]["10"] < 0.15
    assert (tmp_path / "metrics.json").exists()
    for i in (1, 2, 3):
        log = (tmp_path / "logs" / f"agent-{i}.log").read_text()
        assert "FORMATION -> LANDING" in log and "LANDING -> LANDED" in log
