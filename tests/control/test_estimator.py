import numpy as np
import pytest

from agent.control.estimator import EstimatorGains, PseudoJacobianEstimator, StandardMFACEstimator

ALL = np.ones((1, 1), dtype=bool)


def paper_gains(**kw: object) -> EstimatorGains:
    base = dict(eta=0.5, mu=0.1, reset_threshold=0.05, initial=1.0, bounds=None, dead_zone=0.0, filter_time_s=0.0)
    base.update(kw)
    return EstimatorGains(**base)  # type: ignore[arg-type]


def test_eq17_one_step_by_hand() -> None:
    est = PseudoJacobianEstimator(paper_gains(), 1, 0.02)
    y = np.full((1, 6), 0.8)
    u = np.full((1, 6), 1.0)
    phi = est.update(y, u, y, u, ALL)
    # 1 + 0.5 (0.8 - 1·1)·1 / (0.1 + 1) = 1 - 0.1/1.1
    assert phi == pytest.approx(np.full((1, 6), 1 - 0.1 / 1.1))


def test_reset_rule_restores_initial_value() -> None:
    est = PseudoJacobianEstimator(paper_gains(eta=1.0, mu=1e-6), 1, 0.02)
    phi = est.update(np.full((1, 6), 0.01), np.ones((1, 6)), np.zeros((1, 6)), np.zeros((1, 6)), ALL)
    assert np.allclose(phi, 1.0)  # |Φ̂| = 0.01 <= ε -> Φ̂(t1)


def test_bounds_dead_zone_and_mask() -> None:
    est = PseudoJacobianEstimator(paper_gains(eta=1.0, mu=1e-6, bounds=(0.5, 2.0), dead_zone=0.2), 2, 0.02)
    y = np.array([[10.0] * 6, [10.0] * 6])
    u = np.array([[1.0] * 6, [0.1] * 6])
    phi = est.update(y, u, y, u, np.ones((2, 1), dtype=bool))
    assert np.allclose(phi[0], 2.0)   # projected onto the upper bound
    assert np.allclose(phi[1], 1.0)   # |u| < dead zone: no update
    phi = est.update(np.full((2, 6), 0.4), np.ones((2, 6)), y, u, np.array([[False], [True]]))
    assert np.allclose(phi[0], 2.0)   # masked drone unchanged
    assert np.allclose(phi[1], 0.5)


def test_without_adaptation_nothing_moves() -> None:
    est = PseudoJacobianEstimator(paper_gains(adapt=False), 1, 0.02)
    assert np.allclose(est.update(np.zeros((1, 6)), np.ones((1, 6)), np.zeros((1, 6)), np.ones((1, 6)), ALL), 1.0)


def test_standard_mfac_uses_increments_and_vector_norm() -> None:
    est = StandardMFACEstimator(paper_gains(), 1, 0.02)
    du = np.array([[1.0, 0, 0, 0, 0, 1.0]])
    dxi = np.array([[0.5, 0, 0, 0, 0, 0.5]])
    phi = est.update(np.zeros((1, 6)), np.zeros((1, 6)), dxi, du, ALL)
    # Φ̂ = 1 + 0.5·Δu (Δξ - Δu) / (0.1 + ||Δu||²) on the channels with Δu = 1; unchanged elsewhere
    assert phi[0, 0] == pytest.approx(1 + 0.5 * (0.5 - 1.0) / 2.1)
    assert phi[0, 1] == pytest.approx(1.0)
    # a sign flip resets to the initial value
    phi = est.update(np.zeros((1, 6)), np.zeros((1, 6)), np.full((1, 6), -50.0), np.ones((1, 6)), ALL)
    assert np.allclose(phi, 1.0)
