"""Re-planning the formation graph when drones leave: who hears whom afterwards, and why.

A drone leaves when it lands on a failsafe, is landed by the operator, falls silent, or is
excluded as implausible. Its followers must not be left listening to nobody: `replan` gives every
remaining drone a directed path from the leader again, by a rule that depends on the graph alone
(no positions, no clocks), so the leader, a replay and a test all get the same graph from the same
event.

The rule, for each remaining drone i that heard a departed drone j:

1. **Inherit**: i hears j's own sources instead of j (the drones j heard; where one of them left
   too, that drone's sources, and so on); if any departed drone on that chain heard the leader, i
   hears the leader. i's other sources stay. Inheriting keeps every path from the leader that ran
   through j, shortened by j, so a graph that had a spanning tree still has one.
2. **Fallbacks**: when the swarm file gives i a preference list (`fallbacks`), i hears the first
   fallback that is still in the swarm and reaches the leader without going through i, in place of
   what it would inherit. Fallbacks are applied in ascending drone id; one that would leave a
   drone without a path (two fallbacks pointing at each other) is dropped again, highest id first,
   until the graph is valid.

Drones that did not hear a departed drone keep their sources unchanged.

A spare joins (`GraphBook.admit`) either **in a departed drone's place**: it takes that drone's row of
the graph the swarm flew before anyone left (its sources, whether it hears the leader) and every drone
that heard the departed drone hears the spare again, as if the departed drone were back under the
spare's id; or **in a slot of its own**, with its row from the swarm file. Either way the graph is
re-derived from that pre-departure graph (with the spare in it) and the drones still gone, by the
same rule, so it depends on the events alone. The result is validated
(`FormationGraph.validate` over the remaining drones) before anyone uses it; drones still without a
path (the graph had none before either) are listed as `cut_off`: they hold, then land, as a drone
with no path to the leader always does (agent/runtime/failsafe.py).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from agent.control.graph import FormationGraph, GraphError


class LeaveReason(enum.Enum):
    """Why a drone left the formation (written by name in the event)."""

    FAILSAFE_LAND = "failsafe land"
    OPERATOR_LAND = "operator land"
    SILENT = "silent"
    IMPLAUSIBLE = "excluded as implausible"
    TAKEN_OVER = "taken over by its pilot or PX4"
    REPLACED = "replaced"


@dataclass(frozen=True, slots=True)
class GraphPlan:
    """Each drone's sources: whom it hears (sorted ids) and whether it hears the leader."""

    neighbours: tuple[tuple[int, tuple[int, ...]], ...]
    """(drone id, sorted neighbour ids), by ascending drone id."""
    sees_leader: tuple[int, ...]
    """Sorted ids of the drones that hear the leader."""

    @classmethod
    def of(cls, neighbours: Mapping[int, Iterable[int]], sees_leader: Iterable[int]) -> GraphPlan:
        return cls(tuple((i, tuple(sorted(set(neighbours[i])))) for i in sorted(neighbours)),
                   tuple(sorted(set(sees_leader))))

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(i for i, _ in self.neighbours)

    def sources(self) -> dict[int, tuple[int, ...]]:
        return dict(self.neighbours)

    def graph(self) -> FormationGraph:
        """The formation graph; GraphError if it has no directed spanning tree from the leader."""
        return FormationGraph.from_neighbours(self.sources(), self.sees_leader)

    def reachable(self, without: Iterable[int] = ()) -> set[int]:
        """Drones with a directed path from the leader that avoids the drones `without`."""
        avoid = set(without)
        src = self.sources()
        reached = {i for i in self.sees_leader if i not in avoid}
        changed = True
        while changed:
            changed = False
            for i, nbrs in src.items():
                if i not in reached and i not in avoid and any(j in reached for j in nbrs):
                    reached.add(i)
                    changed = True
        return reached


@dataclass(frozen=True, slots=True)
class Departure:
    """One drone leaving, why, and what was seen (e.g. how long it was silent)."""

    drone_id: int
    reason: LeaveReason
    detail: str = ""


