import numpy as np
import pytest

from sitl.metrics import curve_metrics, flight_metrics, formation_error


def test_formation_error_is_mean_distance_to_slot() -> None:
    p = np.array([[1.0, 0, 0], [0, 3.0, 0]])
    d = np.array([[0.0, 0, 0], [0, 2.0, 0]])
    assert formation_error(p, np.zeros(3), d) == pytest.approx(1.0)


def test_settle_and_reconverge_on_a_synthetic_curve() -> None:
    t = np.arange(0, 70.001, 0.02)
    e = 2.5 * np.exp(-t / 1.0) + 0.01
    e[(t >= 20) & (t < 22)] = 0.5          # a formation change at 20 s, back below 0.1 at 22 s
    m = curve_metrics(t, e, events=[20.0], formation_changes=[20.0], gust_times=[], duration_s=70)
    assert m["settle_time_s"] == pytest.approx(np.log(2.5 / 0.09), abs=0.03)
    assert m["reconverge_time_s"] == [pytest.approx(2.0, abs=0.03)]
    assert m["error_at_s"]["2"] == pytest.approx(2.5 * np.exp(-2) + 0.01)
    assert not m["diverged"] and m["peak_gust_error_m"] is None


def test_never_settling_and_divergence() -> None:
    t = np.arange(0, 10.001, 0.02)
    m = curve_metrics(t, 0.2 + 0 * t, [], [], [], 10)
    assert m["settle_time_s"] is None and m["error_at_s"]["30"] is None
    m = flight_metrics(t, np.stack([0 * t, np.where(t > 5, np.nan, 0.0)]), [1, 2], [], [], [], 10)
    assert m["diverged"] and m["per_seed"]["2"]["diverged"] and not m["per_seed"]["1"]["diverged"]
