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

**A vehicle that cannot fly its setpoint** (a wind near or beyond what its tilt can hold) moves at
v + δ, δ its tracking deficit (`TrackingDeficit`). `separation` can put the floor on v + δ, but the
agent does not: fed to the guard in every tick, the deficit spread the full-stack error from 1.25x the
batch (four runs) to 1.27-7.3x (docs/decisions/0104). So a swarm drifting downwind together still
makes each drone flee from the drifting drone behind it (16 m in a 7 m/s wind step): an open defect.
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
               s: GuardSettings, deficit: tuple[float, float, float] = (0.0, 0.0, 0.0)
               ) -> tuple[np.ndarray, bool, float]:
    """Apply the separation barrier against every (p_j, v_j); returns (v, changed, closest).

    Plain floats inside (the vectors are 3 long and this runs every tick against every drone heard:
    numpy's per-call overhead was ~40 µs of the tick). For each one, the smallest change to v along
    n that gives (v + deficit)·n >= floor.
    """
    vx, vy, vz = (float(c) for c in v)
    px, py, pz = (float(c) for c in p)
    dx, dy, dz = deficit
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
        floor = ((float(vj[0]) - dx) * nx + (float(vj[1]) - dy) * ny + (float(vj[2]) - dz) * nz) - s.gain * (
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
                   s: GuardSettings, deficit: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> GuardResult:
    """The setpoint actually sent: separation, then geofence, then limits. Zero if inputs are not finite.
    `deficit`: the vehicle's tracking deficit (TrackingDeficit), where it moves besides its setpoint."""
    v = np.asarray(v, float)
    p = np.asarray(p, float)
    if not all(math.isfinite(c) for c in (*v.tolist(), *p.tolist())):
        return GuardResult(np.zeros(3), False, False, True, math.inf)
    sep_on = fence_on = False
    closest = math.inf
    if s.enabled:
        v, sep_on, closest = separation(v, p, others, s, deficit)
        if s.geofence is not None:
            v, fence_on = geofence(v, p, s.geofence, s.gain)
    v, limited = clamp(v, s.max_speed_mps, s.max_vertical_speed_mps)
    return GuardResult(v, sep_on, fence_on, limited, closest)


class TrackingDeficit:
    """How the vehicle's velocity differs from what its setpoints should have made of it: the velocity
    minus a model of PX4's velocity loop flying them (first order, `loop_s`, after `dead_s` of dead
    time; PX4's default plant: 0.55 s and 0.2 s), low-passed over `tau_s`. What remains is what the
    loop cannot do (a wind beyond what it rejects, a limit), not its lag; only its part beyond
    `deadband_mps` counts. Capped at `cap_mps`; zero
    until a setpoint was sent, and again after `reset` (a new formation entry)."""

    def __init__(self, tau_s: float = 0.2, cap_mps: float = 16.0, loop_s: float = 0.55, dead_s: float = 0.2,
                 deadband_mps: float = 0.5) -> None:
        self.tau_s, self.cap_mps, self.loop_s, self.dead_s = tau_s, cap_mps, loop_s, dead_s
        self.deadband_mps = deadband_mps
        """The model's own error on a real loop (gains, drag, the integrator) stays below this: only what
        exceeds it counts, so a healthy formation's guard is the one without a deficit."""
        self.reset()

    def reset(self) -> None:
        self.value: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._sent: list[tuple[float, tuple[float, float, float]]] = []
        self._model: list[float] | None = None
        self._t: float | None = None

    def update(self, now: float, velocity: tuple[float, float, float]) -> tuple[float, float, float]:
        """The deficit at `now` given the vehicle's velocity (the one PX4 regulates) now."""
        if not all(math.isfinite(c) for c in velocity):
            return self.effective()
        if self._model is None or self._t is None or not self._sent:
            self._model = list(velocity) if self._sent else None
            self._t = now
            return self.effective()
        dt = max(0.0, now - self._t)
        self._t = now
        # The setpoint PX4 acts on now: the newest one sent at least dead_s ago (the first one before that).
        while len(self._sent) > 1 and self._sent[1][0] <= now - self.dead_s:
            self._sent.pop(0)
        sp = self._sent[0][1]
        b = dt / (self.loop_s + dt) if self.loop_s > 0 else 1.0
        self._model = [self._model[k] + b * (sp[k] - self._model[k]) for k in range(3)]
        a = dt / (self.tau_s + dt) if self.tau_s > 0 else 1.0
        x, y, z = (self.value[k] + a * (velocity[k] - self._model[k] - self.value[k]) for k in range(3))
        norm = math.sqrt(x * x + y * y + z * z)
        if norm > self.cap_mps:
            x, y, z = (c * self.cap_mps / norm for c in (x, y, z))
        self.value = (x, y, z)
        return self.effective()

    def effective(self) -> tuple[float, float, float]:
        """The deficit beyond the deadband (zero inside it), as the guard counts it."""
        x, y, z = self.value
        norm = math.sqrt(x * x + y * y + z * z)
        if norm <= self.deadband_mps:
            return (0.0, 0.0, 0.0)
        k = 1.0 - self.deadband_mps / norm
        return (x * k, y * k, z * k)

    def sent(self, now: float, setpoint: tuple[float, float, float]) -> None:
        """The setpoint sent at `now` (the vehicle flies it from dead_s later)."""
        self._sent.append((now, setpoint))
