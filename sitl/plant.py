"""A multicopter under PX4's velocity controller: what an offboard velocity setpoint does to the vehicle.

Pure and deterministic: arrays in, arrays out, the time step passed in. The same model runs inside
the batch simulator (vectorised over every drone of every seed) and behind the MAVLink SITL stub,
so the two can never disagree about the physics.

Frame: local NED (x north, y east, z down), SI units. Gravity is compensated by the hover thrust,
so the model is the translational dynamics around hover. Per physics step dt:

    v_sp'  = v_sp delayed by latency_s, limited like PX4's PositionControl (horizontal norm
             MPC_XY_VEL_MAX, vertical MPC_Z_VEL_MAX_UP / _DN)
    a_sp   = P (v_sp' - v̂) + I - D a                 PX4's velocity PID (MPC_*_VEL_{P,I,D}_ACC)
    a_sp   = tilt / thrust limit of a_sp           (MPC_TILTMAX_AIR, thrust range around hover)
    dI/dt  = Ki (v_sp' - v̂ - anti-windup term)      tracking anti-windup (PX4: 2/P) horizontally,
                                                   conditional integration vertically
    da/dt  = (a_sp - a) / attitude_time_constant_s  attitude (horizontal) and thrust (vertical) response
    dv/dt  = a - drag_per_s (v - w) - quadratic_drag_per_m |v - w| (v - w)
    dp/dt  = v

v̂ is the velocity PX4 controls on: its estimate, the truth plus an optional estimate error
(`step(..., velocity_error=)`, sitl/estimate.py). drag_per_s is the paper's f_i / m_i, the
air-resistance coefficient over the mass, acting on the air-relative velocity v - w.

Defaults are PX4 with its default multicopter parameters (MPC_XY_VEL_P_ACC 1.8, _I_ACC 0.4,
_D_ACC 0.2, MPC_Z_VEL_P_ACC 4, _I_ACC 2, MPC_TILTMAX_AIR 45°, MPC_THR_HOVER 0.5, MPC_THR_MIN 0.12,
MPC_XY_VEL_MAX 12, MPC_Z_VEL_MAX_UP 3 / _DN 1.5) on the airframe `ddsmc identify` fitted to PX4
SITL's SIH quadrotor (attitude response, dead time and drag; docs/sitl.md "The default plant").
`PRESETS["stiff"]` is the project's earlier, much stiffer plant (a 0.25 s velocity loop, 20 ms dead
time, no attitude lag), kept only to compare against.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

G = 9.80665
"""Standard gravity (PX4's CONSTANTS_ONE_G)."""

AntiWindup = Literal["tracking", "conditional"]


@dataclass(frozen=True)
class PlantParams:
    """One vehicle. Defaults: PX4's default multicopter gains on the SIH quadrotor airframe."""

    velocity_time_constant_s: float = 1.0 / 1.8
    """1 / horizontal velocity P gain (PX4: 1 / MPC_XY_VEL_P_ACC)."""
    velocity_integral_gain: float = 0.4
    """Horizontal velocity I gain, 1/s² (MPC_XY_VEL_I_ACC); 0 disables it."""
    velocity_derivative_gain: float = 0.2
    """Horizontal velocity D gain, s (MPC_XY_VEL_D_ACC), on the vehicle's acceleration."""
    vertical_time_constant_s: float = 0.25
    """1 / vertical velocity P gain (1 / MPC_Z_VEL_P_ACC)."""
    vertical_integral_gain: float = 2.0
    """Vertical velocity I gain, 1/s² (MPC_Z_VEL_I_ACC)."""
    max_acceleration_mps2: float = G * math.tan(math.radians(45.0))
    """Largest horizontal acceleration: the tilt limit g·tan(MPC_TILTMAX_AIR)."""
    max_vertical_acceleration_mps2: float = G * (1.0 - 0.12 / 0.5)
    """Largest vertical acceleration either way: g·(1 - MPC_THR_MIN / MPC_THR_HOVER) (the smaller
    of the up and down thrust margins)."""
    max_speed_mps: float = 12.0
    """Horizontal setpoint limit (MPC_XY_VEL_MAX)."""
    max_vertical_speed_mps: float = 3.0
    """Climb setpoint limit (MPC_Z_VEL_MAX_UP)."""
    max_descent_speed_mps: float = 1.5
    """Descent setpoint limit (MPC_Z_VEL_MAX_DN)."""
    attitude_time_constant_s: float = 0.17
    """First-order response of the horizontal acceleration to its setpoint (attitude loop)."""
    thrust_time_constant_s: float = 0.015
    """First-order response of the vertical acceleration (motors and thrust)."""
    drag_per_s: float = 0.94
    quadratic_drag_per_m: float = 0.0
    latency_s: float = 0.065
    """Setpoint-to-controller dead time (MAVLink, scheduling, estimator)."""
    anti_windup: AntiWindup = "tracking"
    """Horizontal integrator: PX4's tracking anti-windup (gain 2/P) or conditional integration."""
    max_jerk_mps3: float | None = None
    """Rate limit on the acceleration setpoint; None disables it (PX4 applies none to offboard
    velocity setpoints)."""

    def __post_init__(self) -> None:
        for name in ("velocity_time_constant_s", "vertical_time_constant_s", "max_acceleration_mps2",
                     "max_vertical_acceleration_mps2", "max_speed_mps", "max_vertical_speed_mps",
                     "max_descent_speed_mps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0")
        for name in ("velocity_integral_gain", "velocity_derivative_gain", "vertical_integral_gain",
                     "attitude_time_constant_s", "thrust_time_constant_s", "drag_per_s", "quadratic_drag_per_m",
                     "latency_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0")
        if self.anti_windup not in ("tracking", "conditional"):
            raise ValueError("anti_windup must be 'tracking' or 'conditional'")
        if self.max_jerk_mps3 is not None and not (math.isfinite(self.max_jerk_mps3) and self.max_jerk_mps3 > 0):
            raise ValueError("max_jerk_mps3 must be finite and > 0, or None")

    def updated(self, **changes: Any) -> PlantParams:
        """A copy with some fields changed (unknown names raise TypeError; __post_init__ checks values)."""
        return replace(self, **changes)


def clip_horizontal_vertical(x: FloatArray, xy_max: FloatArray | float, z_min: FloatArray | float,
                             z_max: FloatArray | float) -> FloatArray:
    """Rows of x (n, 3) with the horizontal norm scaled down to xy_max and z clipped to [z_min, z_max]."""
    h = np.hypot(x[:, 0], x[:, 1])
    scale = np.minimum(1.0, xy_max / np.maximum(h, 1e-12))
    out = np.empty_like(x)
    out[:, 0] = x[:, 0] * scale
    out[:, 1] = x[:, 1] * scale
    out[:, 2] = np.minimum(np.maximum(x[:, 2], z_min), z_max)
    return out


PLANT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(PlantParams))

