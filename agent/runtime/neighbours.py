"""Latest-value slots for what a drone hears (neighbours, leader), judged by the receiver's clock.

A slot keeps only the newest message (by sequence number) and when it arrived on the receiver's
monotonic clock. A slot older than its timeout is stale: the consensus drops it, and the path to
the leader is re-checked from what remains (`hops_to_leader`, a bounded distance vector, so a cycle
of drones that lost the leader cannot keep vouching for each other).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np

from agent.runtime.types import NO_PATH, LeaderMsg, StateMsg

RESTART_GAP_S = 1.0
"""A sender whose sequence number goes back but whose timestamp moved on by this much restarted."""


M = TypeVar("M", StateMsg, LeaderMsg)


@dataclass(frozen=True)
class Slot(Generic[M]):
    """The latest message from one source and when it was received (monotonic)."""

    msg: M
    recv_t: float
    transit_s: float = 0.0
    """Time from the sender's stamp to recv_t, where the clocks allow it to be known (else 0):
    see `transit_time`."""

    def age(self, now: float) -> float:
        """Since receipt (receiver's clock only): what staleness is judged on."""
        return now - self.recv_t

    def extrapolated(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """(p, q) carried forward from the sender's stamp to `now` (transit + time since receipt).

        Receipt alone is not enough: a consensus law tracks each neighbour where it *was*, so an
        uncompensated transit of L seconds makes every hop lag its neighbour by L x speed (5-drone
        demo at 1 m/s: 2 mm behind the leader at 1 hop, 8.5 mm at 2, 15 mm at 3)."""
        # In plain floats (called for every neighbour every tick); the same p + q * dt per axis.
        dt = max(0.0, now - self.recv_t) + self.transit_s
        (px, py, pz), (qx, qy, qz) = self.msg.position, self.msg.velocity
        return np.array([px + qx * dt, py + qy * dt, pz + qz * dt]), np.array([qx, qy, qz], dtype=float)


def obstacle_state(slot: Slot[StateMsg], now: float, timeout_s: float, coast_s: float,
                   memory_s: float, brake_s: float = 0.0,
                   toward: tuple[float, float, float] | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """Where the separation guard puts another drone: its state carried forward while fresh; once it
    is silent, where it can be after coasting on its last velocity: PX4 flies the last setpoint for
    `coast_s` (COM_OF_LOSS_T), then brakes, and a vehicle on a slow velocity loop runs on for about
    `brake_s` of its speed before it stops. The drone is somewhere on that stretch of its path: the
    point of it closest to `toward` (the guarding drone's position; None: the far end) is returned,
    moving while it can still be flying the setpoint, still after; forgotten after `memory_s` (None)."""
    age = slot.age(now)
    if age <= timeout_s:
        return slot.extrapolated(now)
    if age > memory_s:
        return None
    e = max(0.0, age + slot.transit_s)
    (px, py, pz), (qx, qy, qz) = slot.msg.position, slot.msg.velocity
    near, far = min(e, coast_s), min(e, coast_s + brake_s)
    k = far
    if toward is not None and far > near:
        # Closest point of the segment p + q s, s in [near, far], to `toward`.
        qq = qx * qx + qy * qy + qz * qz
        rel = (toward[0] - px) * qx + (toward[1] - py) * qy + (toward[2] - pz) * qz
        k = far if qq == 0.0 else min(far, max(near, rel / qq))
    moving = e < coast_s
    return (np.array([px + qx * k, py + qy * k, pz + qz * k]),
            np.array([qx, qy, qz], dtype=float) if moving else np.zeros(3))


PeerSlot = Slot[StateMsg]
LeaderSlot = Slot[LeaderMsg]
# For annotations only: calling a subscripted generic goes through typing's alias machinery (~7 µs a
# call, three calls per neighbour message); slots are built as plain `Slot(...)`.


def transit_time(recv_wall: float, sent_wall: float, max_s: float) -> float:
    """The sender-stamp-to-receipt time, or 0 where it is implausible.

    Both stamps are wall clocks (the only clocks drones share; NTP/GPS-disciplined in the field,
    one clock on one machine). A value outside [0, max_s] means the clocks disagree (no sync, a
    jump): the sample is then carried forward by its receive age only, never by a clock offset."""
    dt = recv_wall - sent_wall
    return dt if 0.0 <= dt <= max_s else 0.0


MAX_SEQ_JUMP = 1 << 20
"""Within one epoch a sequence number more than this ahead of the last one is not believed: about
5.8 h of messages at 50 Hz (a sender silent that long resumes as a restart would, by its stamp)."""


class Ordered(Protocol):
    @property
    def epoch(self) -> int: ...
    @property
    def seq(self) -> int: ...
    @property
    def t(self) -> float: ...


def is_newer(new: Ordered, old: Ordered) -> bool:
    """Whether `new` replaces `old` from the same sender.

    A different epoch is a restarted sender, taken at once if its counter is where a fresh process's
    is (at most MAX_SEQ_JUMP). Within an epoch, a later sequence number, unless it jumps implausibly
    far (one forged seq 2^32-1 would otherwise make every real message look old). Either way, a
    stamp more than RESTART_GAP_S later also wins: a forged message can hold a sender off for at
    most the receiver's clock window (the core refuses stamps outside it) plus RESTART_GAP_S."""
    if new.epoch != old.epoch:
        if new.seq <= MAX_SEQ_JUMP:
            return True
    elif old.seq < new.seq <= old.seq + MAX_SEQ_JUMP:
        return True
    return new.t > old.t + RESTART_GAP_S


class NeighbourTable:
    """Slots for exactly the neighbours a drone's graph row names; everything else is ignored."""

    def __init__(self, watched: Iterable[int], timeout_s: float) -> None:
        self.watched = frozenset(watched)
        self.timeout_s = timeout_s
        self._slots: dict[int, PeerSlot] = {}
        self.rejected = 0

    def update(self, msg: StateMsg, recv_t: float, transit_s: float = 0.0) -> bool:
        """Store msg if it is from a watched neighbour and newer than what we have."""
        if msg.drone_id not in self.watched:
            self.rejected += 1
            return False
        old = self._slots.get(msg.drone_id)
        if old is not None and not is_newer(msg, old.msg):
            self.rejected += 1
            return False
        self._slots[msg.drone_id] = Slot(msg, recv_t, transit_s)
        return True

    def slot(self, drone_id: int) -> PeerSlot | None:
        return self._slots.get(drone_id)

    def rewatch(self, watched: Iterable[int], seed: Mapping[int, PeerSlot]) -> None:
        """Watch another set of neighbours (a re-planned graph): slots of the ones kept stay; a new one
        starts from `seed` (its latest state heard for separation), judged by its receive time as usual."""
        self.watched = frozenset(watched)
        self._slots = {i: s for i, s in self._slots.items() if i in self.watched}
        for i in self.watched - set(self._slots):
            if i in seed:
                self._slots[i] = seed[i]

    def fresh(self, now: float) -> dict[int, PeerSlot]:
        return {i: s for i, s in self._slots.items() if s.age(now) <= self.timeout_s}

    def stale(self, now: float) -> set[int]:
        """Watched neighbours not fresh now (never heard counts as stale)."""
        return set(self.watched) - set(self.fresh(now))


class LeaderWatch:
    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self._slot: LeaderSlot | None = None

    def update(self, msg: LeaderMsg, recv_t: float, transit_s: float = 0.0) -> bool:
        old = self._slot
        if old is not None and not is_newer(msg, old.msg):
            return False
        self._slot = Slot(msg, recv_t, transit_s)
        return True

    def slot(self) -> LeaderSlot | None:
        """The newest leader state heard, fresh or not."""
        return self._slot

    def fresh(self, now: float) -> LeaderSlot | None:
        s = self._slot
        return s if s is not None and s.age(now) <= self.timeout_s else None


def hops_to_leader(sees_leader: bool, leader_fresh: bool, neighbour_hops: Mapping[int, int], n_drones: int) -> int:
    """This drone's distance to the leader over fresh links, or NO_PATH.

    `neighbour_hops` holds the hops fresh neighbours advertise. A distance above the swarm size
    cannot be a real path (it is a cycle counting up after losing the leader), so it means NO_PATH.
    """
    if sees_leader and leader_fresh:
        return 1
    best = min((h for h in neighbour_hops.values() if h != NO_PATH), default=NO_PATH)
    if best == NO_PATH or best + 1 > n_drones:
        return NO_PATH
    return best + 1


def path_claims(wall: float, fresh: Mapping[int, PeerSlot], leader_timeout_s: float, neighbour_timeout_s: float,
                tolerance_s: float) -> tuple[dict[int, int], dict[int, float]]:
    """Each fresh neighbour's hops to the leader, NO_PATH where the claim rests on a leader state older
    than the claimant can have heard through h hops (leader_timeout_s + h neighbour timeouts, plus the
    clocks' tolerance: they are synced, not equal): a relay repeating "1 hop" after the leader went
    silent is not believed. Also {neighbour: age of its path's leader state} for the refused claims."""
    claims, refused = {}, {}
    for i, sl in fresh.items():
        h = sl.msg.hops_to_leader
        if h != NO_PATH:
            age = wall - sl.msg.path_t
            if not age <= leader_timeout_s + h * neighbour_timeout_s + tolerance_s:
                refused[i] = age
                h = NO_PATH
        claims[i] = h
    return claims, refused
