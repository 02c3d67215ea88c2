import numpy as np

from agent.control.errors import NeighbourView, drone_errors, swarm_errors
from agent.control.graph import FormationGraph


def test_swarm_errors_match_hand_worked_values() -> None:
    # Drone 1 hears the leader, drone 2 hears drone 1.
    g = FormationGraph.from_neighbours({1: [], 2: [1]}, sees_leader=[1])
    p = np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    q = np.array([[0.5, 0.0, 0.0], [0.0, 1.0, 0.0]])
    d = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    p0, q0 = np.zeros(3), np.array([1.0, 0.0, 0.0])
    xi_p, xi_q, eps = swarm_errors(p, q, p0, q0, d, g.adjacency, g.leader_links)
    # ξ_p,1 = b1 (p1 - p0 - d1) = [1, 0, 0]; ξ_p,2 = (p2 - d2) - (p1 - d1) = [-1, 1, 0]
    assert np.allclose(xi_p, [[1, 0, 0], [-1, 1, 0]])
    # ξ_q,1 = q1 - q0 = [-0.5, 0, 0]; ξ_q,2 = q2 - q1 = [-0.5, 1, 0]
    assert np.allclose(xi_q, [[-0.5, 0, 0], [-0.5, 1, 0]])
    assert np.allclose(eps, [[1, 0, 0], [0.5, 0, 0]])


def test_per_drone_errors_equal_the_vectorised_ones() -> None:
    rng = np.random.default_rng(7)
    g = FormationGraph.from_neighbours({1: [], 2: [1], 3: [1, 2], 4: [3]}, sees_leader=[1, 3])
    p, q, d = rng.normal(size=(4, 3)), rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    p0, q0 = rng.normal(size=3), rng.normal(size=3)
    xi_p, xi_q, eps = swarm_errors(p, q, p0, q0, d, g.adjacency, g.leader_links)
    for k, i in enumerate(g.ids):
        nb = [NeighbourView(p[g.index(j)], q[g.index(j)], d[g.index(j)]) for j in g.neighbours_of(i)]
        lead = (p0, q0) if g.leader_links[k] else None
        a, b, c, deg = drone_errors(p[k], q[k], d[k], nb, lead)
        assert np.allclose(a, xi_p[k]) and np.allclose(b, xi_q[k]) and np.allclose(c, eps[k])
        assert deg == g.degrees[k]


def test_batch_shapes_broadcast_over_seeds() -> None:
    g = FormationGraph.from_neighbours({1: [], 2: [1]}, sees_leader=[1])
    p = np.zeros((4, 2, 3))
    xi_p, _, _ = swarm_errors(p, p, np.zeros((4, 3)), np.zeros((4, 3)), np.ones((2, 3)), g.adjacency, g.leader_links)
    assert xi_p.shape == (4, 2, 3)
