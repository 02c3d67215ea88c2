"""Who flies the formation, as the leader sees it, and the graph it broadcasts when that changes.

The leader hears every drone's state. While the swarm flies (mode START or HOLD), a drone that has
been up (HOVER or later) leaves the formation when it

* reports LANDING, LANDED or ABORTED on its own (a failsafe landing, or landed by its operator),
* reports PILOT or AUTOPILOT (its pilot or PX4 flies it: an obstacle, never a reference again until
  an operator's command, so its followers must hear someone else),
* falls silent: no state for `silent_s` while another drone was heard without a break over that
  time (its agent died, its link is gone). Judged on receive times, not the leader's clock: a
  stalled leader loop, or a leader cut off from everyone and back, takes nobody out, or
* is excluded by a caller (`exclude`: the operator, or a plausibility check that no longer trusts it).

Departures go to the `GraphBook` (agent/control/replan.py): the graph is re-planned, validated and
becomes a new epoch, logged as one `Reparenting` event. From the first change on, `due` says when to
(re-)send the graph (on change, then every `repeat_s`, like the mode level), and `message` builds it.
A departed drone stays departed for this flight (a spare joins under its own id).

Pure: the receive times and `now` are passed in.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from agent.control.replan import Departure, GraphBook, GraphPlan, LeaveReason, Reparenting
from agent.runtime.types import CommandKind, GraphMsg, Phase, StateMsg

FLYING_MODES = frozenset({CommandKind.START, CommandKind.HOLD})
BEEN_UP = frozenset({Phase.HOVER, Phase.FORMATION, Phase.FAILSAFE_HOLD, Phase.HOLD})
DOWN = frozenset({Phase.LANDING, Phase.LANDED, Phase.ABORTED})
TAKEN_OVER = frozenset({Phase.PILOT, Phase.AUTOPILOT})
SILENT_S = 0.4
"""Below a follower's neighbour timeout (0.5 s): its new sources arrive before it would find the old
one stale and, with no other path, hold."""
GRAPH_REPEAT_S = 1.0


class Membership:
    def __init__(self, neighbours: Mapping[int, Iterable[int]], sees_leader: Iterable[int], *,
                 fallbacks: Mapping[int, Sequence[int]] | None = None, silent_s: float = SILENT_S,
                 repeat_s: float = GRAPH_REPEAT_S) -> None:
        self.book = GraphBook(GraphPlan.of(neighbours, sees_leader), fallbacks)
        self.silent_s = silent_s
        self.repeat_s = repeat_s
        self.heard: dict[int, float] = {}
        self.since: dict[int, float] = {}
        """Start of each drone's current unbroken run of states (no gap above silent_s)."""
        self.phase: dict[int, Phase] = {}
        self.up: set[int] = set()
        self._excluded: list[Departure] = []
        self._sent_epoch = 0
        self._sent_t = -1e9

    @property
    def plan(self) -> GraphPlan:
        """The graph in force (the configured one until the first departure)."""
        return self.book.plan

    def on_state(self, msg: StateMsg, recv_t: float) -> None:
        i = msg.drone_id
        if i not in self.book.plan.ids and i not in self.book.departed:
            return
        if i not in self.heard or recv_t - self.heard[i] > self.silent_s:
            self.since[i] = recv_t
        self.heard[i] = recv_t
        self.phase[i] = msg.flight_state
        if msg.flight_state in BEEN_UP:
            self.up.add(i)

    def exclude(self, drone_id: int, reason: LeaveReason, detail: str = "") -> None:
        """Take a drone out at the next step (operator, plausibility), whatever it reports."""
        self._excluded.append(Departure(drone_id, reason, detail))

    def departures(self, now: float) -> list[Departure]:
        out = list(self._excluded)
        for i in self.book.plan.ids:
            if i not in self.up:
                continue
            phase = self.phase.get(i)
            if phase in DOWN:
                out.append(Departure(i, LeaveReason.FAILSAFE_LAND, f"reports {phase.name}"))
            elif phase in TAKEN_OVER:
                out.append(Departure(i, LeaveReason.TAKEN_OVER, f"reports {phase.name}"))
            elif (gap := self._heard_without(i)) > self.silent_s:
                out.append(Departure(i, LeaveReason.SILENT, f"no state for {gap:.2f} s while others are heard"))
        return out

    def _heard_without(self, i: int) -> float:
        """The longest unbroken stretch another drone was heard since drone i's last state (0: none)."""
        last = self.heard.get(i)
        if last is None:
            return 0.0
        return max((self.heard[j] - max(self.since[j], last) for j in self.heard if j != i), default=0.0)

    def step(self, now: float, mode: CommandKind | None) -> Reparenting | None:
        """The re-planning event of this tick, if a drone left; only while the swarm flies."""
        if mode not in FLYING_MODES:
            return None
        found = self.departures(now)
        self._excluded.clear()
        return self.book.leave(now, found) if found else None

    def due(self, now: float) -> bool:
        """A graph to send now: a new epoch, or the current one's repeat (nothing before the first change)."""
        if self.book.epoch == 0:
            return False
        return self.book.epoch != self._sent_epoch or now - self._sent_t >= self.repeat_s

    def message(self, seq: int, now: float, wall: float) -> GraphMsg:
        self._sent_epoch, self._sent_t = self.book.epoch, now
        plan = self.book.plan
        lead = set(plan.sees_leader)
        return GraphMsg(seq, wall, self.book.epoch, tuple((i, i in lead, nbrs) for i, nbrs in plan.neighbours))
