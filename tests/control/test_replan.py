"""Re-planning when drones leave: the rule, its guarantees (Hypothesis), the replayable event."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.control.graph import GraphError
from agent.control.replan import Departure, GraphBook, GraphPlan, LeaveReason, Reparenting, may_hear, replan
from agent.records.codec import decode, encode

FIELD = GraphPlan.of({1: [], 2: [1], 3: [1], 4: [2, 3], 5: [4]}, sees_leader=[1])
"""Drone 1 hears the leader; 2 and 3 hear only 1 (the field graph's shape); 4 hears both; 5 hears 4."""


def test_followers_of_a_departed_drone_inherit_its_sources() -> None:
    r = replan(FIELD, [1])
    assert r.plan.sources() == {2: (), 3: (), 4: (2, 3), 5: (4,)}
    assert set(r.plan.sees_leader) == {2, 3}  # 1 heard the leader: its followers now do
    assert r.reparented == ((2, (), True), (3, (), True))
    assert r.cut_off == ()
    r.plan.graph()  # a directed spanning tree


def test_chains_of_departed_drones_are_followed_upstream() -> None:
    r = replan(FIELD, [4, 2])
    assert r.plan.sources() == {1: (), 3: (1,), 5: (1, 3)}
    assert r.reparented == ((5, (1, 3), False),)


def test_drones_that_heard_no_departed_drone_keep_their_sources() -> None:
    r = replan(FIELD, [5])
    assert r.plan.sources() == {i: s for i, s in FIELD.sources().items() if i != 5}
    assert r.reparented == ()


def test_a_fallback_replaces_inheritance_when_it_reaches_the_leader() -> None:
    r = replan(FIELD, [2], fallbacks={4: [2, 9, 1]})  # 2 has left, 9 is unknown here: 1 is taken
    assert r.plan.sources()[4] == (1, 3)
    assert r.fallbacks_used == ((4, 1),)


def test_a_fallback_that_only_reaches_the_leader_through_the_drone_is_refused() -> None:
    plan = GraphPlan.of({1: [], 2: [1], 3: [2], 4: [3]}, sees_leader=[1])
    r = replan(plan, [2], fallbacks={3: [4]})  # 4 reaches the leader only through 3
    assert r.fallbacks_used == ()
    assert r.plan.sources()[3] == (1,)


def test_mutual_fallbacks_never_leave_a_drone_without_a_path() -> None:
    plan = GraphPlan.of({1: [], 2: [1], 3: [1], 4: [2], 5: [3]}, sees_leader=[1])
    # 1 leaves: 2 and 3 inherit the leader; fallbacks 2 -> 3 and 3 -> 2 would make 2 and 3 a
    # leaderless cycle if both were taken (each is in the other's reach before the change).
    r = replan(plan, [1], fallbacks={2: [3], 3: [2]})
    assert r.cut_off == ()
    r.plan.graph()
    assert len(r.fallbacks_used) <= 1


def test_unknown_departures_are_refused() -> None:
    with pytest.raises(GraphError, match=r"drones \[7\] are not in the swarm"):
        replan(FIELD, [7])


def test_a_graph_without_a_spanning_tree_reports_the_cut_off_drones() -> None:
    broken = GraphPlan.of({1: [], 2: [1], 3: [4], 4: [3]}, sees_leader=[1])
    assert replan(broken, [2]).cut_off == (3, 4)


def test_the_book_logs_one_replayable_event_per_change() -> None:
    book = GraphBook(FIELD, fallbacks={4: [1]})
    ev = book.leave(12.5, [Departure(2, LeaveReason.SILENT, "no state for 1.0 s"),
                           Departure(2, LeaveReason.FAILSAFE_LAND)])
    assert ev is not None and ev.epoch == 1 and [d.drone_id for d in ev.departed] == [2]
    assert book.leave(13.0, [Departure(2, LeaveReason.SILENT)]) is None  # already gone: no event
    ev2 = book.leave(14.0, [Departure(3, LeaveReason.IMPLAUSIBLE)])
    assert ev2 is not None and ev2.epoch == 2 and ev2.before == ev.after
    for e in book.events:
        line = json.dumps(encode(e))
        back = decode(Reparenting, json.loads(line))
        assert back == e
        again = replan(back.before, [d.drone_id for d in back.departed], book.fallbacks)
        assert again.plan == back.after and again.reparented == back.reparented


def test_the_book_refuses_an_unflyable_starting_graph() -> None:
    with pytest.raises(GraphError):
        GraphBook(GraphPlan.of({1: [2], 2: [1]}, sees_leader=[]))


@st.composite
def flyable(draw: st.DrawFn) -> tuple[GraphPlan, dict[int, list[int]]]:
    """A random graph with a directed spanning tree: a random tree, then random extra edges."""
    n = draw(st.integers(2, 9))
    order = draw(st.permutations(list(range(1, n + 1))))
    src: dict[int, set[int]] = {i: set() for i in order}
    leader = {order[0]}
    for k, i in enumerate(order[1:], start=1):
        parent = draw(st.integers(-1, k - 1))
        if parent < 0:
            leader.add(i)
        else:
            src[i].add(order[parent])
    for i, j in draw(st.lists(st.tuples(st.sampled_from(order), st.sampled_from(order)), max_size=12)):
        if i != j:
            src[i].add(j)
    fallbacks = draw(st.dictionaries(st.sampled_from(order), st.lists(st.sampled_from(order), max_size=3),
                                     max_size=n))
    return GraphPlan.of(src, leader), fallbacks


@settings(max_examples=300, deadline=None)
@given(flyable(), st.data())
def test_every_remaining_drone_keeps_a_path_to_the_leader(case: tuple[GraphPlan, dict[int, list[int]]],
                                                         data: st.DataObject) -> None:
    plan, fallbacks = case
    plan.graph()
    gone = data.draw(st.sets(st.sampled_from(plan.ids), max_size=len(plan.ids) - 1))
    r = replan(plan, gone, fallbacks)
    remaining = [i for i in plan.ids if i not in gone]
    assert list(r.plan.ids) == remaining
    assert r.cut_off == ()
    g = r.plan.graph()  # raises without a spanning tree
    assert set(g.ids) == set(remaining)
    for i, nbrs in r.plan.neighbours:
        assert i not in nbrs and not gone.intersection(nbrs)
        if not gone.intersection(plan.sources()[i]):  # untouched drones keep their sources
            assert nbrs == plan.sources()[i] and (i in r.plan.sees_leader) == (i in plan.sees_leader)
    # Deterministic whatever order the departures and the neighbour lists come in.
    shuffled = GraphPlan.of({i: list(reversed(s)) for i, s in reversed(plan.neighbours)}, plan.sees_leader)
    assert replan(shuffled, sorted(gone, reverse=True), fallbacks) == r


@settings(max_examples=150, deadline=None)
@given(flyable(), st.data())
def test_leaving_one_at_a_time_keeps_every_graph_flyable(case: tuple[GraphPlan, dict[int, list[int]]],
                                                         data: st.DataObject) -> None:
    plan, fallbacks = case
    book = GraphBook(plan, fallbacks)
    order = data.draw(st.permutations(list(plan.ids)))
    for k, i in enumerate(order[:-1]):
        ev = book.leave(float(k), [Departure(i, LeaveReason.SILENT)])
        assert ev is not None and ev.cut_off == () and ev.epoch == k + 1
        ev.after.graph()
    assert book.plan.ids == (order[-1],) and book.plan.sees_leader == (order[-1],)


@settings(max_examples=150, deadline=None)
@given(flyable(), st.data())
def test_a_drone_only_ever_comes_to_hear_its_upstream(case: tuple[GraphPlan, dict[int, list[int]]],
                                                      data: st.DataObject) -> None:
    plan, _ = case
    upstream = {i: set(may_hear(i, plan.graph())) for i in plan.ids}
    book = GraphBook(plan)
    for k, i in enumerate(data.draw(st.permutations(list(plan.ids)))[:-1]):
        book.leave(float(k), [Departure(i, LeaveReason.SILENT)])
        for j, nbrs in book.plan.neighbours:
            assert set(nbrs) <= upstream[j]


def test_a_spare_in_a_departed_drones_place_takes_its_row_and_its_followers() -> None:
    book = GraphBook(FIELD)
    book.leave(1.0, [Departure(2, LeaveReason.SILENT)])
    assert book.plan.sources()[4] == (1, 3)              # 4 inherited 2's source
    ev = book.admit(2.0, 12, replaces=2)
    assert ev.epoch == 2 and ev.replaces == 2
    assert book.plan.sources() == {1: (), 3: (1,), 4: (3, 12), 5: (4,), 12: (1,)}
    assert ev.reparented == ((12, (1,), False), (4, (3, 12), False))   # the spare first, then its followers
    assert book.vacant() == ()
    book.plan.graph()
    with pytest.raises(GraphError, match="no vacant place"):
        book.admit(3.0, 13, replaces=2)                  # that place is taken


def test_a_spare_in_a_slot_of_its_own_needs_a_flyable_row() -> None:
    book = GraphBook(FIELD)
    ev = book.admit(1.0, 6, row=([5], False))
    assert book.plan.sources()[6] == (5,) and ev.replaces is None and ev.reparented == ((6, (5,), False),)
    with pytest.raises(GraphError):
        book.admit(2.0, 7, row=([], False))               # hears nobody: no path from the leader
    with pytest.raises(GraphError, match="already flies"):
        book.admit(2.0, 6, row=([1], False))


def test_replacing_the_drone_next_to_the_leader_restores_the_field_graph() -> None:
    book = GraphBook(FIELD)
    book.leave(1.0, [Departure(1, LeaveReason.FAILSAFE_LAND)])
    book.admit(2.0, 11, replaces=1)
    assert book.plan == GraphPlan.of({11: [], 2: [11], 3: [11], 4: [2, 3], 5: [4]}, sees_leader=[11])


@settings(max_examples=150, deadline=None)
@given(flyable(), st.data())
def test_spares_replacing_departed_drones_give_the_configured_graph_relabelled(
        case: tuple[GraphPlan, dict[int, list[int]]], data: st.DataObject) -> None:
    plan, fallbacks = case
    book = GraphBook(plan, fallbacks)
    gone = data.draw(st.lists(st.sampled_from(plan.ids), min_size=1, max_size=len(plan.ids) - 1, unique=True))
    for k, i in enumerate(gone):
        book.leave(float(k), [Departure(i, LeaveReason.SILENT)])
    spare = {i: 100 + i for i in gone}
    for k, i in enumerate(data.draw(st.permutations(gone))):
        ev = book.admit(10.0 + k, spare[i], replaces=i)
        ev.after.graph()                                  # every intermediate graph flyable
    relabel = {i: spare.get(i, i) for i in plan.ids}
    assert book.plan == GraphPlan.of({relabel[i]: [relabel[j] for j in nbrs] for i, nbrs in plan.neighbours},
                                     [relabel[i] for i in plan.sees_leader])


def test_a_spare_first_flies_to_its_place_then_its_followers_hear_it() -> None:
    book = GraphBook(FIELD)
    book.leave(1.0, [Departure(2, LeaveReason.SILENT)])
    flying_in = book.admit(2.0, 12, replaces=2, followers=False)
    assert not flying_in.followers and flying_in.reparented == ((12, (1,), True),)
    assert book.plan.sources()[4] == (1, 3) and 12 in book.plan.sees_leader
    done = book.hand_over(3.0, 12)
    assert done.followers and done.epoch == 3
    assert book.plan.sources() == {1: (), 3: (1,), 4: (3, 12), 5: (4,), 12: (1,)}
    assert 12 not in book.plan.sees_leader
    assert done.reparented == ((12, (1,), False), (4, (3, 12), False))
