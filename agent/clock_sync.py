"""This computer's clock against PX4's GPS time, and whether the agent may trust wall clocks across nodes.

Transit compensation (agent/runtime/neighbours.py) reads a neighbour's message age as receive wall time
minus the sender's wall-clock stamp: it is right only if both clocks are right. A Raspberry Pi has no RTC
and boots with whatever time it last saved; chrony (deploy/chrony/) fixes that once it syncs, and PX4's
SYSTEM_TIME (from GPS) tells each drone how far off it still is. Pure: samples in, a verdict out.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field

CLOCK_OFFSET_MAX_S = 0.05
"""Above this |offset| to GPS time the agent does not compensate transit times (a 50 ms error is 5 cm at
1 m/s of relative speed, the size of the compensation itself)."""


@dataclass
class ClockOffset:
    bound_s: float = CLOCK_OFFSET_MAX_S
    window: int = 5
    _samples: deque[float] = field(default_factory=deque)
    _trusted: bool | None = None

    def add(self, offset_s: float) -> str | None:
        """One sample (local wall clock minus PX4's GPS time); returns a message when the verdict changes."""
        if not math.isfinite(offset_s):
            return None
        self._samples.append(offset_s)
        while len(self._samples) > self.window:
            self._samples.popleft()
        trusted = abs(self.offset_s) <= self.bound_s
        if trusted is self._trusted:
            return None
        first, self._trusted = self._trusted is None, trusted
        if trusted:
            return None if first else f"clock within {1e3 * self.bound_s:g} ms of GPS time again " \
                                      f"({1e3 * self.offset_s:+.1f} ms): transit compensation on"
        return (f"clock {1e3 * self.offset_s:+.1f} ms off GPS time (bound {1e3 * self.bound_s:g} ms): transit "
                "compensation off until it is back (chrony synced? see docs/operations.md)")

    @property
    def offset_s(self) -> float:
        """Median of the recent samples (NaN before the first)."""
        return statistics.median(self._samples) if self._samples else math.nan

    def transit_max_s(self, configured_max_s: float) -> float:
        """The transit-compensation cap to use: the configured one, or 0 while the clock is off.
        Before the first sample (no SYSTEM_TIME yet) the configured cap stands."""
        return 0.0 if self._trusted is False else configured_max_s
