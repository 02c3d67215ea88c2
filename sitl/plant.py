"""Point-mass quadrotor that tracks a velocity setpoint the way PX4's velocity loop does.

Pure and deterministic: arrays in, arrays out, the time step passed in. The same model runs
inside the batch simulator (vectorised over every drone of every seed) and behind the MAVLink
SITL stub (one vehicle at a time), so the two can never disagree about the physics.

Frame: local NED (x north, y east, z down), SI units. Gravity is taken as compensated by the
hover thrust, so the model is the horizontal/vertical translational dynamics around hover:

    v_sp'  = clamp(v_sp delayed by latency_s, max_speed, max_vertical_speed)   setpoint limits
    a_c    = Kp (v_sp' - v) + I,      Kp = 1 / velocity_time_constant_s       PX4 velocity PID (P + I)
    dI/dt  = Ki (v_sp' - v)           (conditional integration: frozen while saturated)
    a_c    = tilt/acceleration limit, optional jerk limit
    dv/dt  = a_c - drag_per_s (v - w) - quadratic_drag_per_m |v - w| (v - w)
    dp/dt  = v

drag_per_s is the paper's f_i / m_i: the air-resistance coefficient over the body mass, acting
on the air-relative velocity v - w (w the local wind).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlantParams:
    """Parameters of one vehicle. Defaults are the project's nominal quadrotor."""

    velocity_time_constant_s: float = 0.25
    """1 / P gain of the velocity loop (PX4 MPC_XY_VEL_P_ACC = 1 / tau)."""
    velocity_integral_gain: float = 1.0
    """I gain of the velocity loop in 1/s^2 (PX4 MPC_XY_VEL_I_ACC analogue); 0 disables it."""
    max_acceleration_mps2: float = 5.0
    """Tilt limit expressed as the largest horizontal acceleration the vehicle commands."""
    max_vertical_acceleration_mps2: float = 4.0
    max_speed_mps: float = 8.0
    """Horizontal setpoint limit (PX4 MPC_XY_VEL_MAX)."""
    max_vertical_speed_mps: float = 3.0
    drag_per_s: float = 0.3
    quadratic_drag_per_m: float = 0.0
    latency_s: float = 0.02
    """Setpoint-to-actuation delay (link, scheduling, attitude loop)."""
    max_jerk_mps3: float | None = None
    """Rate limit on the commanded acceleration; None disables it."""

    def __post_init__(self) -> None:
        if not self.velocity_time_constant_s > 0:
            raise ValueError("velocity_time_constant_s must be > 0")
        for name in ("max_acceleration_mps2", "max_vertical_acceleration_mps2", "max_speed_mps",
                     "max_vertical_speed_mps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        for name in ("velocity_integral_gain", "drag_per_s", "quadratic_drag_per_m", "latency_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0")
        if self.max_jerk_mps3 is not None and not self.max_jerk_mps3 > 0:
            raise ValueError("max_jerk_mps3 must be > 0 or None")

    def updated(self, **changes: float | None) -> PlantParams:
        """A copy with some fields changed (unknown names raise TypeError)."""
        return replace(self, **changes)


PLANT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(PlantParams))


