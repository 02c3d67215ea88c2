"""Plausibility before trust: what a drone checks before a state steers it. Pure, clocks passed in.

* `physical_problem`: a neighbour's or the leader's state outside the configured bounds (a radius
  about the swarm origin, the airframe's speeds, a stamp outside a window of the receiver's wall
  clock) is dropped on receipt, counted and named; a drone's state refused for its stamp alone stays
  an obstacle for the separation guard (`ImplausibleDrops.stamp_only`).
* `OwnTrack`: the drone's own position against its dead-reckoned track (last accepted fix carried
  forward by the measured velocity). A fix farther than `jump_m` from it is a glitch: the track is
  kept (the drone holds on it, it never chases the jump) until fixes agree with it again.
* `PeerTrack`: the same innovation check for each neighbour, and its slot: seen from this drone,
  neighbour j should be near p_i - d_i + d_j (its formation slot). A neighbour that jumped or sits
  farther than `slot_m` from its slot stops being a formation reference (it stays an obstacle for
  the separation guard) until it has been consistent for `recover_s`; the followers then re-route
  through the graph or hold.
Each exclusion is a typed `Exclusion` the tick record carries (the membership layer reads them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.runtime.types import LeaderMsg, StateMsg


@dataclass(frozen=True)
class PlausibilitySettings:
    radius_m: float = 2000.0
    """No state farther than this from the swarm origin is believed."""
    max_speed_mps: float = 20.0
    """Horizontal speed bound of any sender (the airframe's, with margin)."""
    max_vertical_speed_mps: float = 10.0
    clock_window_s: float = 10.0
    """A stamp more than this from the receiver's wall clock is not believed (clocks are synced)."""
    jump_m: float = 3.0
    """Innovation gate of position against the dead-reckoned track (own and neighbours)."""
    slot_m: float = 10.0
    """A neighbour farther than this from the slot this drone expects it in is not a reference."""
    recover_s: float = 1.0
    """A neighbour excluded for a jump or its slot must be consistent this long to count again."""


@dataclass(frozen=True)
class Exclusion:
    """A drone that stopped being a formation reference for this one, and why (typed, for the record)."""

    drone_id: int
    reason: str
    since_t: float


def state_problem(msg: StateMsg | LeaderMsg, s: PlausibilitySettings) -> str | None:
    """Why the position or velocity in `msg` cannot be true for this swarm (None: plausible)."""
    px, py, pz = msg.position
    if math.sqrt(px * px + py * py + pz * pz) > s.radius_m:
        return f"position {math.sqrt(px * px + py * py + pz * pz):.0f} m from the origin (radius {s.radius_m:.0f} m)"
    qx, qy, qz = msg.velocity
    if math.hypot(qx, qy) > s.max_speed_mps or abs(qz) > s.max_vertical_speed_mps:
        return f"speed ({qx:.1f}, {qy:.1f}, {qz:.1f}) m/s beyond the airframe's"
    return None


def stamp_problem(msg: StateMsg | LeaderMsg, recv_wall: float | None, s: PlausibilitySettings) -> str | None:
    """Why the sender's stamp cannot be trusted (None: within the window; recv_wall None: not judged)."""
    if recv_wall is not None and abs(msg.t - recv_wall) > s.clock_window_s:
        return f"stamp {msg.t - recv_wall:+.1f} s from this clock (window {s.clock_window_s:.0f} s)"
    return None


def physical_problem(msg: StateMsg | LeaderMsg, recv_wall: float | None, s: PlausibilitySettings) -> str | None:
    """Why `msg` cannot be trusted (None: plausible): its state, then its stamp."""
    return state_problem(msg, s) or stamp_problem(msg, recv_wall, s)


class ImplausibleDrops:
    """Counts the states refused by `physical_problem`; names each sender's first refusal only.

    A state refused for its stamp alone (`stamp_only`) was measured all the same: the sender's clock
    is wrong (lost sync, a jump), not its position. It is no formation reference and no path claim
    (transit compensation, ordering after a restart and the age of a path claim all rest on that
    clock), but the separation guard still avoids the drone where it says it is (decision 0104)."""

    def __init__(self, s: PlausibilitySettings) -> None:
        self.s = s
        self.dropped = 0
        self.dropped_last = False
        self.stamp_only = False
        self._named: set[int] = set()

    def check(self, msg: StateMsg | LeaderMsg, recv_wall: float | None) -> str | None:
        """Refuse `msg` if implausible (dropped_last, stamp_only); the text to log on a sender's first refusal."""
        state = state_problem(msg, self.s)
        problem = state or stamp_problem(msg, recv_wall, self.s)
        self.dropped_last, self.stamp_only = problem is not None, state is None and problem is not None
        if problem is None:
            return None
        self.dropped += 1
        who = msg.drone_id if isinstance(msg, StateMsg) else 0
        if who in self._named:
            return None
        self._named.add(who)
        if self.stamp_only and who:
            return f"drone {who}'s state is no reference: {problem}; still avoided where it is"
        return f"{f'drone {who}' if who else 'the leader'}'s state dropped: {problem}"


class OwnTrack:
    """The own position's dead-reckoned track and its innovation gate."""

    def __init__(self, jump_m: float) -> None:
        self.jump_m = jump_m
        self.p: np.ndarray | None = None
        self.t: float | None = None
        self.glitch_m: float | None = None
        """How far the newest fix is from the track (None: the newest fix was accepted)."""
        self.glitches = 0

    def reset(self) -> None:
        self.p, self.t, self.glitch_m = None, None, None

    def accept(self, p: np.ndarray, q: np.ndarray, t: float) -> np.ndarray:
        """The position to use for fix p at t: p itself, or the track carried forward if p jumped."""
        if self.p is None or self.t is None or not np.all(np.isfinite(p)):
            self.p, self.t, self.glitch_m = (p.copy() if np.all(np.isfinite(p)) else None), t, None
            return p
        qv = q if np.all(np.isfinite(q)) else np.zeros(3)
        predicted = self.p + qv * max(0.0, t - self.t)
        off = float(np.linalg.norm(p - predicted))
        if off > self.jump_m:
            if self.glitch_m is None:
                self.glitches += 1
            self.glitch_m = off
            self.p, self.t = predicted, t
            return predicted
        self.p, self.t, self.glitch_m = p.copy(), t, None
        return p


class PeerTrack:
    """Per-neighbour innovation and slot checks; which neighbours are excluded, since when, why."""

    def __init__(self, s: PlausibilitySettings) -> None:
        self.s = s
        self._last: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        self._bad: dict[int, Exclusion] = {}
        self._good_since: dict[int, float] = {}

    def on_state(self, msg: StateMsg, recv_t: float) -> None:
        """A neighbour's new state: check it against that neighbour's own track."""
        p, q = np.array(msg.position, float), np.array(msg.velocity, float)
        last = self._last.get(msg.drone_id)
        self._last[msg.drone_id] = (p, q, recv_t)
        if last is None:
            return
        lp, lq, lt = last
        dt = max(0.0, recv_t - lt)
        if dt > 2.0:
            return  # too long a gap to judge by dead reckoning
        off = float(np.linalg.norm(p - (lp + lq * dt)))
        if off > self.s.jump_m + 0.5 * dt * self.s.max_speed_mps:
            self._flag(msg.drone_id, f"jumped {off:.1f} m off its own track", recv_t)

    def judge(self, now: float, own_p: np.ndarray, offsets: dict[int, np.ndarray], own_id: int,
              positions: dict[int, np.ndarray], leader_p: np.ndarray | None = None) -> dict[int, Exclusion]:
        """The excluded neighbours now, given each fresh neighbour's extrapolated position.

        A neighbour is off its slot only if it is farther than slot_m both from where this drone
        expects it (p_i - d_i + d_j) and, with a fresh leader state `leader_p`, from its slot on the
        leader (p0 + d_j): a drone held off its own slot while the formation flew on does not blame
        its neighbours (it would never re-join), nor do drones blown off their slots together."""
        if np.all(np.isfinite(own_p)) and own_id in offsets:
            for j, pj in positions.items():
                if j not in offsets:
                    continue
                expected = own_p - offsets[own_id] + offsets[j]
                off = float(np.linalg.norm(pj - expected))
                if leader_p is not None and np.all(np.isfinite(leader_p)):
                    off = min(off, float(np.linalg.norm(pj - leader_p - offsets[j])))
                if off > self.s.slot_m:
                    self._flag(j, f"{off:.1f} m from its slot as seen from here (bound {self.s.slot_m:.0f} m)", now)
                elif j in self._bad:
                    self._good_since.setdefault(j, now)
        for j in list(self._bad):
            good = self._good_since.get(j)
            if good is not None and now - good >= self.s.recover_s:
                del self._bad[j]
                del self._good_since[j]
        return dict(self._bad)

    def _flag(self, j: int, reason: str, t: float) -> None:
        old = self._bad.get(j)
        self._bad[j] = Exclusion(j, reason, old.since_t if old is not None else t)
        self._good_since.pop(j, None)
