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


def test_printed_gains_read_per_step_diverge() -> None:
    """e(k+1) = (1 - K1) e(k): K1 = 2.5 per step (the paper as printed) cannot contract."""
    k1 = 2.5
    assert abs(1 - k1) > 1
    assert abs(1 - k1 * DT) < 1  # read as a rate it does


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
        assert np.max(np.abs(per - vec)) < 1e-9, (k, np.max(np.abs(per - vec)))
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
