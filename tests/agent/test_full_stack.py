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
    stack, batch = res.metrics["error_at_s"], res.batch["error_at_s"]
    assert stack["2"] is not None and stack["10"] is not None
    # Formation reached and held: the same error as the batch simulator within 20 % (+ 1 cm, as
    # both are a few millimetres here and GPS quantisation alone is ~1 cm). Compared as means over
    # the window t in [6, 12] s, not single samples: at millimetre level one sample is mostly noise
    # (a single-sample version of this check failed under CPU load with a healthy flight).
    truth = np.load(tmp_path / "truth.npz")
    window = (truth["t"] >= 6.0) & (truth["t"] <= 12.0)
    stack_mean = float(np.mean(truth["error"][window]))
    sim = simulate(load_scenario(tmp_path / "configs" / "scenario.yaml"))
    batch_mean = float(np.mean(sim.errors.mean(axis=0)[(sim.t >= 6.0) & (sim.t <= 12.0)]))
    assert abs(stack_mean - batch_mean) <= 0.2 * batch_mean + 0.01, (stack_mean, batch_mean)
    assert stack["10"] < 0.1 and batch["10"] < 0.1
    assert (tmp_path / "metrics.json").exists()
    for i in (1, 2, 3):
        log = (tmp_path / "logs" / f"agent-{i}.log").read_text()
        assert "FORMATION -> LANDING" in log and "LANDING -> LANDED" in log
