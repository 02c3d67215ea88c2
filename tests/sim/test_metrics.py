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
    # Judged on the 1 s centred average: of 2.5 e^-t that is 2.5 e^-t sinh(0.5) / 0.5.
    assert m["settle_time_s"] == pytest.approx(np.log(2.5 * np.sinh(0.5) / 0.5 / 0.09), abs=0.03)
    # 0.5 m until 22 s, then ~0.01: the average is below 0.1 once under 18 % of its second is the step.
    assert m["reconverge_time_s"] == [pytest.approx(2.0 + 0.5 - 0.18, abs=0.03)]
    assert m["error_at_s"]["2"] == pytest.approx(2.5 * np.exp(-2) + 0.01)
    assert not m["diverged"] and m["peak_gust_error_m"] is None


def test_never_settling_and_divergence() -> None:
    t = np.arange(0, 10.001, 0.02)
    m = curve_metrics(t, 0.2 + 0 * t, [], [], [], 10)
    assert m["settle_time_s"] is None and m["error_at_s"]["30"] is None
    m = flight_metrics(t, np.stack([0 * t, np.where(t > 5, np.nan, 0.0)]), [1, 2], [], [], [], 10)
    assert m["diverged"] and m["per_seed"]["2"]["diverged"] and not m["per_seed"]["1"]["diverged"]


def test_a_short_excursion_does_not_unsettle_and_a_long_one_does() -> None:
    t = np.arange(0, 40.001, 0.02)
    base = 2.5 * np.exp(-t / 1.0) + 0.05
    short, long_ = base.copy(), base.copy()
    short[(t >= 20) & (t < 20.2)] = 0.13    # 0.2 s just above the band: PX4's estimate does this
    long_[(t >= 20) & (t < 22)] = 0.13      # 2 s above it: not settled until it is over
    s1 = curve_metrics(t, short, [], [], [], 40)["settle_time_s"]
    s2 = curve_metrics(t, long_, [], [], [], 40)["settle_time_s"]
    assert s1 is not None and s1 < 5.0
    assert s2 is not None and s2 > 21.0


def test_error_after_the_gust_is_taken_after_each_seeds_own_gust() -> None:
    """Two seeds, gusts at 24 and 28 s, each decaying as exp(-(t - g)): 4 s after its own gust each
    reads the same, while a fixed t = 30 s reads 6 s after one gust and 2 s after the other."""
    t = np.arange(0, 40.001, 0.02)

    def after(g: float) -> np.ndarray:
        return np.where(t >= g, 0.5 * np.exp(-(t - g)), 0.0) + 0.01

    errors = np.stack([after(24.0), after(28.0)])
    m = flight_metrics(t, errors, [1, 2], [], [], [26.0], 40, seed_events=[([], [24.0]), ([], [28.0])])
    want = 0.5 * np.exp(-4.0) + 0.01
    assert m["per_seed"]["1"]["error_after_gust_s"]["4"] == pytest.approx(want)
    assert m["per_seed"]["2"]["error_after_gust_s"]["4"] == pytest.approx(want)
    assert m["error_after_gust_s"]["4"] == pytest.approx(want)
    assert m["error_at_s"]["30"] == pytest.approx(0.25 * (np.exp(-6.0) + np.exp(-2.0)) + 0.01)
    assert curve_metrics(t, errors[0], [], [], [], 40)["error_after_gust_s"]["4"] is None  # no gust
