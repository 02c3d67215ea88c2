"""The research variants of sitl/ablation.py: each does what its row of the ablation table claims."""

import numpy as np
import pytest

from agent.control.ddsmc import DDSMC, DDSMCGains
from agent.control.law import CommandLimits, LawInputs
from agent.control.observer import ObserverGains
from sitl.ablation import REPORT_ABLATIONS, AblatedDDSMC, Ablation, Form, PrintedObserver

ALL = np.ones((1, 6), dtype=bool)
DT = 0.02
LIM = CommandLimits(100.0, 100.0)


def _inputs(xp: float, xq: float = 0.0, eps: float = 0.0, deg: float = 1.0) -> LawInputs:
    row = lambda v: np.array([[v, 0.0, 0.0]])  # noqa: E731
    return LawInputs(row(xp), row(xq), row(eps), np.array([deg]), np.zeros((1, 3)))


def test_eq20_first_order_by_hand() -> None:
    obs = PrintedObserver(ObserverGains(h_p=0.5, h_q=0.25), 1, DT, order=1, delta=0.0)
    d = obs.update(np.full((1, 6), 2.0), np.ones((1, 6)), np.ones((1, 6)), ALL, ALL)
    # innovation = y - Φ̂u - d̂ = 1 -> d̂ = H·1
    assert np.allclose(d, [[0.5] * 3 + [0.25] * 3])


def test_eso_as_printed_learns_minus_delta_u() -> None:
    """With (Φ̂ + δ)u in the predictor the observer learns -δ·u: it cancels the δ the paper added (A6)."""
    obs = PrintedObserver(ObserverGains(h_p=1.0, h_q=1.0), 1, DT, order=1, delta=1.15)
    d = obs.update(np.full((1, 6), 1.0), np.ones((1, 6)), np.ones((1, 6)), ALL, ALL)
    assert np.allclose(d, -1.15)


def test_second_order_observer_filters_differenced_noise_better_than_eq20() -> None:
    """A15: both reject a constant disturbance; the flying (second-order) one passes far less of a
    differenced position noise into d̂."""
    rng = np.random.default_rng(0)
    noise = rng.normal(size=(400, 1, 6)) * 0.5
    out = {}
    for order in (1, 2):
        obs = PrintedObserver(ObserverGains(h_p=0.2, h_q=0.2), 1, DT, order=order, delta=0.0)
        trace = []
        for k in range(400):
            obs.update(1.7 + noise[k] - (noise[k - 1] if k else 0.0), np.ones((1, 6)), np.ones((1, 6)), ALL, ALL)
            trace.append(obs.d_hat.copy())
        out[order] = np.array(trace)[200:]
    for order in (1, 2):
        assert np.allclose(out[order].mean(), 0.7, atol=0.02)
    assert out[2].std() < 0.5 * out[1].std()
    with pytest.raises(ValueError):
        PrintedObserver(ObserverGains(), 1, DT, order=3, delta=0.0)


def test_the_default_form_is_the_flying_law_bit_for_bit() -> None:
    rng = np.random.default_rng(4)
    a, b = DDSMC(DDSMCGains(), 3, DT), AblatedDDSMC(DDSMCGains(), 3, DT, None, Form())
    printed = AblatedDDSMC(DDSMCGains(), 3, DT, None, Form(observer_order=2, observer_delta=False))
    for _ in range(60):
        x = [rng.normal(size=(3, 3)) for _ in range(4)]
        inp = LawInputs(x[0], x[1], x[2], np.array([1.0, 2.0, 1.0]), x[3])
        outs = [law.step(inp) for law in (a, b, printed)]
        for o in outs[1:]:
            assert np.array_equal(o.command, outs[0].command)
            assert np.array_equal(o.diagnostics["d_hat"], outs[0].diagnostics["d_hat"])


def test_delta_in_the_equivalent_control_divides_the_feed_forward() -> None:
    """A5: (Φ̂ + δ)⁻¹ cuts the neighbours' velocity feed-forward to 1 / (1 + δ) of itself."""
    g = DDSMCGains(k1p=0.0, k1q=0.0, k2p=0.0, k2q=0.0, lam=0.0, lambda_sp=0.0, h_p=0.0)
    flying = DDSMC(g, 1, DT, LIM).step(_inputs(0.0, eps=1.0)).command[0, 0]
    printed = AblatedDDSMC(g, 1, DT, LIM, Form(delta_in_equivalent=True)).step(_inputs(0.0, eps=1.0)).command[0, 0]
    assert flying == pytest.approx(1.0) and printed == pytest.approx(1.0 / (1.0 + g.delta))


