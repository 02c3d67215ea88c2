"""Fixed-rate tick scheduling with deadline accounting (pure: the caller passes the clock).

Deadlines are k·period after the start on a monotonic clock, so timing errors never accumulate.
A tick that ends after the next deadline is an overrun: the next tick starts at once, and every
deadline that has passed entirely is counted as missed and skipped, never run as a burst of
catch-up ticks (a burst would send several setpoints computed from the same stale inputs).

`align()` phase-locks the deadlines to a periodic input (the vehicle's position stream): without
it the tick and the telemetry run at the same rate with an arbitrary phase, so every setpoint is
computed from a sample up to one period old (10 ms on average at 50 Hz). Locked, each tick
starts `lead_s` after the sample it uses. The lock is a first-order phase loop with a bounded
step, so the tick rate never moves by more than `max_step` of a period per tick and a jittery or
missing input only nudges it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field


def percentile(values: Iterable[float], q: float) -> float:
    """q-th percentile (0..100) by linear interpolation; NaN for no data."""
    xs = sorted(values)
    if not xs:
        return math.nan
    k = (len(xs) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


@dataclass
class TickScheduler:
    period_s: float
    start_t: float
    history: int = 30_000
    ticks: int = 0
    missed: int = 0
    """Deadlines skipped because a tick (or the event loop) ran late."""
    overruns: int = 0
    """Ticks that ended after the next deadline."""
    jitter_s: deque[float] = field(default_factory=deque)
    _k: int = 0

    def __post_init__(self) -> None:
        if self.period_s <= 0:
            raise ValueError("period_s must be > 0")
        self.jitter_s = deque(maxlen=self.history)

    @property
    def deadline(self) -> float:
        """Start time of the current (next) tick."""
        return self.start_t + self._k * self.period_s

    def begin(self, now: float) -> None:
        """A tick starts at `now`: record how late it is against its deadline."""
        self.jitter_s.append(now - self.deadline)
        self.ticks += 1

    def end(self, now: float) -> float:
        """The tick ended at `now`; returns when the next one should start."""
        self._k += 1
        if now > self.deadline:
            # Late: the next tick runs at once (late, recorded as jitter); whole periods that have
            # already passed are dropped rather than run back to back.
            skipped = math.floor((now - self.deadline) / self.period_s)
            self.overruns += 1
            self.missed += skipped
            self._k += skipped
        return self.deadline

    def align(self, sample_t: float, lead_s: float = 0.002, gain: float = 0.2, max_step: float = 0.05) -> float:
        """Move the deadlines towards `sample_t + lead_s` (mod one period); returns the shift (s).

        Call once per new input sample, with its arrival time on the same clock. Only meaningful for
        an input at the tick rate (a multiple of it would lock to one sample in k, also fine).
        """
        T = self.period_s
        e = (self.deadline - (sample_t + lead_s)) % T  # how late the deadline is, in [0, T)
        if e > T / 2:
            e -= T  # ... or how early, in (-T/2, 0]
        step = max(-max_step * T, min(max_step * T, -gain * e))
        self.start_t += step
        return step

    def stats(self) -> dict[str, float]:
        j = list(self.jitter_s)
        return {"ticks": self.ticks, "missed": self.missed, "overruns": self.overruns,
                "jitter_p50_ms": percentile(j, 50) * 1e3, "jitter_p99_ms": percentile(j, 99) * 1e3,
                "jitter_max_ms": (max(j) * 1e3) if j else math.nan}


def lock_reference(position_t: float | None, velocity_t: float | None, period_s: float) -> float | None:
    """The arrival the tick phase-locks to: that of whichever own-state stream comes later in a period.

    Position and velocity arrive as two messages (GLOBAL_POSITION_INT, LOCAL_POSITION_NED). When the
    autopilot sends them in one burst either will do; when its streams are out of phase (PX4
    schedules each stream on its own), locking to the earlier one would make every tick run on the
    previous period's velocity, up to a period old. `(velocity_t - position_t) mod period` is the
    phase by which velocity follows position, whichever period each latest sample is from.
    """
    if position_t is None or velocity_t is None:
        return position_t
    return velocity_t if (velocity_t - position_t) % period_s < period_s / 2 else position_t


def loop_stalled(last_tick_t: float | None, now: float, stall_s: float) -> bool:
    """The watchdog's test: no tick for stall_s (a tick that never happened is not a stall yet)."""
    return last_tick_t is not None and now - last_tick_t > stall_s