@dataclass(frozen=True, slots=True)
class Reparenting:
    """One re-planning event: what left, the graph before and after, who changed sources.

    Replayable: `replan(before, [d.drone_id for d in departed], fallbacks)` gives `after` again."""

    epoch: int
    """The graph's generation after this event (the first graph is epoch 0)."""
    t: float
    departed: tuple[Departure, ...]
    before: GraphPlan
    after: GraphPlan
    reparented: tuple[tuple[int, tuple[int, ...], bool], ...]
    """(drone id, its new neighbours, hears the leader) for every drone whose sources changed."""
    fallbacks_used: tuple[tuple[int, int], ...]
    """(drone id, the fallback it took)."""
    cut_off: tuple[int, ...]
    """Remaining drones with no path from the leader even after re-planning."""


@dataclass(frozen=True, slots=True)
class Admission:
    """A spare joining: in whose place (None: a slot of its own), the graph before and after.

    Replayable like Reparenting: `GraphBook.admit` on the same book gives `after` again."""

    epoch: int
    t: float
    drone_id: int
    replaces: int | None
    before: GraphPlan
    after: GraphPlan
    reparented: tuple[tuple[int, tuple[int, ...], bool], ...]
    """(drone id, its new neighbours, hears the leader) for every drone whose sources changed (the spare
    first among them)."""
    followers: bool = True
    """False: the spare only flies to its place (hearing the leader too); nobody hears it yet. True: the
    graph with the spare in its place (`GraphBook.hand_over`, or an admission with followers)."""


@dataclass(frozen=True, slots=True)
class Replanned:
    """`replan`'s answer: the new plan and what changed."""

    plan: GraphPlan
    reparented: tuple[tuple[int, tuple[int, ...], bool], ...]
    fallbacks_used: tuple[tuple[int, int], ...]
    cut_off: tuple[int, ...]


def _inherited(j: int, src: Mapping[int, tuple[int, ...]], leader: set[int], gone: set[int],
               seen: set[int]) -> tuple[set[int], bool]:
    """The remaining drones departed drone j stood for, and whether the leader is among them."""
    out: set[int] = set()
    hears_leader = j in leader
    seen.add(j)
    for k in src.get(j, ()):
        if k not in gone:
            out.add(k)
        elif k not in seen:
            more, lead = _inherited(k, src, leader, gone, seen)
            out |= more
            hears_leader = hears_leader or lead
    return out, hears_leader


def replan(plan: GraphPlan, departed: Iterable[int],
           fallbacks: Mapping[int, Sequence[int]] | None = None) -> Replanned:
    """The graph after `departed` drones leave `plan` (module docstring: the rule)."""
    gone = set(departed)
    unknown = sorted(gone - set(plan.ids))
    if unknown:
        raise GraphError(f"drones {unknown} are not in the swarm {list(plan.ids)}")
    src, leader = plan.sources(), set(plan.sees_leader)
    remaining = [i for i in plan.ids if i not in gone]
    inherited: dict[int, tuple[set[int], bool]] = {}
    for i in remaining:
        if not gone.intersection(src[i]):
            continue
        nbrs, lead = {j for j in src[i] if j not in gone}, i in leader
        for j in sorted(gone.intersection(src[i])):
            more, via_leader = _inherited(j, src, leader, gone, set())
            nbrs |= more
            lead = lead or via_leader
        nbrs.discard(i)
        inherited[i] = (nbrs, lead)

    def build(choice: Mapping[int, tuple[set[int], bool]]) -> GraphPlan:
        n = {i: choice[i][0] if i in choice else set(src[i]) for i in remaining}
        s = {i for i in remaining if (choice[i][1] if i in choice else i in leader)}
        return GraphPlan.of(n, s)

    base = build(inherited)
    used: dict[int, int] = {}
    for i in sorted(inherited):
        reach = base.reachable(without=[i])
        for f in (fallbacks or {}).get(i, ()):
            if f != i and f not in gone and f in reach:
                used[i] = f
                break
    while True:
        choice = dict(inherited)
        for i, f in used.items():
            choice[i] = ({j for j in src[i] if j not in gone} | {f}, i in leader)
        out = build(choice)
        if set(out.reachable()) >= set(base.reachable()) or not used:
            break
        del used[max(used)]
    before = {i: (src[i], i in leader) for i in remaining}
    after = out.sources()
    changed = tuple((i, after[i], i in out.sees_leader) for i in remaining
                    if (after[i], i in out.sees_leader) != before[i])
    cut = tuple(sorted(set(remaining) - out.reachable()))
    return Replanned(out, changed, tuple(sorted(used.items())), cut)


