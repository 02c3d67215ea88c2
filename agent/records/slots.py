"""Keep one of a stream's records per time slot (pure): the first of every 1/rate_hz of its clock."""

from __future__ import annotations

import math


class RateSlots:
    """`due(t)` is True for the first t of every slot [k / rate_hz, (k + 1) / rate_hz) and False for the
    rest of it; always True with rate_hz None or <= 0. The average rate is rate_hz exactly whatever the
    caller's phase and jitter (a minimum-gap rule would drift below it)."""

    def __init__(self, rate_hz: float | None) -> None:
        self.rate_hz = rate_hz if rate_hz is not None and rate_hz > 0 else None
        self._slot: int | None = None

    def due(self, t: float) -> bool:
        if self.rate_hz is None:
            return True
        slot = math.floor(t * self.rate_hz)
        if slot == self._slot:
            return False
        self._slot = slot
        return True
