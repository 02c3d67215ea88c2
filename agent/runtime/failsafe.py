"""The escalation ladder, as one pure function of what the drone knows right now.

    inputs good                                   -> OK   (formation setpoints allowed)
    own state stale or non-finite                 -> HOLD (no formation setpoint is trustworthy)
    no fresh path to the leader                   -> HOLD (consensus would drift with the rest)
    controller output invalid                     -> HOLD
    any of the above for longer than hold_before_land_s -> LAND

The order is the order of blame in the reason text: the first failing check is reported.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum

from agent.runtime.types import NO_PATH


class Verdict(Enum):
    OK = "ok"
    HOLD = "hold"
    LAND = "land"


@dataclass(frozen=True)
class Assessment:
    verdict: Verdict
    reason: str

    @property
    def ok(self) -> bool:
        return self.verdict is Verdict.OK


OK = Assessment(Verdict.OK, "inputs fresh")


def _finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def assess_inputs(own_age_s: float | None, own_values: Iterable[float], own_timeout_s: float,
                  hops: int, stale_neighbours: Iterable[int], leader_fresh: bool, sees_leader: bool,
                  controller_valid: bool = True) -> Assessment:
    """Whether formation setpoints may be sent this tick (HOLD with a reason if not)."""
    if own_age_s is None:
        return Assessment(Verdict.HOLD, "no own state yet")
    if own_age_s > own_timeout_s:
        return Assessment(Verdict.HOLD, f"own state stale ({own_age_s:.2f} s > {own_timeout_s:.2f} s)")
    if not _finite(own_values):
        return Assessment(Verdict.HOLD, "own state not finite")
    if hops == NO_PATH:
        lost = sorted(stale_neighbours)
        parts = []
        if sees_leader and not leader_fresh:
            parts.append("leader stale")
        if lost:
            parts.append(f"neighbours {lost} stale")
        detail = ", ".join(parts) or "no neighbour has a path"
        return Assessment(Verdict.HOLD, f"no path to the leader ({detail})")
    if not controller_valid:
        return Assessment(Verdict.HOLD, "controller output invalid")
    return OK


def escalate(current: Assessment, bad_since: float | None, now: float, hold_before_land_s: float) -> Assessment:
    """Turn a HOLD that has lasted hold_before_land_s into LAND."""
    if current.ok or bad_since is None:
        return current
    held = now - bad_since
    if held >= hold_before_land_s:
        return Assessment(Verdict.LAND, f"{current.reason} for {held:.0f} s: landing")
    return current