PRESETS: dict[str, PlantParams] = {
    "px4": PlantParams(),
    # The earlier nominal plant: a P/I velocity loop four times stiffer than PX4's, no attitude lag,
    # 20 ms dead time, 5 m/s² acceleration limit. Only for comparison with figures measured on it.
    "stiff": PlantParams(velocity_time_constant_s=0.25, velocity_integral_gain=1.0, velocity_derivative_gain=0.0,
                         vertical_time_constant_s=0.25, vertical_integral_gain=1.0, max_acceleration_mps2=5.0,
                         max_vertical_acceleration_mps2=4.0, max_speed_mps=8.0, max_vertical_speed_mps=3.0,
                         max_descent_speed_mps=3.0, attitude_time_constant_s=0.0, thrust_time_constant_s=0.0,
                         drag_per_s=0.3, latency_s=0.02, anti_windup="conditional"),
}
"""Named plants a scenario can start from (`plant: {preset: stiff}`)."""


class PointMassPlant:
    """m vehicles stepped together. State is owned here; every step is deterministic.

    `params` holds one PlantParams per vehicle (heterogeneous swarms and seeds stacked along the
    first axis). `dt` is the physics step; latency is rounded to whole physics steps.

    State arrays (position, velocity, integrator, acceleration, acceleration_command) are updated in
    place by step(). Copy what you keep across a step; writing into them (ground contact, resets)
    is fine. `acceleration` is dv/dt of the last step, `acceleration_command` PX4's limited
    acceleration setpoint, `thrust_acceleration` the acceleration the attitude and thrust produce.
    """

    def __init__(self, params: Sequence[PlantParams], dt: float,
                 position: FloatArray | None = None, velocity: FloatArray | None = None) -> None:
        if not dt > 0:
            raise ValueError("dt must be > 0")
        self.dt = float(dt)
        self.m = len(params)
        if self.m == 0:
            raise ValueError("at least one vehicle")
        m = self.m
        self.position = np.zeros((m, 3)) if position is None else np.array(position, float).reshape(m, 3)
        self.velocity = np.zeros((m, 3)) if velocity is None else np.array(velocity, float).reshape(m, 3)
        self.integrator = np.zeros((m, 3))
        self.acceleration_command = np.zeros((m, 3))
        self.thrust_acceleration = np.zeros((m, 3))
        self.acceleration = np.zeros((m, 3))
        self.params: list[PlantParams] = list(params)
        self._rows = np.arange(m)
        self._buffer = np.zeros((1, m, 3))
        self._head = 0
        self._apply_params()

    # -- parameters --------------------------------------------------------------------------
    def set_params(self, params: Sequence[PlantParams], indices: Sequence[int] | None = None) -> None:
        """Change the plant of some vehicles in flight (payload, damage); all if indices is None."""
        idx = list(range(self.m)) if indices is None else list(indices)
        if len(idx) != len(params):
            raise ValueError("one PlantParams per index")
        for i, p in zip(idx, params, strict=True):
            self.params[i] = p
        self._apply_params()

    def _apply_params(self) -> None:
        ps, dt = self.params, self.dt

        def col(values: list[float]) -> FloatArray:
            return np.array(values, float)[:, None]

        kp_xy = col([1.0 / p.velocity_time_constant_s for p in ps])
        kp_z = col([1.0 / p.vertical_time_constant_s for p in ps])
        self._kp = np.hstack([kp_xy, kp_xy, kp_z])
        self._ki = np.hstack([col([p.velocity_integral_gain for p in ps])] * 2 + [col([p.vertical_integral_gain
                                                                                     for p in ps])])
        self._kd = np.hstack([col([p.velocity_derivative_gain for p in ps])] * 2 + [np.zeros((self.m, 1))])
        # PX4's tracking anti-windup gain 2/P on the horizontal axes (0 where conditional integration).
        self._arw = np.where(np.array([p.anti_windup == "tracking" for p in ps]), 2.0 * kp_xy[:, 0] ** -1, 0.0)
        self._conditional = np.array([p.anti_windup == "conditional" for p in ps])
        self._a_xy = np.array([p.max_acceleration_mps2 for p in ps])
        self._a_z = np.array([p.max_vertical_acceleration_mps2 for p in ps])
        self._v_xy = np.array([p.max_speed_mps for p in ps])
        self._v_up = np.array([p.max_vertical_speed_mps for p in ps])
        self._v_dn = np.array([p.max_descent_speed_mps for p in ps])
        # Exact discretisation of the first-order responses: a += (1 - e^{-dt/τ}) (a_sp - a); τ = 0 is instant.
        def gain(tau: float) -> float:
            return 1.0 if tau <= 0 else -math.expm1(-dt / tau)

        self._lag = np.hstack([col([gain(p.attitude_time_constant_s) for p in ps])] * 2
                              + [col([gain(p.thrust_time_constant_s) for p in ps])])
        self._drag = col([p.drag_per_s for p in ps])
        self._qdrag = col([p.quadratic_drag_per_m for p in ps])
        self._any_qdrag = bool(np.any(self._qdrag > 0))
        jerk = [p.max_jerk_mps3 for p in ps]
        self._jerk = None if all(j is None for j in jerk) else np.array([np.inf if j is None else j for j in jerk])
        delay = np.array([round(p.latency_s / dt) for p in ps], dtype=np.int64)
        need = int(delay.max()) + 1
        if need > self._buffer.shape[0]:
            # Grown in flight: the vehicle has held the newest setpoint for the added history.
            self._buffer = np.repeat(self._buffer[self._head][None], need, axis=0)
            self._head = 0
        self._delay = delay

    # -- dynamics ----------------------------------------------------------------------------
    def limit_setpoint(self, v_sp: FloatArray) -> FloatArray:
        """PX4's setpoint limits: horizontal speed norm, climb and descent speed; NaN -> hold (0)."""
        v = np.where(np.isfinite(v_sp), v_sp, 0.0)
        return clip_horizontal_vertical(v, self._v_xy, -self._v_up, self._v_dn)

    def step(self, velocity_setpoint: FloatArray, wind: FloatArray, substeps: int = 1,
             velocity_error: FloatArray | None = None) -> None:
        """Advance every vehicle by substeps·dt under a velocity setpoint (m, 3) and local wind (m, 3),
        both held over the substeps (zero-order hold, as a 50 Hz setpoint is in PX4).

        `velocity_error` (m, 3): the error of the velocity estimate PX4's controller acts on (v̂ = v + error);
        None: PX4 controls the true velocity."""
        dt = self.dt
        sp_in = np.asarray(velocity_setpoint, float).reshape(self.m, 3)
        wind = np.asarray(wind, float).reshape(self.m, 3)
        v, p, integ = self.velocity, self.position, self.integrator
        n_buf = self._buffer.shape[0]
        for _ in range(substeps):
            self._head = (self._head + 1) % n_buf
            self._buffer[self._head] = sp_in
            delayed = self._buffer[(self._head - self._delay) % n_buf, self._rows]
            sp = self.limit_setpoint(delayed)
            v_hat = v if velocity_error is None else v + velocity_error
            err = sp - v_hat
            raw = self._kp * err + integ - self._kd * self.acceleration
            acc = self._limit_acceleration(raw)
            if self._jerk is not None:
                dj = (self._jerk * dt)[:, None]
                prev = self.acceleration_command
                acc = self._limit_acceleration(prev + np.clip(acc - prev, -dj, dj))
            # Anti-windup. Horizontal: PX4's tracking term, err - (2/P)(a_sp - a_limited), or (conditional)
            # no integration on an axis the limiter changed. Vertical: conditional, as PX4.
            cut = np.abs(acc - raw) > 1e-9
            grow = err.copy()
            grow[:, :2] -= self._arw[:, None] * (raw[:, :2] - acc[:, :2])
            grow[:, :2] = np.where(self._conditional[:, None] & cut[:, :2], 0.0, grow[:, :2])
            grow[:, 2] = np.where(cut[:, 2], 0.0, grow[:, 2])
            integ += self._ki * grow * dt
            np.minimum(np.maximum(integ[:, 2], -G), G, out=integ[:, 2])
            self.acceleration_command = acc
            self.thrust_acceleration += self._lag * (acc - self.thrust_acceleration)
            air = v - wind
            drag = self._drag * air
            if self._any_qdrag:
                drag = drag + self._qdrag * np.linalg.norm(air, axis=1, keepdims=True) * air
            self.acceleration = self.thrust_acceleration - drag
            v += self.acceleration * dt
            p += v * dt

    def _limit_acceleration(self, a: FloatArray) -> FloatArray:
        """Tilt limit on the horizontal norm, thrust limit on the vertical."""
        return clip_horizontal_vertical(a, self._a_xy, -self._a_z, self._a_z)

    def reset_integrators(self, indices: Sequence[int] | None = None) -> None:
        """What PX4 does on a mode switch into a velocity-controlled mode."""
        if indices is None:
            self.integrator[:] = 0.0
        else:
            self.integrator[list(indices)] = 0.0

    def hold_still(self, rows: FloatArray) -> None:
        """Vehicles idle on the ground (rows: bool mask): no motion, no controller state."""
        for a in (self.velocity, self.acceleration, self.acceleration_command, self.thrust_acceleration,
                  self.integrator):
            a[rows] = 0.0
