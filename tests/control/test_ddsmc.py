import itertools

import numpy as np
import pytest

from agent.control.ddsmc import DDSMC, DDSMCGains
from agent.control.drone import DroneController
from agent.control.errors import swarm_errors
from agent.control.factory import make_law
from agent.control.graph import FormationGraph
from agent.control.law import CommandLimits, LawInputs

DT = 0.02


def inputs(xi_p, xi_q, eps, deg=1.0, xi_d=None) -> LawInputs:
    xi_p, xi_q, eps = (np.atleast_2d(np.asarray(x, float)) for x in (xi_p, xi_q, eps))
    return LawInputs(xi_p, xi_q, eps, np.full(xi_p.shape[0], deg), np.zeros_like(xi_p) if xi_d is None else xi_d)


def test_first_step_equivalent_control_by_hand() -> None:
    g = DDSMCGains(k1p=5.0, k1q=1.5, k2p=0.0, k2q=0.0, lam=0.0, lambda_sp=0.0)
    law = DDSMC(g, 1, DT, CommandLimits(100, 100))
    out = law.step(inputs([1.0, 0, 0], [-0.5, 0, 0], [0.8, 0, 0], deg=2.0))
    # u_p = (Ts ε + K1p e_p) / (Ts l̄) = ε/l̄ + k1p e_p / l̄ with e_p = -ξ_p;  u_q = K1q e_q / l̄
    u_p = 0.8 / 2 + 5.0 * (-1.0) / 2
    u_q = 1.5 * 0.5 / 2
    assert out.command[0, 0] == pytest.approx(u_p + u_q)
    assert np.allclose(out.command[0, 1:], 0.0)
    assert out.valid[0]


# Only the position row's proportional term: Φ̂ frozen at Φ0, no observer, finite-time, switching
# or velocity-row terms, unlimited speed.
POSITION_ROW_ONLY = dict(k1q=0.0, k2p=0.0, k2q=0.0, eta=0.0, h_p=0.0, lam=0.0, lambda_sp=0.0)


def _fly_exact_data_model(k1p: float, steps: int) -> list[float]:
    """One drone that sees only a resting leader, on a plant where the paper's data model is exact:
    p(k+1) = p(k) + Ts·v(k), so y_p = Ts·l̄·u and Φ_p = Ts·l̄. Returns |e_p| per step."""
    law = DDSMC(DDSMCGains(k1p=k1p, **POSITION_ROW_ONLY), 1, DT, CommandLimits(1e9, 1e9))
    p, errors = 1.0, []
    for _ in range(steps):
        errors.append(abs(p))
        v = law.step(inputs([p, 0, 0], [0, 0, 0], [0, 0, 0])).command[0, 0]
        p += DT * v
    return errors


def test_position_row_error_dynamics_are_one_minus_k1_per_step() -> None:
    """Under the equivalent control the position error obeys e(k+1) = (1 - K1p) e(k), K1p = k1p·Ts."""
    k1p = 10.0
    e = _fly_exact_data_model(k1p, 30)
    ratios = [b / a for a, b in itertools.pairwise(e)]
    assert np.allclose(ratios, 1.0 - k1p * DT, rtol=1e-9)


def test_printed_gains_read_per_step_diverge_and_as_rates_converge() -> None:
    """A2: the paper's k1,p = 2.5 read as a per-step K1 makes |1 - K1| = 1.5: the error grows 1.5x per
    step. Read as a rate (K1p = 2.5·Ts = 0.05 per step), as the law does, it contracts 0.95x."""
    per_step = _fly_exact_data_model(2.5 / DT, 20)   # k1p such that K1p = 2.5 per step
    as_rate = _fly_exact_data_model(2.5, 20)
    assert per_step[-1] > 1000 * per_step[0]
    assert as_rate[-1] == pytest.approx(0.95 ** 19 * as_rate[0], rel=1e-9)


def test_linearised_law_is_a_consensus_pd_with_feed_forward() -> None:
    """What the law is: with Φ̂ at Φ0, d̂ = 0, no finite-time or switching term, the command is
    v = ε/l̄ + (λ/l̄²)Δε_f - (k1p ξ_p + k1q ξ_q)/l̄, a consensus PD with the neighbours' velocity fed
    forward (ε_f the λ term's low-pass of ε, restarted at ε on the first sample: Δε_f = 0 there)."""
    g = DDSMCGains(k2p=0.0, k2q=0.0, eta=0.0, h_p=0.0, lambda_sp=0.0)
    law = DDSMC(g, 4, DT, CommandLimits(1e9, 1e9))
    rng = np.random.default_rng(8)
    deg = np.array([1.0, 2.0, 2.0, 3.0])
    alpha = DT / (g.lam_filter_s + DT)
    eps_f = np.zeros((4, 3))
    for k in range(30):
        xp, xq, eps = (rng.normal(size=(4, 3)) for _ in range(3))
        out = law.step(LawInputs(xp, xq, eps, deg, np.zeros((4, 3))))
        if k == 0:
            eps_f = eps
        new_f = eps_f + alpha * (eps - eps_f)
        expect = (eps + g.lam / deg[:, None] * (new_f - eps_f) - g.k1p * xp - g.k1q * xq) / deg[:, None]
        assert np.allclose(out.command, expect, rtol=1e-9, atol=1e-12), k
        eps_f = new_f


