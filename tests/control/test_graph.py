import numpy as np
import pytest

from agent.control.graph import FormationChange, FormationGraph, FormationSchedule, GraphError


def chain() -> FormationGraph:
    return FormationGraph.from_neighbours({1: [], 2: [1], 3: [1], 4: [2, 3]}, sees_leader=[1])


def test_laplacian_and_degrees_follow_the_paper() -> None:
    g = chain()
    A = np.array([[0, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0], [0, 1, 1, 0]], float)
    assert np.array_equal(g.adjacency, A)
    assert np.array_equal(g.leader_links, [1, 0, 0, 0])
    assert np.array_equal(g.laplacian, np.diag(A.sum(1)) - A)
    assert np.array_equal(g.degrees, [1, 1, 1, 2])
    # L + B is nonsingular exactly when a spanning tree exists (the paper's Theorem 1 condition).
    assert abs(np.linalg.det(g.laplacian + np.diag(g.leader_links))) > 0


def test_no_spanning_tree_names_the_unreachable_drones() -> None:
    with pytest.raises(GraphError, match=r"drones \[3, 4\] cannot be reached"):
        FormationGraph.from_neighbours({1: [], 2: [1], 3: [4], 4: [3]}, sees_leader=[1])


def test_no_leader_at_all() -> None:
    with pytest.raises(GraphError, match="no directed spanning tree"):
        FormationGraph.from_neighbours({1: [2], 2: [1]}, sees_leader=[])


def test_self_loop_unknown_and_bad_ids() -> None:
    with pytest.raises(GraphError, match="self loop"):
        FormationGraph.from_neighbours({1: [1]}, sees_leader=[1])
    with pytest.raises(GraphError, match="neighbour 9, which is not in the swarm"):
        FormationGraph.from_neighbours({1: [], 2: [9]}, sees_leader=[1])
    with pytest.raises(GraphError, match="not a positive integer"):
        FormationGraph.from_neighbours({0: []}, sees_leader=[0])
    with pytest.raises(GraphError, match="see the leader but are not in the swarm"):
        FormationGraph.from_neighbours({1: []}, sees_leader=[1, 5])


def test_duplicate_ids_are_rejected() -> None:
    with pytest.raises(GraphError, match=r"duplicate drone ids: \[2\]"):
        FormationGraph.check_unique([1, 2, 2])


def test_reachability_without_a_lost_drone() -> None:
    g = chain()
    assert g.reachable_from_leader(alive=[1, 3, 4]) == {1, 3, 4}
    assert g.reachable_from_leader(alive=[2, 3, 4]) == set()
    assert g.neighbours_of(4) == (2, 3)
    assert np.array_equal(g.without([2]).adjacency[3], [0, 0, 1, 0])


def test_formation_schedule_steps_and_blends() -> None:
    base = np.array([[0.0, -2.0, 0.0], [2.0, 0.0, 0.0]])
    step = FormationSchedule(base, (FormationChange(20.0, scale=0.5), FormationChange(45.0, scale=1.0)))
    assert np.allclose(step.offsets(19.99), base)
    assert np.allclose(step.offsets(20.0), base * 0.5)
    assert np.allclose(step.offsets(50.0), base)
    blend = FormationSchedule(base, (FormationChange(10.0, scale=0.5),), transition_s=2.0)
    assert np.allclose(blend.offsets(11.0), base * 0.75)
    custom = FormationSchedule(base, (FormationChange(1.0, offsets=np.ones((2, 3))),))
    assert np.allclose(custom.offsets(2.0), 1.0)
