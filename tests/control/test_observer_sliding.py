import numpy as np
import pytest

from agent.control.observer import ExtendedStateObserver, ObserverGains
from agent.control.sliding import IntegralSlidingSurface, SlidingGains, sig

ALL = np.ones((1, 6), dtype=bool)


def test_eso_limit_and_mask() -> None:
    obs = ExtendedStateObserver(ObserverGains(h_p=1.0, h_q=1.0, limit=0.3), 2, 0.02)
    learn = np.array([[True] * 6, [False] * 6])
    d = obs.update(np.full((2, 6), 5.0), np.zeros((2, 6)), np.ones((2, 6)), learn, None)
    assert np.allclose(d[0], 0.3) and np.allclose(d[1], 0.0)


def test_a_row_with_zero_gain_does_not_observe() -> None:
    obs = ExtendedStateObserver(ObserverGains(h_p=0.5, h_q=0.0), 1, 0.02)
    for _ in range(3):
        d = obs.update(np.full((1, 6), 2.0), np.ones((1, 6)), np.ones((1, 6)), None, None)
    assert np.all(d[0, :3] > 0) and not d[0, 3:].any() and not obs.w[0, 3:].any()
    off = ExtendedStateObserver(ObserverGains(h_p=0.0, h_q=0.0, lag_s=0.1), 1, 0.02)
    off.update(np.full((1, 6), 2.0), np.ones((1, 6)), np.ones((1, 6)), None, None)
    assert not off.d_hat.any() and not off.u_lag.any() and not off.w.any()


def test_eso_rejects_a_constant_disturbance() -> None:
    obs = ExtendedStateObserver(ObserverGains(h_p=0.2, h_q=0.2), 1, 0.02)
    for _ in range(200):
        obs.update(np.full((1, 6), 0.7) + 1.0, np.ones((1, 6)), np.ones((1, 6)), ALL, ALL)
    assert np.allclose(obs.d_hat, 0.7, atol=1e-6)


def test_eso_order2_by_hand() -> None:
    # h = 0.5: β1 = 2h - h² = 0.75, β2 = h² = 0.25. Innovation 1 on the first step:
    # w = 0.25·0 + 1 = 1, d̂ = 0.25; second step innovation 1 - 0.25 = 0.75: w = 0.25 + 0.75 = 1, d̂ = 0.5.
    obs = ExtendedStateObserver(ObserverGains(h_p=0.5, h_q=0.5), 1, 0.02)
    y, u, phi = np.full((1, 6), 2.0), np.ones((1, 6)), np.ones((1, 6))
    assert np.allclose(obs.update(y, u, phi, ALL, ALL), 0.25)
    assert np.allclose(obs.update(y, u, phi, ALL, ALL), 0.5)


def test_sig() -> None:
    assert sig(np.array([-8.0, 0.0, 8.0]), 1 / 3) == pytest.approx([-2.0, 0.0, 2.0])


def test_surface_starts_at_zero_and_integrates() -> None:
    surf = IntegralSlidingSurface(SlidingGains(k1=(0.1, 0.2), k2=(0.0, 0.0)), 1)
    e0 = np.full((1, 6), 3.0)
    assert np.allclose(surf.surface(e0), 0.0)          # e(k0) is subtracted: no reaching phase
    surf.accumulate(surf.reaching_term(e0))
    # nominal closed loop e(k+1) = (1 - K1) e(k): s stays on the surface
    e1 = e0 * (1 - surf.K1)
    assert np.allclose(surf.surface(e1), 0.0)
    # a drone that did not move: s = K1 e0 (departure from the model)
    surf.accumulate(surf.reaching_term(e1))
    assert np.allclose(surf.surface(e1), surf.K1 * e0 + surf.K1 * e1 - (e0 - e1))


def test_switching_boundary_layer_and_freeze() -> None:
    surf = IntegralSlidingSurface(SlidingGains(lambda_s=(1.0, 2.0), boundary=0.1, s_limit=5.0), 1)
    out = surf.switching(np.array([[0.05, 1.0, -1.0, 0.05, 1.0, -1.0]]))
    assert np.allclose(out, [[0.5, 1.0, -1.0, 1.0, 2.0, -2.0]])
    surf.surface(np.zeros((1, 6)))
    surf.accumulate(np.ones((1, 6)), frozen=np.array([[True]]))
    assert np.allclose(surf.acc, 0.0)
    assert np.allclose(IntegralSlidingSurface(SlidingGains(), 1).switching(np.ones((1, 6))), 0.0)


def test_eso_lag_state_advances_while_learning_is_gated() -> None:
    """`advance` (A16): gated samples advance u_lag, not d̂ or w. By hand:
    α = Ts / (lag + Ts) = 0.02 / 0.2 = 0.1; u = 1 -> u_lag 0.1, 0.19 over two gated samples, 0.271 on
    the third (learning) one; ν = 0.5 - 0.271 = 0.229, h = 0.5: β1 = 0.75, β2 = 0.25 -> w = 0.229,
    d̂ = 0.25 · 0.229. Frozen with the learning mask (before A16), u_lag is 0.1 on the third sample: ν = 0.4."""
    u, phi, y = np.ones((1, 6)), np.ones((1, 6)), np.full((1, 6), 0.5)
    off = np.zeros((1, 6), dtype=bool)
    gains = ObserverGains(h_p=0.5, h_q=0.5, lag_s=0.18)
    ungated = ExtendedStateObserver(gains, 1, 0.02)
    frozen = ExtendedStateObserver(gains, 1, 0.02)
    for expect in (0.1, 0.19):
        ungated.update(y, u, phi, off, None)
        frozen.update(y, u, phi, off, off)
        assert np.allclose(ungated.u_lag, expect) and np.allclose(frozen.u_lag, 0.0)
        assert not ungated.d_hat.any() and not ungated.w.any()
    ungated.update(y, u, phi, None, None)
    frozen.update(y, u, phi, None, None)
    assert np.allclose(ungated.u_lag, 0.271) and np.allclose(ungated.w, 0.229)
    assert np.allclose(ungated.d_hat, 0.25 * 0.229)
    assert np.allclose(frozen.u_lag, 0.1) and np.allclose(frozen.d_hat, 0.25 * 0.4)
