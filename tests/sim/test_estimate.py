"""sitl.estimate: the estimate-error process has the statistics it is given, per swarm and per seed."""

from __future__ import annotations

import numpy as np
import pytest

from sitl.estimate import PRESETS, EstimateErrors, EstimateParams, fit_estimate

DT = 0.02


def _run(params: EstimateParams, m: int, seconds: float, seeds: list[int] | None = None,
         groups: list[int] | None = None, velocity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    seeds = seeds or [1]
    est = EstimateErrors([params] * m, DT, seeds, groups)
    v = np.zeros((m, 3)) if velocity is None else velocity
    pos, vel = [], []
    for _ in range(round(seconds / DT)):
        p, q = est.step(v)
        pos.append(p.copy())
        vel.append(q.copy())
    return np.array(pos), np.array(vel)


def _autocorr(x: np.ndarray, lag_s: float) -> float:
    k = round(lag_s / DT)
    x = x - x.mean()
    return float((x[:-k] * x[k:]).mean() / (x * x).mean())


def test_stationary_std_and_correlation_time() -> None:
    p = EstimateParams(position_sigma_m=(0.2, 0.1, 0.3), position_time_s=5.0,
                       velocity_sigma_mps=(0.3, 0.3, 0.1), velocity_time_s=2.0)
    pos, vel = _run(p, 20, 200.0)
    assert pos.std(axis=(0, 1)) == pytest.approx([0.2, 0.1, 0.3], rel=0.15)
    assert vel.std(axis=(0, 1)) == pytest.approx([0.3, 0.3, 0.1], rel=0.15)
    ac = np.mean([_autocorr(pos[:, i, 0], 5.0) for i in range(20)])
    assert ac == pytest.approx(np.exp(-1), abs=0.1)
    acv = np.mean([_autocorr(vel[:, i, 0], 2.0) for i in range(20)])
    assert acv == pytest.approx(np.exp(-1), abs=0.1)


def test_position_error_is_the_leaky_integral_of_the_velocity_error() -> None:
    """As measured on PX4 SITL: the reported position integrates the velocity error and GNSS pulls
    it back over τ_g, so the two agree slowly but not fast; and what the fit recovers is that."""
    p = EstimateParams(velocity_sigma_mps=(0.3, 0.3, 0.2), velocity_time_s=4.0, position_from_velocity=(0.6, 0.6, 0.9),
                       position_pullback_s=1.5, position_sigma_m=(0.03, 0.03, 0.05), position_time_s=2.0)
    pos, vel = _run(p, 8, 240.0)
    fit = fit_estimate(DT, np.zeros((pos.shape[0], 3)), np.zeros((pos.shape[0], 3)), pos[:, 0], vel[:, 0])
    assert fit.position_pullback_s == pytest.approx(1.5, abs=0.6)
    assert fit.velocity_sigma_mps == pytest.approx((0.3, 0.3, 0.2), rel=0.3)
    assert fit.position_sigma_m[0] < 0.06
    # Integrated over τ_g the velocity error is 0.6 x 1.5 s x 0.3 m/s: the position wanders that far
    # while its velocity says the vehicle moved faster.
    assert 0.1 < pos[:, :, 0].std() < 0.35


def test_common_fraction_is_shared_within_a_swarm_and_not_across_swarms() -> None:
    p = EstimateParams(position_sigma_m=(0.5, 0.5, 0.5), position_time_s=2.0, common_fraction=0.8)
    pos, _ = _run(p, 4, 400.0, seeds=[1, 2], groups=[0, 0, 1, 1])
    same = np.mean([np.corrcoef(pos[:, a, c], pos[:, b, c])[0, 1] for a, b in ((0, 1), (2, 3)) for c in range(3)])
    other = np.mean([np.corrcoef(pos[:, a, c], pos[:, b, c])[0, 1] for a, b in ((0, 2), (1, 3)) for c in range(3)])
    assert same == pytest.approx(0.8, abs=0.08)
    assert abs(other) < 0.15


def test_a_swarm_does_not_depend_on_the_swarms_beside_it() -> None:
    p = PRESETS["px4-sih"]
    alone, _ = _run(p, 2, 5.0, seeds=[7])
    together, _ = _run(p, 5, 5.0, seeds=[3, 7], groups=[0, 0, 0, 1, 1])
    assert np.array_equal(alone, together[:, 3:])


def test_velocity_scale_and_perfect_estimate() -> None:
    v = np.array([[2.0, -1.0, 0.5]])
    _, vel = _run(EstimateParams(velocity_scale=(-0.4, 0.1, 0.0)), 1, 0.1, velocity=v)
    assert vel[-1, 0] == pytest.approx([-0.8, -0.1, 0.0])
    pos, vel = _run(PRESETS["perfect"], 3, 1.0)
    assert not pos.any() and not vel.any()


@pytest.mark.parametrize("change", [{"position_sigma_m": (-0.1, 0, 0)}, {"position_time_s": 0.0},
                                    {"velocity_scale": (-1.0, 0, 0)}, {"common_fraction": 1.5},
                                    {"white_velocity_mps": float("nan")}, {"velocity_sigma_mps": (0.1, 0.2)}])
def test_invalid_parameters_are_rejected(change: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        EstimateParams(**change)  # type: ignore[arg-type]