def test_model_input_row_regresses_on_u_p_not_the_setpoint_sent() -> None:
    """A11: a drone with only a velocity error commands v = u_q; as printed the position row's
    data-model input is u_p = 0, so the estimator sees no excitation and Φ̂ cannot move."""
    g = DDSMCGains(k1q=1.0, dead_zone=0.0, learn_gate_m=None, h_p=0.0, lambda_sp=0.0, k2q=0.0)
    laws = {"flying": DDSMC(g, 1, DT, LIM), "printed": AblatedDDSMC(g, 1, DT, LIM, Form(model_input_row=True))}
    for law in laws.values():
        for k in range(20):
            law.step(_inputs(0.0, xq=-1.0 + 0.01 * k))
    assert np.allclose(laws["printed"].estimator.phi[0, :3], 1.0)
    assert not np.allclose(laws["flying"].estimator.phi[0, :3], 1.0)


@pytest.mark.parametrize("form", [Form(lag_follows_learning=True), Form(gate_estimator=False),
                                  Form(freeze_saturated=False)], ids=["lag", "gate", "freeze"])
def test_mask_forms_change_only_what_they_name(form: Form) -> None:
    """Outside the gate (2 m out, gate 0.5 m) and after a saturated command."""
    g = DDSMCGains(learn_gate_m=0.5, dead_zone=0.0)
    lim = CommandLimits(1.0, 1.0)
    flying, variant = DDSMC(g, 1, DT, lim), AblatedDDSMC(g, 1, DT, lim, form)
    for law in (flying, variant):
        law.step(_inputs(2.0))
        law.step(_inputs(1.9))
    if form.lag_follows_learning:
        assert flying.observer.u_lag.any() and not variant.observer.u_lag.any()  # type: ignore[attr-defined]
    if not form.gate_estimator:
        assert np.allclose(flying.estimator.phi, 1.0) and not np.allclose(variant.estimator.phi, 1.0)
    if not form.freeze_saturated:
        # inside the gate but saturated: the flying law freezes d̂, the variant learns
        for law in (flying, variant):
            law.step(_inputs(0.3, eps=5.0))
            law.step(_inputs(0.3, eps=5.0))
        assert not flying.observer.d_hat.any() and variant.observer.d_hat.any()


def test_every_report_row_builds_and_flies_a_step() -> None:
    assert len({a.label for a in REPORT_ABLATIONS}) == len(REPORT_ABLATIONS)
    for abl in REPORT_ABLATIONS:
        law = abl.factory()(abl.kind, None, 2, DT, LIM)
        out = law.step(LawInputs(np.ones((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2), np.zeros((2, 3))))
        assert out.valid.all() and np.isfinite(out.command).all(), abl.label
    with pytest.raises(ValueError, match="form applies"):
        Ablation("x", kind="baseline", form=Form()).factory()("baseline", None, 1, DT, LIM)


def test_measure_counts_the_time_estimates_sit_at_their_bounds() -> None:
    """The "bounded" check that can fail: with Eq. 17 on the velocity row too (A10), Φ̂_q sinks to its
    floor and stays there (80 % of the first 20 s); the flying law's Φ̂ is at a bound less often
    (53 %: on PX4's estimate errors the fast η still drives it to its bounds half the time)."""
    from pathlib import Path

    import yaml

    from sitl.ablation import measure
    from sitl.scenario import parse_scenario

    # The tuning flight (PX4's plant and estimate, wind and gust), its first 20 s, one tuning seed.
    data = yaml.safe_load((Path(__file__).resolve().parents[2] / "configs/experiments/tuning.yaml").read_text())
    sc = parse_scenario({**data, "duration_s": 20, "seeds": [1]})
    flying = measure(sc, Ablation("flying"))
    pinned = measure(sc, Ablation("A10", form=Form(adapt_velocity_row=True)))
    assert 0.0 <= flying["phi_at_bound"] < pinned["phi_at_bound"] - 0.1
    assert 0.7 < pinned["phi_at_bound"] <= 1.0
    assert flying["d_hat_at_limit"] == 0.0
    assert 0.3 < flying["delta_d_p50"] < 3.0  # the observer's one-step error, m/s: differenced noise
