"""What the chaos runner reads off SITL truth for a fault's window (sitl/chaos/runner.py): separation and
setpoint age, the setpoints' bounds, how far the target moved, when a parked drone stopped blocking."""

from __future__ import annotations

import numpy as np

from sitl.chaos.plan import KEEPOUT_M, FaultPlan, Sample
from sitl.modes import FlightMode


def keepout_clear(after: list[Sample], s0: float, target: int, healthy: list[int]) -> float | None:
    """The last instant (s after s0) a healthy drone's way to its slot (the segment from its true
    position to leader + offset) passed within KEEPOUT_M of the target's true position: the guard
    keeps it off its slot until then. None if no way ever did."""
    last = None
    for s in after:
        a, b, c = s.p[healthy], s.p0 + s.d[healthy], s.p[target]
        ab = b - a
        w = np.clip(((c - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
        if float(np.min(np.linalg.norm(a + w[:, None] * ab - c, axis=-1))) < KEEPOUT_M:
            last = s.t - s0
    return last


def setpoints_beyond(win: list[Sample], limit_mps: float) -> str | None:
    """Why some offboard setpoint in the window was not finite or not within limit_mps horizontally."""
    worst = 0.0
    for s in win:
        for m, sp in zip(s.modes, s.sp_velocity, strict=True):
            if m is not FlightMode.OFFBOARD or sp is None:
                continue
            if not all(np.isfinite(sp)):
                return f"a non-finite setpoint {sp} at t = {s.t:.2f} s"
            worst = max(worst, float(np.hypot(sp[0], sp[1])))
    return f"a setpoint of {worst:.2f} m/s > {limit_mps:.2f} m/s" if worst > limit_mps + 0.01 else None


def target_moved(f: FaultPlan, win: list[Sample], s1: float, ids: list[int], reasons: list[str]) -> float | None:
    if f.target is None or not win:
        return None
    k = ids.index(f.target)
    moved = max(float(np.linalg.norm(s.p[k] - win[0].p[k])) for s in win if s.t <= s1)
    if f.target_moved_max_m is not None and moved > f.target_moved_max_m:
        reasons.append(f"drone {f.target} moved {moved:.2f} m > {f.target_moved_max_m:.2f} m during the fault")
    return moved


def separation_and_staleness(win: list[Sample]) -> tuple[float, float]:
    min_sep, stale_max = np.inf, 0.0
    for s in win:
        air = [k for k in range(len(s.p)) if s.p[k, 2] < -1.0]  # above 1 m: on the ground is not flying
        for a in range(len(air)):
            for b in range(a + 1, len(air)):
                min_sep = min(min_sep, float(np.linalg.norm(s.p[air[a]] - s.p[air[b]])))
        for k, m in enumerate(s.modes):
            if m is FlightMode.OFFBOARD and np.isfinite(s.sp_age[k]):
                stale_max = max(stale_max, float(s.sp_age[k]))
    return float(min_sep), stale_max
