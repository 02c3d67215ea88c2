"""sitl.identify: the fit recovers an airframe it did not start from, from noisy samples of its response."""

from __future__ import annotations

import numpy as np
import pytest

from sitl.identify import EXCITATION_S, FIT_FIELDS, excitation, fit_plant, simulate_response, velocity_scale_of
from sitl.plant import PRESETS, PlantParams


def _record(true: PlantParams, noise: float, seed: int,
            scale: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[np.ndarray, ...]:
    t_sp = np.arange(0.0, EXCITATION_S + 2.0, 0.02)
    sp = np.array([excitation(t) for t in t_sp])
    t_meas = t_sp + 0.007  # telemetry arrives between setpoints, on the same clock
    v = simulate_response([true], t_sp, sp, t_meas, np.zeros(3), 100.0, scale)[0]
    return t_sp, sp, t_meas, v + np.random.default_rng(seed).normal(0.0, noise, v.shape)


def test_excitation_is_bounded_excites_every_axis_and_ends_at_rest() -> None:
    sp = np.array([excitation(t) for t in np.arange(-1.0, EXCITATION_S + 1.0, 0.01)])
    assert np.abs(sp).max() <= 3.0 + 1e-9
    assert excitation(EXCITATION_S - 0.01) == (0.0, 0.0, 0.0) and excitation(EXCITATION_S + 5.0) == (0.0, 0.0, 0.0)
    for axis in range(3):
        assert len({round(v, 3) for v in sp[:, axis]}) >= 3, axis


@pytest.mark.parametrize("true", [
    PlantParams(attitude_time_constant_s=0.12, latency_s=0.08, drag_per_s=0.7, thrust_time_constant_s=0.05),
    PlantParams(attitude_time_constant_s=0.3, latency_s=0.15, drag_per_s=1.4, thrust_time_constant_s=0.0),
])
def test_fit_recovers_the_airframe(true: PlantParams) -> None:
    fit = fit_plant(*_record(true, noise=0.03, seed=1))
    got = fit.as_dict()
    assert set(got) == set(FIT_FIELDS)
    # The attitude lag and the dead time trade off against each other; their sum is what the data
    # pins down, and each within a few hundredths of a second.
    assert got["attitude_time_constant_s"] + got["latency_s"] == pytest.approx(
        true.attitude_time_constant_s + true.latency_s, abs=0.02)
    assert got["latency_s"] == pytest.approx(true.latency_s, abs=0.03)
    assert got["drag_per_s"] == pytest.approx(true.drag_per_s, abs=0.1)
    assert got["thrust_time_constant_s"] == pytest.approx(true.thrust_time_constant_s, abs=0.03)
    assert fit.rms_mps < 0.035 and fit.rms_vertical_mps < 0.035  # down to the noise


def test_fit_explains_more_than_the_stiff_plant() -> None:
    """The fit varies the airframe, not PX4's gains: started from the vehicle's gains it explains a
    PX4 response far better than the stiff plant does (whose gains it cannot fit away)."""
    record = _record(PlantParams(), noise=0.02, seed=2)
    fit = fit_plant(*record)
    from_stiff = fit_plant(*record, start=PRESETS["stiff"])
    assert fit.rms_mps < 0.3 * from_stiff.rms_start_mps
    assert from_stiff.rms_mps > 2 * fit.rms_mps


def test_an_estimate_that_reads_slow_is_accounted_for() -> None:
    """PX4 controls its estimate: with the estimate reading 0.7x the truth on north, the vehicle flies
    1/0.7 times faster than commanded; a fit told the scale recovers the airframe from the truth."""
    true = PlantParams(attitude_time_constant_s=0.15, latency_s=0.07, drag_per_s=0.9)
    scale = (-0.3, 0.0, 0.0)
    t_sp, sp, t_meas, v_true = _record(true, noise=0.02, seed=4, scale=scale)
    fit = fit_plant(t_sp, sp, t_meas, v_true, velocity_scale=scale)
    assert fit.as_dict()["drag_per_s"] == pytest.approx(0.9, abs=0.1)
    assert fit.rms_mps < 0.03
    v_est = v_true * (1.0 + np.array(scale))
    assert velocity_scale_of(v_true, v_est)[0] == pytest.approx(-0.3, abs=0.01)


def test_bad_samples_are_refused() -> None:
    t_sp, sp, t_meas, v = _record(PlantParams(), 0.0, 3)
    v[5, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        fit_plant(t_sp, sp, t_meas, v)
    with pytest.raises(ValueError, match="too few"):
        fit_plant(t_sp[:1], sp[:1], t_meas[:5], v[:5])