class PointMassPlant:
    """m vehicles stepped together. State is owned here; every step is deterministic.

    `params` holds one PlantParams per vehicle (heterogeneous swarms and seeds stacked along
    the first axis). `dt` is the physics step; latency is rounded to whole physics steps.

    The state arrays (position, velocity, integrator, acceleration, acceleration_command) are
    updated in place by step(): at a hundred vehicles a step is a few dozen tiny array
    operations, so not allocating a fresh array for each is a large share of its cost. Copy what
    you keep across a step; writing into them (ground contact, resets) is fine.
    """

    def __init__(self, params: Sequence[PlantParams], dt: float,
                 position: FloatArray | None = None, velocity: FloatArray | None = None) -> None:
        if dt <= 0:
            raise ValueError("dt must be > 0")
        self.dt = float(dt)
        self.m = len(params)
        if self.m == 0:
            raise ValueError("at least one vehicle")
        self.position = np.zeros((self.m, 3)) if position is None else np.array(position, float).reshape(self.m, 3)
        self.velocity = np.zeros((self.m, 3)) if velocity is None else np.array(velocity, float).reshape(self.m, 3)
        self.integrator = np.zeros((self.m, 3))
        self.acceleration_command = np.zeros((self.m, 3))
        self.acceleration = np.zeros((self.m, 3))
        self._delay_steps = np.zeros(self.m, dtype=np.int64)
        self._rows = np.arange(self.m)
        # Scratch for step(): two acceleration-command buffers used in turn, so the jerk limit can
        # read the previous command while the new one is written.
        self._acc_buffers = (np.zeros((self.m, 3)), np.zeros((self.m, 3)))
        self._err, self._raw, self._tmp, self._air = (np.empty((self.m, 3)) for _ in range(4))
        self._h, self._z = np.empty(self.m), np.empty(self.m)
        self._mask = np.empty((self.m, 3), dtype=bool)
        self.set_params(params)
        self._buffer = np.zeros((int(self._delay_steps.max()) + 1, self.m, 3))
        self._head = 0
        self._buffer_filled = False

    # -- parameters --------------------------------------------------------------------------
    def set_params(self, params: Sequence[PlantParams], indices: Sequence[int] | None = None) -> None:
        """Change the plant of some vehicles in flight (payload, damage); all if indices is None."""
        idx = list(range(self.m)) if indices is None else list(indices)
        if len(idx) != len(params):
            raise ValueError("one PlantParams per index")
        if not hasattr(self, "params"):
            self.params: list[PlantParams] = [PlantParams()] * self.m
        for i, p in zip(idx, params, strict=True):
            self.params[i] = p
        ps = self.params
        self._kp = np.array([1.0 / p.velocity_time_constant_s for p in ps])[:, None]
        self._ki = np.array([p.velocity_integral_gain for p in ps])[:, None]
        self._a_xy = np.array([p.max_acceleration_mps2 for p in ps])
        self._a_z = np.array([p.max_vertical_acceleration_mps2 for p in ps])
        self._neg_a_z = -self._a_z
        self._v_xy = np.array([p.max_speed_mps for p in ps])
        self._v_z = np.array([p.max_vertical_speed_mps for p in ps])
        self._neg_v_z = -self._v_z
        self._drag = np.array([p.drag_per_s for p in ps])[:, None]
        self._qdrag = np.array([p.quadratic_drag_per_m for p in ps])[:, None]
        self._any_qdrag = bool(np.any(self._qdrag > 0))
        # The per-vehicle gains repeated over the three axes: the same products, but a same-shape
        # multiply takes NumPy's fast loop where an (m, 1) x (m, 3) broadcast costs ~5x more.
        self._kp3, self._ki3, self._drag3 = (np.repeat(g, 3, axis=1) for g in (self._kp, self._ki, self._drag))
        jerk = [p.max_jerk_mps3 for p in ps]
        self._jerk = None if all(j is None for j in jerk) else np.array([np.inf if j is None else j for j in jerk])
        delay = np.array([round(p.latency_s / self.dt) for p in ps], dtype=np.int64)
        if hasattr(self, "_buffer") and int(delay.max()) + 1 > self._buffer.shape[0]:
            grown = np.repeat(self._buffer[self._head][None], int(delay.max()) + 1, axis=0)
            self._buffer, self._head = grown, 0
        self._delay_steps = delay
        # One delay for every vehicle (the usual case): the delayed setpoints are one row of the
        # ring buffer, read as a view instead of a gather.
        self._uniform_delay: int | None = int(delay[0]) if bool(np.all(delay == delay[0])) else None

    # -- dynamics ----------------------------------------------------------------------------
    def limit_setpoint(self, v_sp: FloatArray) -> FloatArray:
        """PX4-style setpoint limits: horizontal speed norm and vertical speed, NaN -> hold (0)."""
        # A finite sum means every entry is finite (NaN and inf propagate): skip the masking then.
        v = v_sp if np.isfinite(np.sum(v_sp)) else np.where(np.isfinite(v_sp), v_sp, 0.0)
        h = np.hypot(v[:, 0], v[:, 1])
        scale = np.minimum(1.0, self._v_xy / np.maximum(h, 1e-12))
        out = np.empty_like(v)
        out[:, 0] = v[:, 0] * scale
        out[:, 1] = v[:, 1] * scale
        # min(max(·)) is np.clip element for element, without np.clip's Python-level wrapper.
        np.minimum(np.maximum(v[:, 2], self._neg_v_z), self._v_z, out=out[:, 2])
        return out

    def step(self, velocity_setpoint: FloatArray, wind: FloatArray, substeps: int = 1) -> None:
        """Advance every vehicle by substeps·dt under a velocity setpoint (m, 3) and local wind (m, 3),
        both held constant over the substeps (zero-order hold, as a 50 Hz setpoint is in PX4)."""
        # Every operation below is the model's formula in the same order as written in the module
        # docstring, only computed into preallocated arrays (the batch simulator's outputs are
        # pinned bit for bit by tests/sim/test_batch_identical.py).
        dt = self.dt
        sp = self.limit_setpoint(np.asarray(velocity_setpoint, float).reshape(self.m, 3))
        wind = np.asarray(wind, float).reshape(self.m, 3)
        buf = self._buffer
        n_buf = buf.shape[0]
        if not self._buffer_filled:
            # Before the first command the vehicle has held its initial setpoint (zero velocity).
            buf[:] = 0.0
            self._buffer_filled = True
        kp, ki, drag = self._kp3, self._ki3, self._drag3
        v, p, integ, accel = self.velocity, self.position, self.integrator, self.acceleration
        err, raw, tmp, air, mask = self._err, self._raw, self._tmp, self._air, self._mask
        uniform = self._uniform_delay
        for _ in range(substeps):
            # Latency: a ring buffer of past setpoints, read per vehicle at its own delay.
            self._head = (self._head + 1) % n_buf
            buf[self._head] = sp
            if n_buf == 1:
                delayed = sp
            elif uniform is not None:
                delayed = buf[(self._head - uniform) % n_buf]
            else:
                delayed = buf[(self._head - self._delay_steps) % n_buf, self._rows]
            np.subtract(delayed, v, out=err)
            np.multiply(kp, err, out=raw)
            raw += integ
            a0, a1 = self._acc_buffers
            acc = self._limit_acceleration(raw, out=a1 if self.acceleration_command is a0 else a0)
            if self._jerk is not None:
                dj = (self._jerk * dt)[:, None]
                prev = self.acceleration_command
                acc = self._limit_acceleration(prev + np.minimum(np.maximum(acc - prev, -dj), dj), out=acc)
            # Conditional integration (anti-windup): integrate only on axes the limiter left alone.
            # Adding only where the mask holds equals adding np.where(mask, ·, 0.0): the integrator
            # is never -0.0 (it starts at +0.0 and a sum is -0.0 only if both terms are).
            np.subtract(acc, raw, out=tmp)
            np.abs(tmp, out=tmp)
            np.less(tmp, 1e-9, out=mask)
            np.multiply(ki, err, out=tmp)
            tmp *= dt
            np.add(integ, tmp, out=integ, where=mask)
            self.acceleration_command = acc
            np.subtract(v, wind, out=air)
            np.multiply(drag, air, out=tmp)
            if self._any_qdrag:
                tmp += self._qdrag * np.linalg.norm(air, axis=1, keepdims=True) * air
            np.subtract(acc, tmp, out=accel)
            np.multiply(accel, dt, out=tmp)
            v += tmp
            np.multiply(v, dt, out=tmp)
            p += tmp

    def _limit_acceleration(self, a: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """Tilt limit on the horizontal norm, clamp on the vertical; into `out` (not `a`) if given."""
        h = np.hypot(a[:, 0], a[:, 1], out=self._h)
        np.maximum(h, 1e-12, out=h)
        np.divide(self._a_xy, h, out=h)
        np.minimum(1.0, h, out=h)
        out = np.multiply(a, h[:, None], out=out)
        z = np.maximum(a[:, 2], self._neg_a_z, out=self._z)
        np.minimum(z, self._a_z, out=out[:, 2])
        return out

    def reset_integrators(self, indices: Sequence[int] | None = None) -> None:
        """What PX4 does on a mode switch into a velocity-controlled mode."""
        if indices is None:
            self.integrator[:] = 0.0
        else:
            self.integrator[list(indices)] = 0.0
