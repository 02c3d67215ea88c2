"""The escalation ladder, as one pure function of what the drone knows right now.

    inputs good                                   -> OK   (formation setpoints allowed)
    inputs good but some neighbour stale          -> DEGRADED (that neighbour is dropped from the
                                                     consensus; formation continues on the rest)
    own state stale, frozen or non-finite         -> HOLD (no formation setpoint is trustworthy)
    no fresh path to the leader                   -> HOLD (consensus would drift with the rest)
    controller output invalid                     -> HOLD
    any of the above for longer than hold_before_land_s -> LAND

This module judges the formation inputs; agent/runtime/ladder.py combines that with the battery and
the takeoff timeout in every airborne phase (the most severe cause wins).

`Level` names these layers for logs and the chaos runner; PX4's own offboard-loss failsafe
(COM_OF_LOSS_T) is the layer below all of them, for when the agent itself is gone.

The order is the order of blame in the reason text: the first failing check is reported.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum, IntEnum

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


class Level(IntEnum):
    """The failsafe layer a drone is in, in escalating order (what logs and the chaos runner report)."""

    OK = 0
    DEGRADED = 1
    HOLD = 2
    LAND = 3


def _finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def assess_inputs(own_age_s: float | None, own_values: Iterable[float], own_timeout_s: float,
                  hops: int, stale_neighbours: Iterable[int], leader_fresh: bool, sees_leader: bool,
                  controller_valid: bool = True, frozen_s: float | None = None,
                  implausible: Iterable[int] = ()) -> Assessment:
    """Whether formation setpoints may be sent this tick (HOLD with a reason if not).

    `frozen_s`: how long own telemetry has repeated bit-identical values while the drone was being
    commanded to move (None: not judged). Receive times alone cannot catch a frozen sensor that
    keeps sending. `implausible`: neighbours heard but no reference (agent/runtime/plausibility.py),
    named apart from the stale ones."""
    if own_age_s is None:
        return Assessment(Verdict.HOLD, "no own state yet")
    if own_age_s > own_timeout_s:
        return Assessment(Verdict.HOLD, f"own state stale ({own_age_s:.2f} s > {own_timeout_s:.2f} s)")
    if frozen_s is not None and frozen_s > own_timeout_s:
        return Assessment(Verdict.HOLD, f"own state frozen ({frozen_s:.2f} s unchanged while moving)")
    if not _finite(own_values):
        return Assessment(Verdict.HOLD, "own state not finite")
    if hops == NO_PATH:
        lost = sorted(stale_neighbours)
        parts = []
        if sees_leader and not leader_fresh:
            parts.append("leader stale")
        if lost:
            parts.append(f"neighbours {lost} stale")
        if doubted := sorted(implausible):
            parts.append(f"neighbours {doubted} implausible")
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
