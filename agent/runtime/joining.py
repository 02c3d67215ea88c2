"""Spares replacing departed drones, as the leader runs it. Pure: the clock and every input passed in.

A spare (`spare: true` in the swarm file) waits on the ground, its agent up, deaf to the swarm's
TAKEOFF and START. While the swarm flies (START) and a drone's place is vacant (it left: landed,
silent, excluded), the lowest-id spare that is admissible takes it:

1. **Admissible**: heard on its own state key (on a TLS swarm the ACL has already proven the sender's
   certificate is `drone-<spare>`), its build the leader's own (its diagnostics' version), and READY
   (its agent's preflight and health checks passed: READY is the phase they lead to).
2. **Takeoff**: a TAKEOFF for it alone, re-sent as a level, until it reports HOVER above its home.
3. **Admission**: the graph gives it the vacant place's row and the leader besides (agent/control/
   replan.py `GraphBook.admit(followers=False)`), the FORMATION table the place's offset, and a
   START for it alone: it flies from its takeoff point to the slot on the formation law, its
   separation guard against every drone on the way.
4. **Hand-over**: once its reported position is within `joined_m` of its slot, the graph with it in
   the place (`GraphBook.hand_over`): the drones that heard the departed drone hear the spare.

A spare that falls silent or lands while joining is dropped from the join (the place stays vacant
for the next spare).
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from agent.control.graph import GraphError
from agent.control.replan import Admission
from agent.runtime.membership import Membership
from agent.runtime.types import CommandKind, Phase

log = logging.getLogger("ddsmc.leader")

JOINED_M = 0.3
"""A joining spare this close to its slot is handed its place's followers (they take its error as their
reference: handed over at 1 m, the followers of a chaos run swung out by 0.48 m)."""
GIVE_UP_S = 90.0
"""A spare that has not reached its slot this long after its TAKEOFF is dropped from the join."""


class Stage(enum.Enum):
    WAITING = "waiting"
    TAKING_OFF = "taking off"
    FLYING_IN = "flying in"
    JOINED = "joined"
    DROPPED = "dropped"


@dataclass(frozen=True)
class Order:
    """A mode level for one drone (CommandMsg with target = drone)."""

    drone_id: int
    kind: CommandKind


class Joining:
    def __init__(self, spares: Sequence[int], *, joined_m: float = JOINED_M, give_up_s: float = GIVE_UP_S) -> None:
        self.stage = {s: Stage.WAITING for s in sorted(spares)}
        self.place: dict[int, int] = {}
        """spare -> the departed drone whose place (slot, graph row) it takes."""
        self.joined_m, self.give_up_s = joined_m, give_up_s
        self._since: dict[int, float] = {}

    @property
    def joining(self) -> tuple[int, ...]:
        """Spares airborne for the swarm: taking off, flying in, or in their place."""
        return tuple(s for s, st in self.stage.items() if st in (Stage.TAKING_OFF, Stage.FLYING_IN, Stage.JOINED))

    def slot_of(self, drone_id: int) -> int:
        """Whose slot (formation offset) `drone_id` flies: the departed drone's for an admitted spare."""
        return self.place.get(drone_id, drone_id)

    def why_not(self, spare: int, phases: Mapping[int, Phase], versions: Mapping[int, str],
                own_version: str | None) -> str | None:
        """Why `spare` cannot be admitted now (None: it can)."""
        phase = phases.get(spare)
        if phase is None:
            return "not heard"
        if own_version is not None and versions.get(spare) != own_version:
            return f"runs {versions.get(spare) or 'an unknown build'}, the leader {own_version}"
        if phase is not Phase.READY:
            return f"{phase.name}, not READY"
        return None

    def step(self, now: float, mode: CommandKind | None, membership: Membership, phases: Mapping[int, Phase],
             versions: Mapping[int, str], own_version: str | None,
             off_slot_m: Callable[[int], float | None]) -> tuple[list[Order], list[Admission]]:
        """This tick's orders (levels for single spares) and graph events. `off_slot_m(spare)`: how far
        its reported position is from its slot (None: not known)."""
        orders: list[Order] = []
        events: list[Admission] = []
        book = membership.book
        for s, st in self.stage.items():
            phase = phases.get(s)
            if st in (Stage.TAKING_OFF, Stage.FLYING_IN) and phase in (Phase.LANDING, Phase.LANDED, Phase.ABORTED):
                log.warning("spare %d: %s while joining: dropped (place of %s vacant again)", s, phase.name,
                            self.place.get(s))
                self.stage[s] = Stage.DROPPED
                continue
            if st is Stage.TAKING_OFF:
                if phase is Phase.HOVER:
                    ev = self._admit(now, s, membership)
                    if ev is not None:
                        events.append(ev)
                        orders.append(Order(s, CommandKind.START))
                elif now - self._since[s] > self.give_up_s:
                    self.stage[s] = Stage.DROPPED
                    log.warning("spare %d: not up after %.0f s: dropped", s, self.give_up_s)
                else:
                    orders.append(Order(s, CommandKind.TAKEOFF))
            elif st is Stage.FLYING_IN:
                off = off_slot_m(s)
                if off is not None and off <= self.joined_m:
                    ev = book.hand_over(now, s)
                    self.stage[s] = Stage.JOINED
                    log.warning("spare %d: in the place of %s (%.2f m from its slot): graph epoch %d, re-parented %s",
                                s, self.place.get(s), off, ev.epoch, {i: list(n) for i, n, _ in ev.reparented})
                    events.append(ev)
                elif phase is not Phase.FORMATION:
                    orders.append(Order(s, CommandKind.START))
        if mode is CommandKind.START:
            self._take_vacancy(now, membership, phases, versions, own_version, orders)
        return orders, events

    def _take_vacancy(self, now: float, membership: Membership, phases: Mapping[int, Phase],
                      versions: Mapping[int, str], own_version: str | None, orders: list[Order]) -> None:
        taken = set(self.place.values())
        vacant = [j for j in membership.book.vacant() if j not in taken]
        if not vacant:
            return
        for s, st in self.stage.items():
            if st is not Stage.WAITING:
                continue
            why = self.why_not(s, phases, versions, own_version)
            if why is not None:
                continue
            j = vacant[0]
            self.place[s], self.stage[s], self._since[s] = j, Stage.TAKING_OFF, now
            log.warning("spare %d: admissible (its own key, build %s, READY): takes off for the place of %d",
                        s, versions.get(s, "unchecked"), j)
            orders.append(Order(s, CommandKind.TAKEOFF))
            return

    def _admit(self, now: float, s: int, membership: Membership) -> Admission | None:
        try:
            ev = membership.book.admit(now, s, replaces=self.place[s], followers=False)
        except GraphError as exc:
            self.stage[s] = Stage.DROPPED
            log.error("spare %d: cannot take the place of %d: %s (it is sent LAND)", s, self.place[s], exc)
            return None
        self.stage[s] = Stage.FLYING_IN
        log.warning("spare %d: admitted in the place of %d: graph epoch %d (it hears %s and the leader)", s,
                    self.place[s], ev.epoch, list(ev.reparented[0][1]))
        return ev
