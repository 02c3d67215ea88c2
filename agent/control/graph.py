"""Formation graph: adjacency A, leader links B, Laplacian L, spanning-tree check, formation offsets.

Conventions (the paper's): a_ij = 1 when drone i *receives* from drone j; b_i = 1 when drone i
receives the virtual leader. Information flows j -> i. Drone ids are positive integers; the
leader is the root and has no id among the followers.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class GraphError(ValueError):
    """A formation graph that cannot be flown; the message names the offending drones."""


@dataclass(frozen=True)
class FormationGraph:
    """The communication topology of n followers and one virtual leader."""

    ids: tuple[int, ...]
    adjacency: FloatArray
    """A (n, n): adjacency[i, j] = a_ij, weight of what drone ids[i] hears from ids[j]."""
    leader_links: FloatArray
    """b (n,): b_i > 0 when drone ids[i] hears the leader (the diagonal of B)."""

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def from_neighbours(cls, neighbours: Mapping[int, Iterable[int]], sees_leader: Iterable[int]) -> FormationGraph:
        """Build from each drone's neighbour list (whom it hears) and the drones that hear the leader.

        Raises GraphError for ids that are not positive integers, self loops and unknown neighbours,
        and for any drone that has no directed path from the leader.
        """
        ids = tuple(neighbours.keys())
        for i in ids:
            if isinstance(i, bool) or not isinstance(i, int | np.integer) or i <= 0:
                raise GraphError(f"drone id {i!r} is not a positive integer")
        index = {d: k for k, d in enumerate(ids)}
        n = len(ids)
        A = np.zeros((n, n))
        for i, nbrs in neighbours.items():
            for j in nbrs:
                if j == i:
                    raise GraphError(f"drone {i} lists itself as a neighbour (self loop)")
                if j not in index:
                    raise GraphError(f"drone {i} lists neighbour {j}, which is not in the swarm")
                A[index[i], index[j]] = 1.0
        leader = set(sees_leader)
        unknown = sorted(leader - set(ids))
        if unknown:
            raise GraphError(f"drones {unknown} are said to see the leader but are not in the swarm")
        b = np.array([1.0 if d in leader else 0.0 for d in ids])
        graph = cls(ids=ids, adjacency=A, leader_links=b)
        graph.validate()
        return graph

    @staticmethod
    def check_unique(ids: Sequence[int]) -> None:
        seen: set[int] = set()
        dup = sorted({i for i in ids if i in seen or seen.add(i)})  # type: ignore[func-returns-value]
        if dup:
            raise GraphError(f"duplicate drone ids: {dup}")

    # -- derived quantities -------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.ids)

    def index(self, drone_id: int) -> int:
        try:
            return self.ids.index(drone_id)
        except ValueError:
            raise GraphError(f"drone {drone_id} is not in the swarm {list(self.ids)}") from None

    @property
    def laplacian(self) -> FloatArray:
        """L with l_ii = sum_j a_ij and l_ij = -a_ij."""
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    @property
    def degrees(self) -> FloatArray:
        """l̄_i = l_ii + b_i: how many sources (neighbours and leader) drone i listens to."""
        deg: FloatArray = self.adjacency.sum(axis=1) + self.leader_links
        return deg

    def neighbours_of(self, drone_id: int) -> tuple[int, ...]:
        row = self.adjacency[self.index(drone_id)]
        return tuple(d for d, a in zip(self.ids, row, strict=True) if a > 0)

    def reachable_from_leader(self, alive: Iterable[int] | None = None) -> set[int]:
        """Drones with a directed path from the leader, using only `alive` drones (all if None)."""
        alive_set = set(self.ids) if alive is None else set(alive)
        reached = {d for d, b in zip(self.ids, self.leader_links, strict=True) if b > 0 and d in alive_set}
        frontier = list(reached)
        while frontier:
            j = frontier.pop()
            col = self.adjacency[:, self.index(j)]
            for i, a in zip(self.ids, col, strict=True):
                if a > 0 and i in alive_set and i not in reached:
                    reached.add(i)
                    frontier.append(i)
        return reached

    def validate(self) -> None:
        """Directed spanning tree rooted at the leader, else GraphError naming the unreachable drones."""
        self.check_unique(self.ids)
        if np.any(np.diag(self.adjacency) != 0):
            bad = [d for d, a in zip(self.ids, np.diag(self.adjacency), strict=True) if a != 0]
            raise GraphError(f"self loops at drones {bad}")
        if self.n == 0:
            raise GraphError("the swarm has no drones")
        unreachable = sorted(set(self.ids) - self.reachable_from_leader())
        if unreachable:
            raise GraphError(
                f"no directed spanning tree rooted at the leader: drones {unreachable} cannot be reached "
                "from the leader (give one of them sees_leader: true or a neighbour that is reached)"
            )

    def without(self, lost: Iterable[int]) -> FormationGraph:
        """The graph with the edges from `lost` drones removed (their rows stay, unheard)."""
        lost_idx = [self.index(d) for d in lost]
        A = self.adjacency.copy()
        A[:, lost_idx] = 0.0
        return FormationGraph(ids=self.ids, adjacency=A, leader_links=self.leader_links.copy())


@dataclass(frozen=True)
class FormationChange:
    t_s: float
    scale: float | None = None
    offsets: FloatArray | None = None
    """Replacement offsets (n, 3) in graph order; None keeps the base offsets (times scale)."""


@dataclass(frozen=True)
class FormationSchedule:
    """Desired offsets d_i(t): static base offsets with time-varying changes.

    Each change takes effect at t_s and, if transition_s > 0, blends linearly from the previous
    offsets over transition_s seconds (a step otherwise, the paper's contraction/expansion).
    """

    base: FloatArray
    changes: tuple[FormationChange, ...] = ()
    transition_s: float = 0.0

    def __post_init__(self) -> None:
        times = [c.t_s for c in self.changes]
        if times != sorted(times):
            raise ValueError("formation changes must be in time order")

    def _target(self, change: FormationChange) -> FloatArray:
        base = self.base if change.offsets is None else np.asarray(change.offsets, float)
        return base * (1.0 if change.scale is None else change.scale)

    def offsets(self, t: float) -> FloatArray:
        current = self.base
        for change in self.changes:
            if t < change.t_s:
                break
            target = self._target(change)
            if self.transition_s > 0 and t < change.t_s + self.transition_s:
                w = (t - change.t_s) / self.transition_s
                return current + w * (target - current)
            current = target
        return current
