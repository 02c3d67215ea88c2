import numpy as np
import pytest

from sitl.wind import Gust, WindBatch, WindField, WindParams


def test_same_seed_same_wind_other_seed_other_wind() -> None:
    p = WindParams(mean_mps=2, max_mps=3, direction_deg=45)
    x = np.array([[1.0, 2.0, -10.0]])
    assert np.array_equal(WindField(p, 1).velocity(x, 3.3), WindField(p, 1).velocity(x, 3.3))
    assert not np.allclose(WindField(p, 1).velocity(x, 3.3), WindField(p, 2).velocity(x, 3.3))


def test_mean_and_cap_of_the_continuous_field() -> None:
    w = WindField(WindParams(mean_mps=2, max_mps=3, direction_deg=45), 5)
    samples = np.concatenate([w.velocity(np.zeros((1, 3)), t) for t in np.arange(0, 300, 0.25)])
    speed = np.hypot(samples[:, 0], samples[:, 1])
    assert speed.max() <= 3.0 + 1e-9
    assert 1.5 < speed.mean() < 2.5
    direction = np.rad2deg(np.arctan2(samples[:, 1].mean(), samples[:, 0].mean()))
    assert direction == pytest.approx(45, abs=10)


def test_nearby_drones_feel_correlated_but_different_wind() -> None:
    w = WindField(WindParams(mean_mps=2, max_mps=3), 3)
    t = np.arange(0, 120, 0.5)
    a = np.array([w.velocity(np.array([[0.0, 0.0, -10.0]]), s)[0, 0] for s in t])
    b = np.array([w.velocity(np.array([[0.0, 2.0, -10.0]]), s)[0, 0] for s in t])
    assert not np.allclose(a, b)
    assert np.corrcoef(a, b)[0, 1] > 0.5


def test_one_minus_cosine_gust() -> None:
    w = WindField(WindParams(mean_mps=0.0, max_mps=0.0, gusts=(Gust(26.0, 0.5, 7.0, direction_deg=90.0),)), 1)
    assert np.allclose(w.gust(25.9), 0.0)
    assert w.gust(26.25) == pytest.approx([0.0, 7.0, 0.0], abs=1e-9)
    assert np.allclose(w.gust(26.6), 0.0)


def test_batch_equals_individual_fields() -> None:
    fields = [WindField(WindParams(mean_mps=2, max_mps=3, gusts=(Gust(1.0, 0.5, 7.0),)), s) for s in (1, 2, 3)]
    pos = np.random.default_rng(0).normal(size=(3, 4, 3)) * 5
    for t in (0.0, 1.2, 9.0):
        want = np.stack([f.velocity(pos[k], t) for k, f in enumerate(fields)])
        assert np.allclose(WindBatch(fields).velocity(pos, t), want, atol=1e-12)


def _reference_batch_velocity(batch: WindBatch, positions: np.ndarray, t: float) -> np.ndarray:
    """WindBatch.velocity as first written (broadcasting, one fresh array per operation): what the
    tuned version must reproduce bit for bit."""
    p = positions - batch._mean[:, None, :] * t
    arg = np.einsum("snc,skc->snk", p, batch._wavevec) + (batch._omega * t)[:, None, :]
    waves = np.cos(arg[:, :, None, :] + batch._phase[:, None, :, :])
    w = np.einsum("snck,sck->snc", waves, batch._amp)
    w[..., :2] += batch._mean[:, None, :2]
    h = np.hypot(w[..., 0], w[..., 1])
    scale = np.minimum(1.0, batch._cap[:, None] / np.maximum(h, 1e-12))
    w[..., 0] *= scale
    w[..., 1] *= scale
    if batch._shared_gusts:
        return w + batch.fields[0].gust(t)
    return w + np.stack([f.gust(t) for f in batch.fields])[:, None, :]


@pytest.mark.parametrize("shared_gusts", [True, False])
def test_batch_is_bit_identical_to_the_reference_formulas(shared_gusts: bool) -> None:
    gusts = (Gust(1.0, 0.5, 7.0), Gust(1.2, 1.0, 4.0, direction_deg=200.0))
    params = [WindParams(mean_mps=2, max_mps=3, direction_deg=45, gusts=gusts)] * 3
    if not shared_gusts:
        params[1] = params[1].updated(gusts=(Gust(0.5, 2.0, 9.0),))
    batch = WindBatch([WindField(p, s) for s, p in zip((4, 5, 6), params, strict=True)])
    rng = np.random.default_rng(8)
    for n in (5, 2, 5):   # the per-n constants are cached: change n and come back
        for t in (0.0, 0.9, 1.1, 1.45, 2.0, 37.3):
            pos = rng.normal(size=(3, n, 3)) * 20
            assert batch.velocity(pos, t).tobytes() == _reference_batch_velocity(batch, pos, t).tobytes()
