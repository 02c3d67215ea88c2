"""One failsafe ladder for every airborne phase: pure, clock passed in, the most severe cause wins.

Each tick the ladder combines what could make a drone unsafe into one Assessment (OK / HOLD / LAND)
with the cause in its reason, whatever phase the drone is in:

    cause                                        phases judged                      action
    formation inputs bad (own state, no path to  HOVER, HOLD, FORMATION,             HOLD, then LAND after
      the leader, controller invalid)              FAILSAFE_HOLD                      hold_before_land_s
    battery below 1.5 x land_battery_pct         every airborne phase                warning (reason only)
    battery below land_battery_pct               every airborne phase                LAND
    battery below land_battery_pct / 2           every airborne phase                LAND ("land now")
    no battery reading for battery_unknown_s     every airborne phase                warning (reason only)
    takeoff not done after takeoff_timeout_s     TAKEOFF                             LAND

HOVER and HOLD are judged like FORMATION (no setpoint is sent there, but a drone hovering with no
path to the leader, e.g. an agent restarted in the air after the leader stopped, is waiting for a
swarm that is gone: it lands after the hold timeout instead of hovering until the battery is flat).
LANDING is never escalated further; PX4's own failsafes (COM_OF_LOSS_T, BAT_*) are the layer below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agent.runtime.failsafe import OK, Assessment, Verdict, escalate
from agent.runtime.types import Phase

JUDGED = frozenset({Phase.HOVER, Phase.HOLD, Phase.FORMATION, Phase.FAILSAFE_HOLD})
"""Phases in which bad formation inputs count towards the hold-then-land timeout."""
POWERED = frozenset({Phase.TAKEOFF, Phase.HOVER, Phase.HOLD, Phase.FORMATION, Phase.FAILSAFE_HOLD})
"""Airborne phases that are not already landing: battery and timeouts may still send them down."""

SEVERITY = {Verdict.OK: 0, Verdict.HOLD: 1, Verdict.LAND: 2}


def most_severe(*assessments: Assessment | None) -> Assessment:
    """The most severe of the given assessments (the first of equal severity); OK if none."""
    out = OK
    for a in assessments:
        if a is not None and SEVERITY[a.verdict] > SEVERITY[out.verdict]:
            out = a
    return out


@dataclass(frozen=True)
class LadderSettings:
    hold_before_land_s: float = 30.0
    land_battery_pct: float = 15.0
    takeoff_timeout_s: float = 60.0
    battery_unknown_s: float = 10.0
    """An airborne drone that has had no battery reading for this long says so (warning)."""


def battery_assessment(pct: float | None, land_pct: float) -> tuple[Assessment | None, str | None]:
    """(LAND assessment or None, warning or None) for a battery reading (None: no reading)."""
    if pct is None or not math.isfinite(pct) or land_pct <= 0:
        return None, None
    if pct < land_pct / 2:
        return Assessment(Verdict.LAND, f"battery critical {pct:.0f} % (below {land_pct / 2:.0f} %): landing now"), None
    if pct < land_pct:
        return Assessment(Verdict.LAND, f"battery {pct:.0f} % below {land_pct:.0f} %: landing"), None
    if pct < 1.5 * land_pct:
        return None, f"battery low {pct:.0f} % (lands below {land_pct:.0f} %)"
    return None, None


@dataclass(frozen=True)
class LadderOutcome:
    assessment: Assessment
    """What the state machine acts on (the most severe cause)."""
    warnings: tuple[str, ...] = ()
    """Causes that do not act yet (low battery, no battery reading): logged and reported."""


class FailsafeLadder:
    """Keeps the one clock the ladder needs (how long the formation inputs have been bad)."""

    def __init__(self, s: LadderSettings) -> None:
        self.s = s
        self.bad_since: float | None = None
        self._battery_seen_t: float | None = None
        self._airborne_since: float | None = None

    def judge(self, now: float, phase: Phase, phase_entered_t: float, inputs: Assessment,
              battery_pct: float | None) -> LadderOutcome:
        """The tick's assessment in `phase` (entered at phase_entered_t) from the formation-input
        assessment and the battery reading."""
        s = self.s
        if inputs.ok or phase not in JUDGED:
            self.bad_since = None
        elif self.bad_since is None:
            self.bad_since = now
        held = escalate(inputs, self.bad_since, now, s.hold_before_land_s) if phase in JUDGED else OK
        if phase not in POWERED:
            self._airborne_since = None
            return LadderOutcome(held if phase in JUDGED else OK)
        self._airborne_since = now if self._airborne_since is None else self._airborne_since
        warnings: list[str] = []
        low, warn = battery_assessment(battery_pct, s.land_battery_pct)
        if battery_pct is not None and math.isfinite(battery_pct):
            self._battery_seen_t = now
        elif now - max(self._airborne_since, self._battery_seen_t or -math.inf) >= s.battery_unknown_s:
            warnings.append(f"no battery reading for {s.battery_unknown_s:.0f} s: battery failsafe blind")
        if warn is not None:
            warnings.append(warn)
        timeout = None
        if phase is Phase.TAKEOFF and now - phase_entered_t >= s.takeoff_timeout_s:
            timeout = Assessment(Verdict.LAND, f"takeoff not done after {s.takeoff_timeout_s:.0f} s: landing")
        return LadderOutcome(most_severe(low, timeout, held), tuple(warnings))