class GraphBook:
    """The leader's current graph and its history of re-planning events (pure: the clock is passed in)."""

    def __init__(self, plan: GraphPlan, fallbacks: Mapping[int, Sequence[int]] | None = None) -> None:
        plan.graph()  # the configured graph must be flyable to begin with
        self.plan = plan
        self.fallbacks = {i: tuple(f) for i, f in (fallbacks or {}).items()}
        self.epoch = 0
        self.departed: dict[int, Departure] = {}
        self.events: list[Reparenting | Admission] = []
        self.base = plan
        """The graph before anyone left, with every admitted spare in it (its own slot or the one it took)."""
        self.replaced: dict[int, int] = {}
        """departed drone -> the spare that took its place."""

    def leave(self, t: float, departures: Iterable[Departure]) -> Reparenting | None:
        """Drones leave; the new graph and the event, or None if none of them was still in the graph."""
        new = tuple(sorted((d for d in departures if d.drone_id in self.plan.ids and d.drone_id not in self.departed),
                           key=lambda d: d.drone_id))
        new = tuple({d.drone_id: d for d in new}.values())
        if not new:
            return None
        if len(new) == len(self.plan.ids):
            # Nobody is left to fly a formation: nothing to re-plan (every drone lands on its own).
            return None
        r = replan(self.plan, [d.drone_id for d in new], self.fallbacks)
        flown = [i for i in r.plan.ids if i not in r.cut_off]
        # Validated before anyone flies it: the drones that keep a path form a spanning tree.
        GraphPlan.of({i: [j for j in dict(r.plan.neighbours)[i] if j in flown] for i in flown},
                     [i for i in r.plan.sees_leader if i in flown]).graph()
        self.epoch += 1
        event = Reparenting(self.epoch, t, new, self.plan, r.plan, r.reparented, r.fallbacks_used, r.cut_off)
        for d in new:
            self.departed[d.drone_id] = d
        self.plan = r.plan
        self.events.append(event)
        return event


    def vacant(self) -> tuple[int, ...]:
        """Departed drones whose place no spare has taken yet."""
        return tuple(sorted(i for i in self.departed if i not in self.replaced))

    def admit(self, t: float, spare: int, replaces: int | None = None,
              row: tuple[Iterable[int], bool] | None = None, followers: bool = True) -> Admission:
        """Spare `spare` joins in the place of departed drone `replaces`, or (`row`: its sources and whether
        it hears the leader, from the swarm file) in a slot of its own. GraphError if it cannot.

        `followers=False`: the spare flies its place's row and hears the leader as well (it starts far
        from its slot, where its neighbours' states would be implausible references), nobody else
        changes; `hand_over` later gives the whole graph with the spare in its place."""
        if spare in self.plan.ids or spare in self.departed or spare in self.base.ids:
            raise GraphError(f"drone {spare} already flies or flew in this swarm")
        src, lead = self.base.sources(), set(self.base.sees_leader)
        if replaces is not None:
            if replaces not in self.vacant():
                raise GraphError(f"drone {replaces} has no vacant place (departed: {list(self.vacant())})")
            relabel = {replaces: spare}
            src = {relabel.get(i, i): tuple(relabel.get(j, j) for j in nbrs) for i, nbrs in src.items()}
            lead = {relabel.get(i, i) for i in lead}
        else:
            if row is None:
                raise GraphError(f"drone {spare}: a slot of its own needs its row (neighbours, sees_leader)")
            nbrs, hears = row
            src[spare] = tuple(nbrs)
            if hears:
                lead.add(spare)
        base = GraphPlan.of(src, lead)
        base.graph()  # with every drone back, the swarm file's graph (and the spare's row) must be flyable
        fallbacks = {i: tuple(spare if f == replaces else f for f in fs) for i, fs in self.fallbacks.items()}
        gone = [i for i in self.departed if i not in self.replaced and i != replaces]
        full = self._derived(base, gone, fallbacks, spare)
        if followers:
            plan = full
        else:
            now = self.plan.sources()
            now[spare] = full.sources()[spare]
            plan = GraphPlan.of(now, [*self.plan.sees_leader, spare])
            plan.graph()
        event = self._record(t, spare, replaces, plan, followers)
        if replaces is not None:
            self.replaced[replaces] = spare
        self.base, self.fallbacks = base, fallbacks
        return event

    def hand_over(self, t: float, spare: int) -> Admission:
        """The spare is in its place: the graph with it there (its place's row; the drones that heard the
        departed drone hear it), re-derived from the pre-departure graph and the drones still gone."""
        if spare not in self.plan.ids or spare not in self.base.ids:
            raise GraphError(f"drone {spare} was not admitted")
        gone = [i for i in self.departed if i not in self.replaced]
        replaces = next((j for j, s in self.replaced.items() if s == spare), None)
        return self._record(t, spare, replaces, self._derived(self.base, gone, self.fallbacks, spare), True)

    @staticmethod
    def _derived(base: GraphPlan, gone: Iterable[int], fallbacks: Mapping[int, Sequence[int]], spare: int) -> GraphPlan:
        r = replan(base, gone, fallbacks)
        flown = [i for i in r.plan.ids if i not in r.cut_off]
        if spare not in flown:
            raise GraphError(f"drone {spare} would have no path from the leader")
        GraphPlan.of({i: [j for j in dict(r.plan.neighbours)[i] if j in flown] for i in flown},
                     [i for i in r.plan.sees_leader if i in flown]).graph()
        return r.plan

    def _record(self, t: float, spare: int, replaces: int | None, plan: GraphPlan, followers: bool) -> Admission:
        before, after = self.plan.sources(), plan.sources()
        was_lead, lead = set(self.plan.sees_leader), set(plan.sees_leader)
        changed = tuple((i, after[i], i in lead) for i in plan.ids
                        if i not in before or (after[i], i in lead) != (before[i], i in was_lead))
        changed = tuple(sorted(changed, key=lambda c: (c[0] != spare, c[0])))
        self.epoch += 1
        event = Admission(self.epoch, t, spare, replaces, self.plan, plan, changed, followers)
        self.plan = plan
        self.events.append(event)
        return event


def may_hear(drone_id: int, graph: FormationGraph) -> tuple[int, ...]:
    """Every drone `drone_id` may come to hear under the rule: its upstream (every drone with a
    directed path to it), since re-planning only ever hands a drone sources from there."""
    up: set[int] = set()
    frontier = [drone_id]
    while frontier:
        for j in graph.neighbours_of(frontier.pop()):
            if j not in up and j != drone_id:
                up.add(j)
                frontier.append(j)
    return tuple(sorted(up))


def full_rate_sources(drone_id: int, graph: FormationGraph, spares: Iterable[int] = (),
                      spare: bool = False) -> tuple[int, ...]:
    """Every drone `drone_id` may come to hear, so its agent hears them at full rate: its upstream
    (`may_hear`) and every spare (a spare may take any place); a spare itself may take any drone's
    place, so it may come to hear any drone."""
    if spare:
        return tuple(i for i in graph.ids if i != drone_id)
    return tuple(sorted(set(may_hear(drone_id, graph)) | (set(spares) - {drone_id})))
