"""Last filter on every velocity setpoint: minimum separation, geofence, speed limits (pure).

Applied after the formation controller and before anything is sent, in this order:

1. **Separation** (a velocity barrier, the first-order control-barrier condition): for every other
   drone j heard within `activate_m`, with n the unit vector from j to us and d the distance,
   require the rate at which the gap closes to be bounded by the room left,

       (v - v_j) · n  >=  -gain · (d - min_separation_m - margin_m)

   so the gap can only shrink exponentially towards min + margin, never through it; inside the
   margin the bound turns positive and pushes the drones apart. v_j is the other drone's reported
   velocity: each drone assumes the other does *not* cooperate, so two drones both applying the
   guard keep the gap even if one of them is stuck. The margin covers what the barrier does not
   model: the vehicle's velocity-tracking lag and the age of the neighbour sample.
2. **Geofence** (same barrier, against the six faces of the configured box in the swarm frame):
   the velocity towards a face is bounded by gain · distance to the face, and pushes back inside
   once outside.
3. **Limits**: horizontal speed <= max_speed_mps, |vertical| <= max_vertical_speed_mps (scaling
   keeps the direction, so a separation escape stays an escape, only slower).

It overrides the formation command (a formation whose offsets put two drones too close gets the
drones parked at min + margin, not a collision). A non-finite input gives a zero setpoint: the core
treats that as an invalid controller output (hold).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Geofence:
    """Axis-aligned box in the swarm frame (NED metres); None on an axis means unbounded."""

    north_m: tuple[float, float] | None = None
    east_m: tuple[float, float] | None = None
    down_m: tuple[float, float] | None = None

    def axes(self) -> list[tuple[int, tuple[float, float]]]:
        return [(k, b) for k, b in enumerate((self.north_m, self.east_m, self.down_m)) if b is not None]

    def contains(self, p: np.ndarray) -> bool:
        return all(lo <= p[k] <= hi for k, (lo, hi) in self.axes())


@dataclass(frozen=True)
class GuardSettings:
    min_separation_m: float = 1.0
    margin_m: float = 0.5
    """Kept on top of min_separation_m: velocity-tracking lag and neighbour sample age."""
    gain: float = 1.5
    """1/s: how fast a gap may close, per metre of room left."""
    activate_m: float = 8.0
    """Drones further than this are not considered (saves work, changes nothing: the bound is loose)."""
    max_speed_mps: float = 8.0
    max_vertical_speed_mps: float = 3.0
    geofence: Geofence | None = None
    enabled: bool = True


@dataclass(frozen=True)
class GuardResult:
    velocity: np.ndarray
    separation_active: bool
    """The separation barrier changed the command this tick."""
    fence_active: bool
    limited: bool
    closest_m: float
    """Distance to the closest other drone considered (inf if none)."""


def separation(v: np.ndarray, p: np.ndarray, others: Iterable[tuple[np.ndarray, np.ndarray]],
               s: GuardSettings) -> tuple[np.ndarray, bool, float]:
    """Apply the separation barrier against every (p_j, v_j); returns (v, changed, closest).

    Plain floats inside (the vectors are 3 long and this runs every tick against every drone heard:
    numpy's per-call overhead was ~40 µs of the tick). For each one, the smallest change to v along
    n that gives v·n >= floor.
    """
    vx, vy, vz = (float(c) for c in v)
    px, py, pz = (float(c) for c in p)
    changed = False
    closest = math.inf
    near: list[tuple[float, float, float, float]] = []
    for pj, vj in others:
        rx, ry, rz = px - float(pj[0]), py - float(pj[1]), pz - float(pj[2])
        d = math.sqrt(rx * rx + ry * ry + rz * rz)
        if not math.isfinite(d) or d > s.activate_m:
            continue
        closest = min(closest, d)
        # Coincident positions (d ~ 0): any direction is as good as another; pick north, deterministic.
        nx, ny, nz = (rx / d, ry / d, rz / d) if d > 1e-6 else (1.0, 0.0, 0.0)
        floor = (float(vj[0]) * nx + float(vj[1]) * ny + float(vj[2]) * nz) - s.gain * (
            d - s.min_separation_m - s.margin_m)
        near.append((nx, ny, nz, floor))
    # Sequential projections onto each half-space, repeated: with a few drones around this settles
    # in a couple of passes; what remains after 3 passes is a compromise between conflicting pushes.
    for _ in range(3):
        moved = False
        for nx, ny, nz, floor in near:
            c = vx * nx + vy * ny + vz * nz
            if c < floor:
                k = floor - c
                vx, vy, vz = vx + k * nx, vy + k * ny, vz + k * nz
                moved = True
        changed |= moved
        if not moved:
            break
    return np.array([vx, vy, vz]), changed, closest


def geofence(v: np.ndarray, p: np.ndarray, fence: Geofence, gain: float) -> tuple[np.ndarray, bool]:
    v = v.copy()
    changed = False
    for k, (lo, hi) in fence.axes():
        # Towards the upper face: v_k <= gain * (hi - p_k); towards the lower: v_k >= gain * (lo - p_k).
        up, down = gain * (hi - p[k]), gain * (lo - p[k])
        if v[k] > up:
            v[k], changed = up, True
        if v[k] < down:
            v[k], changed = down, True
    return v, changed


def clamp(v: np.ndarray, max_speed: float, max_vz: float) -> tuple[np.ndarray, bool]:
    v = v.copy()
    changed = False
    h = float(math.hypot(v[0], v[1]))
    if h > max_speed:
        v[:2] *= max_speed / h
        changed = True
    if abs(v[2]) > max_vz:
        v[2] = math.copysign(max_vz, v[2])
        changed = True
    return v, changed


def guard_setpoint(v: np.ndarray, p: np.ndarray, others: Iterable[tuple[np.ndarray, np.ndarray]],
                   s: GuardSettings) -> GuardResult:
    """The setpoint actually sent: separation, then geofence, then limits. Zero if inputs are not finite."""
    v = np.asarray(v, float)
    p = np.asarray(p, float)
    if not all(math.isfinite(c) for c in (*v.tolist(), *p.tolist())):
        return GuardResult(np.zeros(3), False, False, True, math.inf)
    sep_on = fence_on = False
    closest = math.inf
    if s.enabled:
        v, sep_on, closest = separation(v, p, others, s)
        if s.geofence is not None:
            v, fence_on = geofence(v, p, s.geofence, s.gain)
    v, limited = clamp(v, s.max_speed_mps, s.max_vertical_speed_mps)
    return GuardResult(v, sep_on, fence_on, limited, closest)
