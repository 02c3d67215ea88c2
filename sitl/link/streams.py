"""Which telemetry message is due when: rates MAVSDK may change, on a grid anchored at the vehicle's phase.

Pure (sim time passed in). `StreamSchedule.due(t)` returns the streams to send at sim time t and
advances them; everything else about a stream (what it carries) is in sitl/link/encoders.py.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

# Streams and their default rates (Hz) on PX4's "onboard" link as measured on the real SITL
# (docs/sitl.md). 0 = available on request (SET_MESSAGE_INTERVAL) but off by default.
DEFAULT_STREAM_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 8.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.0,
}

GRID_EPS_S = 1e-9
"""Tolerance of the schedule's sim-time comparisons (grid points are float multiples)."""

MAX_RATE_HZ = 1000.0


def next_on_grid(t: float, interval_s: float, phase_s: float = 0.0) -> float:
    """The first point of the grid `phase_s + k * interval_s` at or after sim time t.

    Every stream is sent on its own rate's grid anchored at the vehicle's phase (the same for all its
    streams; stream_phase_offsets below), not from the moment its rate was requested:
    then streams of one rate go out in the same physics step (PX4 fills GLOBAL_POSITION_INT and
    LOCAL_POSITION_NED from the same estimator output). Anchored at the request, MAVSDK's two
    back-to-back rate requests can land in different steps, and an agent's velocity would lag its
    position by a physics step at every sample (docs/decisions/0015).
    """
    return phase_s + math.ceil((t - phase_s) / interval_s - GRID_EPS_S / interval_s) * interval_s


class StreamSchedule:
    """Per message id: its interval and its next due time. Cheap when nothing is due (one comparison)."""

    def __init__(self, rates_hz: dict[int, float] | None = None, phase_s: float = 0.0) -> None:
        self.phase_s = float(phase_s)
        self._interval: dict[int, float] = {}
        self._due: dict[int, float] = {}
        self._next_any = math.inf
        for mid, hz in (DEFAULT_STREAM_HZ if rates_hz is None else rates_hz).items():
            self.set_rate(mid, hz, 0.0)

    def set_rate(self, msg_id: int, hz: float, t: float) -> None:
        """Send msg_id at `hz` from sim time t on (0 or less: stop it)."""
        if hz <= 0:
            self._interval.pop(msg_id, None)
            self._due.pop(msg_id, None)
        else:
            iv = self._interval[msg_id] = 1.0 / min(hz, MAX_RATE_HZ)
            self._due[msg_id] = next_on_grid(t, iv, self.phase_s)
        self._next_any = min(self._due.values(), default=math.inf)

    def set_phase(self, phase_s: float, t: float) -> None:
        """Put every stream on the grid `phase_s + k / rate` from sim time t."""
        self.phase_s = float(phase_s)
        for mid, iv in self._interval.items():
            self._due[mid] = next_on_grid(t, iv, self.phase_s)
        self._next_any = min(self._due.values(), default=math.inf)

    def rate_hz(self, msg_id: int) -> float:
        iv = self._interval.get(msg_id)
        return 0.0 if iv is None else 1.0 / iv

    def interval_s(self, msg_id: int) -> float | None:
        """The stream's interval, None when it is off (what MESSAGE_INTERVAL reports as -1)."""
        return self._interval.get(msg_id)

    def rates(self) -> dict[int, float]:
        """Every stream that is on, message id -> Hz."""
        return {mid: 1.0 / iv for mid, iv in self._interval.items()}

    def due(self, t: float) -> list[int]:
        """The streams due at sim time t (in the order their rates were set); each moves to its next point.

        After a stall a stream re-anchors on its grid instead of bursting to catch up."""
        if t < self._next_any - GRID_EPS_S:
            return []
        out = []
        due = self._due
        for mid, when in due.items():
            if t >= when - GRID_EPS_S:
                iv = self._interval[mid]
                nxt = when + iv
                due[mid] = nxt if nxt > t + GRID_EPS_S else next_on_grid(t + iv, iv, self.phase_s)
                out.append(mid)
        self._next_any = min(due.values(), default=math.inf)
        return out


STREAM_PHASE_MODES = ("random", "aligned")


def stream_phase_offsets(mode: str | Sequence[float], n: int, dt: float, seed: int) -> list[float]:
    """Each vehicle's telemetry phase: its streams go out at phase + k / rate (next_on_grid).

    Real autopilots each run on their own clock from their own boot, so their sample instants are
    unrelated; one physics thread stepping every stub vehicle would otherwise send every sample in
    the same step. That is the worst case for a swarm: every agent wakes in the same millisecond
    (on 2 cores they queue, and more setpoints miss the next physics step), and each hears its
    neighbours' state of the previous period, just after its own tick. "random" draws a whole
    number of physics steps in [0, 1 s) per vehicle from the seed (its own stream: the wind and noise
    draws do not move); "aligned" is 0 for all.
    An explicit sequence is rounded to whole physics steps (a sample leaves after a step)."""
    if isinstance(mode, str):
        if mode == "aligned":
            return [0.0] * n
        if mode == "random":
            steps_per_s = max(1, round(1.0 / dt))
            rng = np.random.default_rng([0x5E5, 0xF5, seed])
            return [int(k) * dt for k in rng.integers(steps_per_s, size=n)]
        raise ValueError(f"stream_phases must be one of {', '.join(STREAM_PHASE_MODES)}, or one offset per "
                         f"vehicle; got {mode!r}")
    phases = [float(x) for x in mode]
    if len(phases) != n:
        raise ValueError(f"stream_phases: {len(phases)} offsets for {n} vehicles")
    if not all(math.isfinite(x) and x >= 0 for x in phases):
        raise ValueError(f"stream_phases must be finite and >= 0, got {phases}")
    return [round(x / dt) * dt for x in phases]
