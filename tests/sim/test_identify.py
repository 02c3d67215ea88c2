"""sitl.identify: the fit recovers a plant it did not start from, from noisy samples of its response."""

from __future__ import annotations

import numpy as np
import pytest

from sitl.identify import EXCITATION_S, FIT_FIELDS, _simulate, excitation, fit_plant
from sitl.plant import PlantParams


def _record(true: PlantParams, noise: float, seed: int) -> tuple[np.ndarray, ...]:
    t_sp = np.arange(0.0, EXCITATION_S + 2.0, 0.02)
    sp = np.array([excitation(t) for t in t_sp])
    t_meas = t_sp + 0.007  # telemetry arrives between setpoints, on the same clock
    v = _simulate([true.updated(max_acceleration_mps2=20.0)], t_sp, sp, t_meas, np.zeros(2), 100.0)[0]
    return t_sp, sp, t_meas, v + np.random.default_rng(seed).normal(0.0, noise, v.shape)


def test_excitation_is_bounded_and_ends_at_rest() -> None:
    sp = np.array([excitation(t) for t in np.arange(-1.0, EXCITATION_S + 1.0, 0.01)])
    assert np.abs(sp).max() <= 1.05
    assert excitation(EXCITATION_S - 0.01) == (0.0, 0.0) and excitation(EXCITATION_S + 5.0) == (0.0, 0.0)
    assert len({round(v, 3) for v in sp[:, 0]}) >= 4  # several step levels on north


@pytest.mark.parametrize(("true", "separable"), [
    (PlantParams(velocity_time_constant_s=0.58, velocity_integral_gain=0.3, drag_per_s=0.78, latency_s=0.2), True),
    # A strong integrator cancels drag within a second: drag and I gain trade off against each
    # other and only their joint effect is identifiable (the residual), not each one.
    (PlantParams(velocity_time_constant_s=0.2, velocity_integral_gain=1.5, drag_per_s=0.2, latency_s=0.04), False),
])
def test_fit_recovers_the_plant(true: PlantParams, separable: bool) -> None:
    fit = fit_plant(*_record(true, noise=0.03, seed=1))
    got = fit.as_dict()
    assert got["velocity_time_constant_s"] == pytest.approx(true.velocity_time_constant_s, rel=0.1)
    assert got["latency_s"] == pytest.approx(true.latency_s, abs=0.02)
    if separable:
        assert got["drag_per_s"] == pytest.approx(true.drag_per_s, abs=0.1)
        assert got["velocity_integral_gain"] == pytest.approx(true.velocity_integral_gain, abs=0.25)
    assert fit.rms_mps < 0.035  # down to the noise
    assert set(got) == set(FIT_FIELDS)


def test_fit_explains_more_than_the_nominal_plant() -> None:
    slow = PlantParams(velocity_time_constant_s=0.6, latency_s=0.15, drag_per_s=0.8)
    fit = fit_plant(*_record(slow, noise=0.02, seed=2))
    assert fit.rms_mps < 0.3 * fit.rms_nominal_mps


def test_bad_samples_are_refused() -> None:
    t_sp, sp, t_meas, v = _record(PlantParams(), 0.0, 3)
    v[5, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        fit_plant(t_sp, sp, t_meas, v)
    with pytest.raises(ValueError, match="too few"):
        fit_plant(t_sp[:1], sp[:1], t_meas[:5], v[:5])
