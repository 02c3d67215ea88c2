"""agent/runtime/velocity_consistency: the velocity a law uses follows the reported position."""

from __future__ import annotations

import numpy as np
import pytest

from agent.runtime.velocity_consistency import VelocityConsistency

DT = 0.02


def test_a_velocity_bias_the_position_does_not_show_is_removed() -> None:
    f = VelocityConsistency(0.5)
    p = np.zeros(3)
    out = np.zeros(3)
    for k in range(500):
        v_true = np.array([np.sin(0.5 * k * DT), 0.3, 0.0])
        p = p + v_true * DT
        out = f.update(p, v_true + np.array([0.3, -0.2, 0.1]), DT)
    assert out[0] == pytest.approx(np.array([np.sin(0.5 * 499 * DT), 0.3, 0.0]), abs=0.02)


def test_fast_motion_comes_from_the_autopilots_velocity() -> None:
    """Above 1/τ the output is the reported velocity, not the (noisier) differentiated position."""
    f = VelocityConsistency(1.0)
    rng = np.random.default_rng(1)
    p = np.zeros(3)
    errs = []
    for _ in range(2000):
        v = np.array([1.0, 0.0, 0.0])
        p = p + v * DT
        out = f.update(p + rng.normal(0, 0.01, 3), v, DT)
        errs.append(out - v)
    # 1 cm position noise differentiated at 50 Hz is 0.7 m/s; through the filter a few cm/s.
    assert np.std(np.array(errs)[200:], axis=0).max() < 0.05


def test_zero_time_constant_passes_through_and_gaps_restart() -> None:
    assert np.array_equal(VelocityConsistency(0.0).update(np.ones(3), np.array([1.0, 2, 3]), DT), [[1.0, 2, 3]])
    f = VelocityConsistency(0.5)
    f.update(np.zeros(3), np.zeros(3), DT)
    # A sample after a 2 s gap (a jump of 5 m) must not read as 2.5 m/s of motion.
    out = f.update(np.array([5.0, 0, 0]), np.zeros(3), 2.0)
    assert np.array_equal(out, np.zeros((1, 3)))


def test_non_finite_samples_pass_through_without_touching_the_state() -> None:
    f = VelocityConsistency(0.5, m=2)
    f.update(np.zeros((2, 3)), np.ones((2, 3)), DT)
    before = f.bias.copy()
    out = f.update(np.array([[np.nan, 0, 0], [0.02, 0, 0]]), np.ones((2, 3)), DT)
    assert np.isnan(out[0, 0]) or np.isfinite(out[0]).all()
    assert np.array_equal(f.bias[0], before[0])
    assert not np.array_equal(f.bias[1], before[1])
    with pytest.raises(ValueError):
        VelocityConsistency(float("inf"))


def test_own_state_flies_the_consistent_velocity_and_carries_the_position_forward() -> None:
    from agent.runtime.own_state import OwnState

    own = OwnState(0.25)
    for k in range(200):  # moving 1 m/s north; the autopilot says 1.3 m/s
        own.on_velocity(np.array([1.3, 0.0, 0.0]), k * DT)
        own.on_position(np.array([k * DT, 0.0, 0.0]), k * DT)
    p, q, age = own.state(199 * DT + 0.01)
    assert q[0] == pytest.approx(1.0, abs=0.01) and own.bias[0] == pytest.approx(0.3, abs=0.01)
    assert p[0] == pytest.approx(199 * DT + 0.01 * q[0]) and age == pytest.approx(0.01)
    assert OwnState(0.25).state(1.0)[2] is None
