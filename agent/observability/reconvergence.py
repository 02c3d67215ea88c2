"""How long the swarm takes to settle after its formation changes: pure, fed by the dashboard.

A change is a new FORMATION table (an operator's `ddsmc swarm formation`, a scripted change, a spare
taking a place), from the first table on. From then on every drone's error against its slot is fed
in (only drones in FORMATION: see SwarmScene.drone_state); the swarm has reconverged when the worst
drone's latest error has stayed below `below_m` for `hold_s`: the time reported is from the change to
the start of that stretch. Changes before then (the steps of a blended transition, each its own table)
keep the clock from the first.
"""

from __future__ import annotations

RECONVERGED_M = 0.1
HOLD_S = 1.0


class Reconvergence:
    def __init__(self, below_m: float = RECONVERGED_M, hold_s: float = HOLD_S) -> None:
        self.below_m, self.hold_s = below_m, hold_s
        self.changed_at: float | None = None
        self._latest: dict[int, float] = {}
        self._below_since: float | None = None
        self._tables = 0

    def table(self, w: float) -> None:
        """A new FORMATION table at wall time w (the first one is the start, not a change)."""
        self._tables += 1
        if self._tables > 1:
            if self.changed_at is None:
                self.changed_at = w
            self._below_since = None
            self._latest.clear()

    def error(self, drone_id: int, w: float, err: float) -> float | None:
        """A drone's error at w; the reconvergence time (s) the first time it is established, else None."""
        if self.changed_at is None or w < self.changed_at:
            return None
        self._latest[drone_id] = err
        if max(self._latest.values()) >= self.below_m:
            self._below_since = None
            return None
        if self._below_since is None:
            self._below_since = w
        if w - self._below_since >= self.hold_s:
            took = self._below_since - self.changed_at
            self.changed_at = None
            return took
        return None
