"""The formation-change check: exact closest approach along the linear transition."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.control.transition import change_problems, closest_pair

V = {1: (0.0, -2.0, 0.0), 2: (-1.2, -4.0, 0.0), 3: (1.2, -4.0, 0.0)}


def test_a_scale_change_keeps_its_closest_pair_at_an_end() -> None:
    big = {i: (2 * n, 2 * e, 2 * d) for i, (n, e, d) in V.items()}
    pair = closest_pair(V, big, [1, 2, 3])
    assert pair is not None and (pair.a, pair.b) == (1, 2) and pair.w == 0.0
    assert pair.distance_m == pytest.approx(math.dist(V[1], V[2]))
    assert change_problems(V, big, [1, 2, 3], [1, 2, 3], 1.0) == []


def test_two_drones_swapping_sides_cross_mid_way_and_are_refused() -> None:
    swap = dict(V)
    swap[2], swap[3] = V[3], V[2]
    pair = closest_pair(V, swap, [1, 2, 3])
    assert pair is not None and (pair.a, pair.b) == (2, 3) and pair.distance_m == 0.0 and pair.w == 0.5
    assert change_problems(V, swap, [1, 2, 3], [1, 2, 3], 1.0) == [
        "drones 2 and 3 come 0.00 m apart at 50 % of the transition (minimum 1.00 m)"]
    # A drone that has left does not count for separation.
    assert change_problems(V, swap, [1, 2, 3], [1, 2], 1.0) == []


def test_the_table_must_name_every_drone_with_finite_offsets() -> None:
    assert "missing [3], unknown [9]" in change_problems(V, {1: V[1], 2: V[2], 9: V[3]}, [1, 2, 3], [1, 2, 3], 1.0)[0]
    assert "non-finite" in change_problems(V, {**V, 2: (math.nan, 0.0, 0.0)}, [1, 2, 3], [1, 2, 3], 1.0)[0]


coord = st.floats(-20, 20, allow_nan=False)
vec = st.tuples(coord, coord, coord)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.integers(1, 6), st.tuples(vec, vec), min_size=2, max_size=6))
def test_no_sampled_instant_is_closer_than_the_exact_minimum(table: dict[int, tuple[tuple, tuple]]) -> None:
    cur = {i: a for i, (a, _) in table.items()}
    tgt = {i: b for i, (_, b) in table.items()}
    pair = closest_pair(cur, tgt, list(table))
    assert pair is not None
    for k in range(101):
        w = k / 100
        pts = {i: tuple(cur[i][n] + w * (tgt[i][n] - cur[i][n]) for n in range(3)) for i in table}
        for i in table:
            for j in table:
                if i < j:
                    assert math.dist(pts[i], pts[j]) >= pair.distance_m - 1e-9
