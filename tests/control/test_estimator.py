import numpy as np
import pytest

from agent.control.estimator import EstimatorGains, PseudoJacobianEstimator
from agent.control.mfac import StandardMFACEstimator

ALL = np.ones((1, 6), dtype=bool)
INF = float("inf")


def paper_gains(**kw: object) -> EstimatorGains:
    base = dict(eta=0.5, mu=0.1, reset_threshold=0.05, initial=1.0, bounds=(-INF, INF), dead_zone=0.0,
                filter_time_s=0.0)
    base.update(kw)
    return EstimatorGains(**base)  # type: ignore[arg-type]


def update(est: PseudoJacobianEstimator, y: np.ndarray, u: np.ndarray, mask: np.ndarray | None = ALL) -> np.ndarray:
    return est.update(y, u, y, mask)


def test_eq17_one_step_by_hand() -> None:
    """Φ̂_ll += η (y_l - Φ̂_ll u_l) u_l / (μ + ||u||²), ||u||² over the adapted (position) row."""
    est = PseudoJacobianEstimator(paper_gains(), 1, 0.02)
    u = np.array([[1.0, 2.0, 0.0, 5.0, 5.0, 5.0]])
    phi = update(est, np.array([[0.8, 2.4, 0.0, 9.0, 9.0, 9.0]]), u)
    # ||u_p||² = 1 + 4 = 5: x 1 + 0.5 (0.8 - 1)·1 / 5.1; y 1 + 0.5 (2.4 - 2)·2 / 5.1; z no input
    assert phi[0, :3] == pytest.approx([1 - 0.1 / 5.1, 1 + 0.4 / 5.1, 1.0])
    assert np.array_equal(phi[0, 3:], np.ones(3))  # the velocity row does not adapt


def test_reset_rule_restores_initial_value() -> None:
    est = PseudoJacobianEstimator(paper_gains(eta=1.0, mu=1e-6), 1, 0.02)
    u = np.array([[1.0, 0, 0, 0, 0, 0]])
    phi = update(est, np.full((1, 6), 0.01), u)
    assert np.allclose(phi, 1.0)  # |Φ̂| = 0.01 <= ε -> Φ̂(t1)


def test_bounds_dead_zone_and_mask() -> None:
    est = PseudoJacobianEstimator(paper_gains(eta=1.0, mu=1e-6, bounds=(0.5, 2.0), dead_zone=0.2), 2, 0.02)
    y = np.array([[10.0] * 6, [10.0] * 6])
    u = np.array([[1.0] * 6, [0.1] * 6])
    phi = update(est, y, u, None)
    assert np.allclose(phi[0, :3], 2.0)   # projected onto the upper bound
    assert np.allclose(phi[1], 1.0)       # |u| < dead zone: no update
    mask = np.array([[False] * 6, [True] * 6])
    phi = update(est, np.full((2, 6), -50.0), np.ones((2, 6)), mask)
    assert np.allclose(phi[0, :3], 2.0)   # masked drone unchanged
    assert np.allclose(phi[1, :3], 0.5)   # projected onto the lower bound
    assert np.array_equal(est.clamped(), [1.0, 1.0])


def test_only_the_position_row_adapts_by_default() -> None:
    est = PseudoJacobianEstimator(EstimatorGains(eta=1.0, mu=1e-6, bounds=(0.5, 2.0)), 1, 0.02)
    phi = update(est, np.full((1, 6), 1.5), np.array([[1.0, 0, 0, 1.0, 1.0, 1.0]]))
    assert phi[0, 0] == pytest.approx(1.5) and np.allclose(phi[0, 1:], 1.0)
    assert np.array_equal(est.clamped(), [0.0])


def test_eta_zero_freezes_the_estimate_even_on_non_finite_data() -> None:
    est = PseudoJacobianEstimator(paper_gains(eta=0.0), 1, 0.02)
    assert np.allclose(update(est, np.full((1, 6), np.inf), np.ones((1, 6))), 1.0)


def test_standard_mfac_regresses_the_raw_increment_on_the_level_with_the_row_norm() -> None:
    est = StandardMFACEstimator(eta=0.5, mu=0.1, reset_threshold=0.05, bounds=(0.1, 5.0), m=1)
    u = np.array([[1.0, 2.0, 0, 7.0, 7.0, 7.0]])
    raw = np.array([[0.5, 3.0, 0, 0, 0, 0]])
    phi = est.update(np.full((1, 6), 99.0), u, raw, None)  # the paper's y (first argument) is not used
    # Φ̂_ll = 1 + 0.5 u_l (Δξ_l - u_l) / (0.1 + ||u_p||²), ||u_p||² = 5; the velocity row is not adapted
    assert phi[0, :3] == pytest.approx([1 + 0.5 * (0.5 - 1.0) / 5.1, 1 + 0.5 * 2 * (3.0 - 2.0) / 5.1, 1.0])
    assert np.array_equal(phi[0, 3:], np.ones(3))
    # a sign flip resets to the initial value; the projection bounds it
    phi = est.update(np.zeros((1, 6)), np.ones((1, 6)), np.full((1, 6), -50.0), None)
    assert np.allclose(phi[0, :3], 1.0)
    phi = est.update(np.zeros((1, 6)), np.full((1, 6), 0.1), np.full((1, 6), 50.0), None)
    assert np.allclose(phi[0, :3], 5.0) and np.array_equal(est.clamped(), [1.0])
