"""The comparison PD and its integral path (baseline+I): DDSMC's observer with DDSMC's protections."""

import numpy as np
import pytest

from agent.control.baseline import BaselineGains, ConsensusPD
from agent.control.law import CommandLimits, LawInputs

DT = 0.02


def _one(xp: float, xq: float = 0.0, eps: float = 0.0) -> LawInputs:
    row = lambda v: np.array([[v, 0.0, 0.0]])  # noqa: E731
    return LawInputs(row(xp), row(xq), row(eps), np.array([1.0]), np.zeros((1, 3)))


def _fly(gains: dict, steps: int = 1500, drift: float = 0.3, start: float = 0.0) -> np.ndarray:
    """One drone behind a resting leader on a first-order velocity loop (τ 0.25 s) that a constant
    wind pushes: at a steady setpoint v its velocity settles at v + `drift` (the inner loop does not
    reject it). Position error per step."""
    law = ConsensusPD(BaselineGains.from_mapping(gains), 1, DT, CommandLimits(8.0, 3.0))
    p, q, out = start, 0.0, []
    for _ in range(steps):
        v = law.step(_one(p, q)).command[0, 0]
        q += DT / 0.25 * (v + drift - q)
        p += DT * q
        out.append(p)
    return np.array(out)


def test_the_pd_is_the_printed_formula() -> None:
    g = BaselineGains(kp=3.0, kv=0.5, tau_nominal_s=0.0)
    out = ConsensusPD(g, 1, DT, CommandLimits(100, 100)).step(_one(0.4, 0.2, 1.5))
    assert out.command[0, 0] == pytest.approx(1.5 - 3.0 * 0.4 - 0.5 * 0.2)
    assert set(out.diagnostics) == {"xi"}


def test_the_integral_path_removes_the_offset_the_pd_keeps() -> None:
    pd = _fly({})
    pi = _fly({"h_i": 0.2})
    # the PD settles where kp·e balances the drift (0.3 / 11.85 = 2.5 cm); the observer learns the drift
    assert np.mean(pd[-250:]) == pytest.approx(0.3 / BaselineGains().kp, rel=0.1)
    assert abs(np.mean(pi[-250:])) < 0.1 * abs(np.mean(pd[-250:]))


def test_the_integral_path_learns_only_inside_its_gate_and_not_through_saturation() -> None:
    g = BaselineGains(h_i=0.3, i_gate_m=0.5)
    law = ConsensusPD(g, 1, DT, CommandLimits(100, 100))
    for _ in range(20):  # 2 m out, the drone not moving: outside the gate
        law.step(_one(2.0))
    assert not law.observer.d_hat.any()
    assert law.observer.u_lag.any()  # its lag state still follows the command (DDSMC's A16)
    sat = ConsensusPD(g, 1, DT, CommandLimits(0.1, 0.1))
    for _ in range(20):  # inside the gate but every command saturates
        sat.step(_one(0.3, 0.0, 0.0))
    assert not sat.observer.d_hat.any()
    free = ConsensusPD(g, 1, DT, CommandLimits(100, 100))
    for _ in range(20):  # inside the gate, not saturated: it learns
        free.step(_one(0.3, 0.0, 0.0))
    assert free.observer.d_hat.any()


def test_the_retired_integrator_gain_is_refused_unless_off() -> None:
    assert BaselineGains.from_mapping({"ki": 0.0}) == BaselineGains()
    with pytest.raises(ValueError, match="retired"):
        BaselineGains.from_mapping({"ki": 0.01})


def test_snapshot_restore_replays_the_integral_path_bit_exactly() -> None:
    rng = np.random.default_rng(1)
    seq = [LawInputs(*(rng.normal(size=(2, 3)) * 0.3 for _ in range(3)), np.array([1.0, 2.0]),
                     np.zeros((2, 3))) for _ in range(60)]
    a = ConsensusPD(BaselineGains(h_i=0.3, i_delay_s=0.06), 2, DT)
    for x in seq[:30]:
        a.step(x)
    b = ConsensusPD(BaselineGains(h_i=0.3, i_delay_s=0.06), 2, DT)
    b.restore(a.snapshot())
    for x in seq[30:]:
        assert np.array_equal(a.step(x).command, b.step(x).command)