def test_nan_input_gives_zero_command_and_keeps_state() -> None:
    law = DDSMC(DDSMCGains(), 2, DT)
    for _ in range(5):
        law.step(inputs([[0.1, 0, 0], [0.2, 0, 0]], [[0, 0, 0]] * 2, [[1, 0, 0]] * 2))
    before = law.snapshot()
    out = law.step(inputs([[np.nan, 0, 0], [0.2, 0, 0]], [[0, 0, 0]] * 2, [[1, 0, 0]] * 2))
    assert np.array_equal(out.command[0], np.zeros(3)) and not out.valid[0]
    assert out.valid[1] and np.all(np.isfinite(out.command))
    after = law.snapshot()
    assert np.array_equal(before["estimator"]["phi"][0], after["estimator"]["phi"][0])
    assert np.array_equal(before["observer"]["d_hat"][0], after["observer"]["d_hat"][0])


def test_limits_clamp_the_setpoint() -> None:
    law = DDSMC(DDSMCGains(), 1, DT, CommandLimits(max_speed_mps=2.0, max_vertical_speed_mps=0.5))
    out = law.step(inputs([-50.0, -50.0, 40.0], [0, 0, 0], [0, 0, 0]))
    assert np.hypot(*out.command[0, :2]) == pytest.approx(2.0)
    assert out.command[0, 2] == pytest.approx(-0.5)
    assert out.saturated[0]


def test_snapshot_restore_replays_bit_exactly() -> None:
    rng = np.random.default_rng(3)
    seq = [inputs(rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), rng.normal(size=(3, 3))) for _ in range(40)]
    a = DDSMC(DDSMCGains(), 3, DT)
    for x in seq[:20]:
        a.step(x)
    snap = a.snapshot()
    first = [a.step(x).command for x in seq[20:]]
    b = DDSMC(DDSMCGains(), 3, DT)
    b.restore(snap)
    second = [b.step(x).command for x in seq[20:]]
    assert all(np.array_equal(x, y) for x, y in zip(first, second, strict=True))


def test_unknown_gain_names_are_rejected() -> None:
    with pytest.raises(ValueError, match="unknown DDSMC gains"):
        DDSMCGains.from_mapping({"k1": 2.0})
    # a retired mode switch loads at the value the law flies (old configs and flight logs), not otherwise
    assert DDSMCGains.from_mapping({"eso_order": 2, "model_input": "command"}) == DDSMCGains()
    with pytest.raises(ValueError, match="research variant"):
        DDSMCGains.from_mapping({"eso_order": 1})
    with pytest.raises(ValueError, match="unknown controller type"):
        make_law("pid", None, 1, DT)


@pytest.mark.parametrize("kind", ["ddsmc", "baseline", "mfac"])
def test_per_drone_path_equals_vectorised_path(kind: str) -> None:
    """Each agent's DroneController and the simulator's vectorised law give the same commands."""
    g = FormationGraph.from_neighbours({1: [], 2: [1], 3: [1, 2]}, sees_leader=[1])
    d = np.array([[0, -2.0, 0], [-1.2, -4, 0], [1.2, -4, 0]])
    rng = np.random.default_rng(11)
    swarm = make_law(kind, None, 3, DT)
    drones = {i: DroneController(i, kind, None, DT) for i in g.ids}
    p = rng.normal(size=(3, 3)) * 2
    q = np.zeros((3, 3))
    for k in range(150):
        p0, q0 = np.array([k * DT, 0, -10.0]), np.array([1.0, 0, 0])
        xi_p, xi_q, eps = swarm_errors(p, q, p0, q0, d, g.adjacency, g.leader_links)
        xi_d = g.degrees[:, None] * d - g.adjacency @ d
        vec = swarm.step(LawInputs(xi_p, xi_q, eps, g.degrees, xi_d)).command
        per = np.stack([
            drones[i].step((p[j], q[j]), {n: (p[g.index(n)], q[g.index(n)]) for n in g.neighbours_of(i)},
                           (p0, q0) if g.leader_links[j] else None, {m: d[g.index(m)] for m in g.ids}).velocity
            for j, i in enumerate(g.ids)])
        # MFAC's estimator sees increments: where one of its branches (learning gate, saturation freeze,
        # reset) is decided within an ulp the two paths (plain floats, NumPy) can take different sides for
        # a step, a few 1e-9 m/s apart, and converge back (measured: 5e-9 at most over 300 steps).
        tol = 1e-8 if kind == "mfac" else 1e-9
        assert np.max(np.abs(per - vec)) < tol, (k, np.max(np.abs(per - vec)))
        q = q + 0.3 * (vec - q)
        p = p + q * DT + rng.normal(scale=0.005, size=(3, 3))


