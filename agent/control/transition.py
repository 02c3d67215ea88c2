"""Whether a formation change may be flown: every drone named, finite offsets, and no two drones
closer than the separation minimum at any instant of the transition.

The leader blends the offsets linearly from the current formation d0 to the target d1
(`FormationSchedule`); in formation drone i sits at p0 + d_i(w), w from 0 to 1, so the gap between
i and j is |Δ0 + w (Δ1 − Δ0)| with Δ = d_i − d_j: its minimum over w in [0, 1] is a point-to-segment
distance, exact, no sampling. The graph is not touched by a formation change; the leader checks it
is still a spanning tree all the same (`GraphPlan.graph`), as drones may have left.

The blend lasts long enough that no slot moves faster than MAX_SLOT_RATE_MPS relative to the leader
(`blend_duration`): the formation law has no feed-forward of the offsets' rate, so a drone lags a
moving slot by about 0.9 s on PX4's plant (docs/decisions/0104), and its error during the blend is
that lag times the slot's rate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

Vec3 = tuple[float, float, float]

MAX_SLOT_RATE_MPS = 0.5
"""During a commanded blend a slot moves at most this fast relative to the leader: with the ~0.9 s lag
of the formation loop on PX4's plant a drone stays within ~0.45 m of its moving slot."""


def blend_duration(current: Mapping[int, Vec3], target: Mapping[int, Vec3], floor_s: float) -> float:
    """The blend's length: at least `floor_s`, and long enough for the slot that moves farthest to do so at
    MAX_SLOT_RATE_MPS."""
    far = max((math.dist(current[i], target[i]) for i in target if i in current), default=0.0)
    return max(floor_s, far / MAX_SLOT_RATE_MPS)


@dataclass(frozen=True, slots=True)
class ClosestPair:
    """The two drones that come closest during the transition, how close, and at which blend w."""

    a: int
    b: int
    distance_m: float
    w: float


def _segment_min(d0: Vec3, d1: Vec3) -> tuple[float, float]:
    """min over w in [0, 1] of |d0 + w (d1 - d0)|, and that w."""
    e = (d1[0] - d0[0], d1[1] - d0[1], d1[2] - d0[2])
    ee = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    w = 0.0 if ee == 0.0 else min(1.0, max(0.0, -(d0[0] * e[0] + d0[1] * e[1] + d0[2] * e[2]) / ee))
    x, y, z = d0[0] + w * e[0], d0[1] + w * e[1], d0[2] + w * e[2]
    return math.sqrt(x * x + y * y + z * z), w


def closest_pair(current: Mapping[int, Vec3], target: Mapping[int, Vec3], ids: Sequence[int]) -> ClosestPair | None:
    """The closest approach of any two of `ids` along the linear blend (None: fewer than two)."""
    best: ClosestPair | None = None
    ids = sorted(ids)
    for k, i in enumerate(ids):
        for j in ids[k + 1:]:
            a0 = tuple(current[i][n] - current[j][n] for n in range(3))
            a1 = tuple(target[i][n] - target[j][n] for n in range(3))
            dist, w = _segment_min(a0, a1)  # type: ignore[arg-type]
            if best is None or dist < best.distance_m:
                best = ClosestPair(i, j, dist, w)
    return best


def change_problems(current: Mapping[int, Vec3], target: Mapping[int, Vec3], swarm: Sequence[int],
                    flying: Sequence[int], min_separation_m: float) -> list[str]:
    """Why the change from `current` to `target` must not be flown (empty: it may).

    `swarm`: every drone id (the offsets table must name exactly these, as agents require);
    `flying`: the drones still in the formation, whose separation counts."""
    problems = []
    if set(target) != set(swarm):
        missing, extra = sorted(set(swarm) - set(target)), sorted(set(target) - set(swarm))
        problems.append(f"offsets must name every drone: missing {missing}, unknown {extra}")
        return problems
    bad = sorted(i for i, d in target.items() if not all(math.isfinite(v) for v in d))
    if bad:
        problems.append(f"non-finite offsets for drones {bad}")
        return problems
    pair = closest_pair(current, target, flying)
    if pair is not None and pair.distance_m < min_separation_m:
        problems.append(f"drones {pair.a} and {pair.b} come {pair.distance_m:.2f} m apart at {100 * pair.w:.0f} % "
                        f"of the transition (minimum {min_separation_m:.2f} m)")
    return problems