LATE_SAMPLE_POLL_S = 0.0005
"""How often a tick waiting for its late own-state sample looks again (asyncio makes it ~1 ms)."""


@dataclass(frozen=True, slots=True)
class Wait:
    """Do not tick yet: poll telemetry again at `until` (the own-state sample is late)."""

    until: float


@dataclass(frozen=True, slots=True)
class Run:
    """Tick now; first move the deadlines towards `align_to` (a new sample arrival) if it is set."""

    align_to: float | None
    waited: bool
    """This tick waited for a late sample first."""


class TickPlanner:
    """What the control loop does next, from the clock and its own-state sample stamps (pure).

    Phase lock (`phase_lock`, with a telemetry rate a whole multiple of the tick rate): each new
    sample arrival moves the deadlines towards it (TickScheduler.align). A tick whose newest own
    position or velocity is from the previous period (older than half a period) waits up to
    `late_sample_wait_s` for the next one instead of running on the stale sample; bounded, so the
    sampling stays near-periodic and a dead stream costs a tick at most this much until the
    stale-state failsafe acts. The tick starts at its phase-locked deadline, not on the sample's
    arrival (docs/decisions/0019).
    """

    def __init__(self, period_s: float, telemetry_rate_hz: float, phase_lock: bool = True,
                 late_sample_wait_s: float = 0.004, poll_s: float = LATE_SAMPLE_POLL_S) -> None:
        ratio = telemetry_rate_hz * period_s
        self.period_s = period_s
        self.lock = phase_lock and ratio >= 1.0 and abs(ratio - round(ratio)) < 1e-6
        self.late_sample_wait_s = late_sample_wait_s
        self.poll_s = poll_s
        self.waits = 0
        """Ticks that waited for a late own-state sample."""
        self._wait_until: float | None = None
        self._locked_t: float | None = None

    def on_previous_sample(self, now: float, position_t: float | None, velocity_t: float | None) -> bool:
        """The newest own position or velocity sample is from the previous period (or older)."""
        return (position_t is not None and velocity_t is not None
                and now - min(position_t, velocity_t) > 0.5 * self.period_s)

    def plan(self, now: float, position_t: float | None, velocity_t: float | None) -> Wait | Run:
        """Call at the tick's start and after every Wait (telemetry drained in between)."""
        waited = self._wait_until is not None
        if (self.lock and self.late_sample_wait_s > 0
                and self.on_previous_sample(now, position_t, velocity_t)):
            if self._wait_until is None:
                self._wait_until = now + self.late_sample_wait_s
                self.waits += 1
            if now < self._wait_until:
                return Wait(min(now + self.poll_s, self._wait_until))
        self._wait_until = None
        ref = lock_reference(position_t, velocity_t, self.period_s)
        align = ref if self.lock and ref is not None and ref != self._locked_t else None
        if align is not None:
            self._locked_t = align
        return Run(align, waited)


@dataclass
class OverrunReport:
    """Overruns are counted always and reported at most every `every_s` (a loaded host must not flood
    the journal)."""

    every_s: float = 5.0
    _seen: int = 0
    _last_t: float = -1e9

    def check(self, now: float, overruns: int, missed: int) -> tuple[bool, str | None]:
        """(the tick just ended overran, the warning to log now or None)."""
        if overruns == self._seen:
            return False, None
        self._seen = overruns
        if now - self._last_t < self.every_s:
            return True, None
        self._last_t = now
        return True, f"control tick overran ({overruns} overruns, {missed} deadlines missed so far)"