def test_topology_change_resets_history_not_estimates() -> None:
    c = DroneController(2, "ddsmc", None, DT)
    offs = {1: np.zeros(3), 2: np.array([0, -2.0, 0]), 3: np.zeros(3)}
    for k in range(50):
        c.step((np.array([0, -2.0 + 0.01 * k, 0]), np.zeros(3)), {1: (np.zeros(3), np.zeros(3)),
                                                                  3: (np.zeros(3), np.zeros(3))}, None, offs)
    phi = list(c.law.snapshot()["phi"])
    out = c.step((np.array([0, -1.5, 0]), np.zeros(3)), {1: (np.zeros(3), np.zeros(3))}, None, offs)
    assert out.valid
    assert list(c.law.snapshot()["phi"]) == phi  # no increment spans the change


def test_eso_lag_runs_outside_the_learning_gate() -> None:
    """A drone 2 m out (gate 0.5 m): d̂ must not learn, but the observer's lagged-input model still
    follows the command sent (A16), u_lag = α·v(k-1), α = 0.02 / (0.18 + 0.02) = 0.1."""
    g = DDSMCGains(learn_gate_m=0.5, eso_lag_s=0.18)
    law = DDSMC(g, 1, DT, CommandLimits(100, 100))
    first = law.step(inputs([2.0, 0, 0], [0, 0, 0], [0, 0, 0])).command
    law.step(inputs([1.9, 0, 0], [0, 0, 0], [0, 0, 0]))
    assert not law.observer.d_hat.any()
    assert np.allclose(law.observer.u_lag[0, :3], 0.1 * first[0])  # type: ignore[attr-defined]


def test_no_feed_forward_kick_after_a_history_reset() -> None:
    """A formation in steady motion (ξ = 0, neighbours at 1 m/s): a topology change resets the
    history, and the next command is the steady one, ε/l̄. (The λ term's increment once spanned the
    reset, from a filter state of 0: a one-sample kick of λ ε / l̄², 4 m/s at λ = 4, l̄ = 1.)"""
    law = DDSMC(DDSMCGains(lam=4.0, eta=0.0, h_p=0.0), 1, DT, CommandLimits(100, 100))
    steady = inputs([0, 0, 0], [0, 0, 0], [1.0, 0, 0])
    first = law.step(steady).command[0, 0]
    for _ in range(50):
        law.step(steady)
    law.reset_history()
    again = law.step(steady).command[0, 0]
    assert first == pytest.approx(1.0, abs=1e-9) and again == pytest.approx(1.0, abs=1e-6)


def test_clamp_diagnostics_report_bounded_estimates_at_their_bounds() -> None:
    """phi_clamped / d_hat_clamped: 1.0 per drone while Φ̂ (position row) or d̂ sits at its bound."""
    g = DDSMCGains(phi_bounds=(0.5, 2.0), eso_limit=0.2, dead_zone=0.0, learn_gate_m=None, eta=0.5, h_p=0.5)
    law = DDSMC(g, 2, DT, CommandLimits(100, 100))
    out = law.step(inputs([[0.0, 0, 0]] * 2, [[0, 0, 0]] * 2, [[0, 0, 0]] * 2))
    assert not out.diagnostics["phi_clamped"].any() and not out.diagnostics["d_hat_clamped"].any()
    # drone 0's neighbour moves at 1 m/s, drone 0 never moves (ξ_p falls by Ts per step, ξ_q = -1):
    # y_p = Δξ_p + Ts ε = 0 against a command of ~1 m/s, so Φ̂ falls to its floor and d̂ to -limit
    for k in range(1, 200):
        out = law.step(inputs([[-DT * k, 0, 0], [0.0, 0, 0]], [[-1.0, 0, 0], [0, 0, 0]], [[1.0, 0, 0], [0, 0, 0]]))
    assert np.array_equal(out.diagnostics["phi_clamped"], [1.0, 0.0])
    assert np.array_equal(out.diagnostics["d_hat_clamped"], [1.0, 0.0])
