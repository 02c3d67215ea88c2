"""The stub's battery: a charge that drains while armed, and the pack voltage it reports (pure).

About 1 %/min while armed: enough for an agent to see it move. No battery failsafe is modelled in
the vehicle (the agent's own land-on-low-battery layer is what tests exercise).
"""

from __future__ import annotations

from dataclasses import dataclass

FULL_MV = 16200
"""A 4S LiPo at 100 %; 15000 mV at 0 %."""
EMPTY_DROP_MV = 1200
SECONDS_PER_PCT = 60.0


@dataclass
class Battery:
    remaining_pct: float = 100.0

    def step(self, dt_s: float, armed: bool) -> None:
        if armed:
            self.remaining_pct = max(0.0, self.remaining_pct - dt_s / SECONDS_PER_PCT)

    @property
    def voltage_mv(self) -> int:
        return int(FULL_MV - EMPTY_DROP_MV * (1.0 - self.remaining_pct / 100.0))
