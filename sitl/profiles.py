"""PX4's setpoint generators for auto takeoff, landing and Return, as one stub vehicle runs them.

Pure and deterministic: each profile is stepped with the sim time and the vehicle's local NED
state, and returns the velocity setpoint (NED, m/s; + down) that PX4's position controller hands
its velocity loop, which the shared plant (sitl/plant.py) then tracks. Parameters are read through
`p(name)` from the vehicle's ParamStore (sitl/params.py).

What PX4 does, measured on PX4 SITL + SIH (POSITION_TARGET_LOCAL_NED beside SIH's ground truth;
docs/sitl.md, "What the stub implements of PX4"):

* takeoff: nothing for COM_SPOOLUP_TIME after arming; then the climb-rate limit ramps from
  -g / MPC_Z_VEL_P_ACC (no thrust) to MPC_Z_VEL_MAX_UP over MPC_TKO_RAMP_T while the trajectory's
  climb rate starts at a 0.7 m/s descent and grows at MPC_TKO_SPEED / MPC_TKO_RAMP_T to
  MPC_TKO_SPEED, jerk-limited (MPC_JERK_AUTO), and brakes for the target altitude. PX4 pins the
  trajectory's altitude to the vehicle's (no position feedback) below MPC_LAND_ALT1; the stub does
  so at every height (above it PX4 closes the last metres more slowly). The vehicle leaves the
  ground when PX4's vertical velocity loop, which integrated the negative part of the ramp, asks
  for more than hover thrust (~3.9 s after arming at the defaults), and flies off with that
  integrator still negative.
* landing: the descent rate is interpolated between MPC_LAND_SPEED at MPC_LAND_ALT2 and
  MPC_Z_VEL_MAX_DN at MPC_LAND_ALT1, MPC_LAND_CRWL below MPC_LAND_ALT3 (SIH has a range finder),
  smoothed with MPC_ACC_DOWN_MAX and MPC_JERK_AUTO, and the trajectory's altitude is tracked with
  MPC_Z_P.
* Return (RTL_TYPE 0, no mission): within RTL_MIN_DIST of home PX4 lands there at once ("RTL:
  land at destination"), flying home while it descends; farther out it climbs to RTL_RETURN_ALT,
  flies home and lands (RTL_LAND_DELAY 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

G = 9.80665

Params = Callable[[str], float]
Vec3 = tuple[float, float, float]

PX4_Z_VEL_P_ACC = 4.0
PX4_Z_VEL_I_ACC = 2.0
"""PX4's default vertical velocity gains (MPC_Z_VEL_P_ACC, MPC_Z_VEL_I_ACC). On the ground they
decide when the takeoff ramp's thrust exceeds the weight; from liftoff the plant is the loop."""

GROUND_TRAJECTORY_DESCENT_MPS = 0.7
"""The descent rate PX4 resets its auto trajectory to while the vehicle is on the ground."""

TAKEOFF_DETECT_ACCEL_MPS2 = -(1.0 - 0.3 / 0.5) * G
"""PX4's land detector sees a takeoff once the thrust exceeds LNDMC_LOW_T_THR (0.3) at a hover
thrust MPC_THR_HOVER of 0.5: an acceleration setpoint above -0.4 g."""


def braking_speed(distance_m: float, accel: float, jerk: float) -> float:
    """Largest speed (>= 0) from which a stop within distance_m is possible under accel and jerk
    limits: the root of d = v^2 / (2a) + v a / (2j), as PX4's trajectory computes it."""
    if distance_m <= 0.0:
        return 0.0
    k = accel * accel / jerk
    return 0.5 * (-k + math.sqrt(k * k + 8.0 * accel * distance_m))


@dataclass
class Axis:
    """One axis of a trajectory: position, velocity and acceleration, moved towards a target
    velocity with an acceleration and a jerk limit (the acceleration reaches zero as the velocity
    reaches its target)."""

    p: float
    v: float
    a: float = 0.0

    def track(self, v_target: float, accel: float, jerk: float, dt: float) -> None:
        dv = v_target - self.v
        a_want = math.copysign(min(accel, math.sqrt(2.0 * jerk * abs(dv))), dv)
        step = jerk * dt
        self.a += max(-step, min(step, a_want - self.a))
        v = self.v + self.a * dt
        if (v_target - v) * dv < 0.0:  # never step past the target
            v, self.a = v_target, 0.0
        self.p += 0.5 * (self.v + v) * dt
        self.v = v


class TakeoffProfile:
    """PX4's auto takeoff to `target_z` (local NED). `on_ground`: the vehicle is landed and takes the
    spool-up and ramp first; otherwise (a takeoff command in the air) the climb starts at once."""

    def __init__(self, p: Params, t_ready: float, z: float, vz: float, target_z: float, on_ground: bool) -> None:
        self.p = p
        self.t_ready = t_ready
        """When the spool-up is over and PX4 may start the ramp."""
        self.target_z = target_z
        self.on_ground = on_ground
        self.lifted = not on_ground
        """True once the thrust exceeds the weight (or the takeoff started in the air)."""
        self.detected = not on_ground
        """True once PX4's land detector would report the takeoff (landed state TAKEOFF)."""
        self.traj = Axis(z, GROUND_TRAJECTORY_DESCENT_MPS if on_ground else vz)
        self._ground_integral = 0.0
        self._lift_t = -math.inf
        self._last_t: float | None = None

    def _up_limit(self, t: float) -> float:
        """The climb-rate limit PX4's takeoff ramp sets (m/s up; negative: it forces a descent)."""
        if not self.on_ground:
            return math.inf
        ramp_t = self.p("MPC_TKO_RAMP_T")
        v0 = -G / PX4_Z_VEL_P_ACC
        frac = 1.0 if ramp_t <= 0 else min(1.0, max(0.0, (t - self.t_ready) / ramp_t))
        return v0 + frac * (self.p("MPC_Z_VEL_MAX_UP") - v0)

    def step(self, t: float, z: float) -> float | None:
        """The vertical velocity setpoint (NED) at sim time t, or None while PX4 keeps the motors idle
        or the thrust has not yet lifted the vehicle (it stays on the ground)."""
        dt = 0.0 if self._last_t is None else max(0.0, t - self._last_t)
        self._last_t = t
        if t < self.t_ready:
            return None
        p = self.p
        jerk = p("MPC_JERK_AUTO")
        accel = min(p("MPC_ACC_UP_MAX"), p("MPC_TKO_SPEED") / max(p("MPC_TKO_RAMP_T"), 1e-3))
        distance = z - self.target_z  # metres still to climb
        climb = math.copysign(min(p("MPC_TKO_SPEED"), braking_speed(abs(distance), accel, jerk)), distance)
        self.traj.track(-climb, accel, jerk, dt)
        v_up = -self.traj.v
        v_up = min(v_up, self._up_limit(t))
        if not self.lifted:
            # PX4's vertical velocity loop on the ground: the vehicle sits while P v + I asks for
            # less than hover thrust; the integrator stops while the thrust is at zero.
            accel_sp = PX4_Z_VEL_P_ACC * v_up + self._ground_integral
            if accel_sp > -G:
                self._ground_integral += PX4_Z_VEL_I_ACC * v_up * dt
            self.detected = self.detected or accel_sp > TAKEOFF_DETECT_ACCEL_MPS2
            if accel_sp <= 0.0:
                return None
            self.lifted = True
            self._lift_t = t
        # PX4 lifts off with that integrator still negative and unwinds it in flight; the plant's
        # own integrator starts at zero, so the setpoint carries it: an offset c with
        # Kp c + Ki \int c = I(liftoff), i.e. c = I/Kp e^{-(Ki/Kp) t} (exact for PX4's default gains).
        carry = self._ground_integral / PX4_Z_VEL_P_ACC
        v_up += carry * math.exp(-PX4_Z_VEL_I_ACC / PX4_Z_VEL_P_ACC * (t - self._lift_t))
        return -v_up


class LandingProfile:
    """PX4's auto land from the vehicle's state at the command (local NED, ground at z = 0)."""

    def __init__(self, p: Params, z: float, vz: float) -> None:
        self.p = p
        self.traj = Axis(z, vz)
        self._last_t: float | None = None

    def descent_rate(self, height: float) -> float:
        """The descent rate PX4 aims for at this height above the ground (m/s, + down)."""
        p = self.p
        if height <= p("MPC_LAND_ALT3"):
            return p("MPC_LAND_CRWL")
        alt1, alt2 = p("MPC_LAND_ALT1"), p("MPC_LAND_ALT2")
        slow, fast = p("MPC_LAND_SPEED"), p("MPC_Z_VEL_MAX_DN")
        if height >= alt1:
            return fast
        if height <= alt2 or alt1 <= alt2:
            return slow
        return slow + (fast - slow) * (height - alt2) / (alt1 - alt2)

    def step(self, t: float, z: float) -> float:
        dt = 0.0 if self._last_t is None else max(0.0, t - self._last_t)
        self._last_t = t
        p = self.p
        self.traj.track(self.descent_rate(-z), p("MPC_ACC_DOWN_MAX"), p("MPC_JERK_AUTO"), dt)
        vz = self.traj.v + p("MPC_Z_P") * (self.traj.p - z)
        return min(max(vz, -p("MPC_Z_VEL_MAX_UP")), 1.2 * p("MPC_Z_V_AUTO_DN"))


def track_position(p: Params, pos: Vec3, tgt: Vec3, max_h: float) -> Vec3:
    """PX4's position P loop: velocity = gain * error (MPC_XY_P, MPC_Z_P), horizontally capped at
    max_h, vertically at MPC_Z_VEL_MAX_UP / _DN."""
    kxy, kz = p("MPC_XY_P"), p("MPC_Z_P")
    vx, vy = kxy * (tgt[0] - pos[0]), kxy * (tgt[1] - pos[1])
    h = math.hypot(vx, vy)
    if h > max_h:
        vx, vy = vx * max_h / h, vy * max_h / h
    vz = min(max(kz * (tgt[2] - pos[2]), -p("MPC_Z_VEL_MAX_UP")), p("MPC_Z_VEL_MAX_DN"))
    return (vx, vy, vz)


class ReturnProfile:
    """PX4's Return to home (local NED origin, on the ground) from `pos`. `events` collects what PX4
    says ("RTL: ..."); `landing` is True from the land phase on (landed state LANDING)."""

    ARRIVED_M = 1.0
    """Horizontal distance to home at which the flight home ends and the landing starts."""

    CLIMB, FLY, LAND = range(3)

    def __init__(self, p: Params, pos: Vec3, on_ground: bool) -> None:
        self.p = p
        self.events: list[str] = []
        self._landing: LandingProfile | None = None
        height = -pos[2]
        if on_ground or math.hypot(pos[0], pos[1]) < p("RTL_MIN_DIST"):
            self.phase, self.target = self.LAND, (0.0, 0.0, pos[2])
            if not on_ground:
                self.events += [f"RTL: start return at {height:.0f} m above home", "RTL: land at destination"]
        else:
            rtl_z = min(pos[2], -p("RTL_RETURN_ALT"))
            self.phase, self.target = self.CLIMB, (pos[0], pos[1], rtl_z)
            self.events.append(f"RTL: start return at {-rtl_z:.0f} m above home")

    @property
    def landing(self) -> bool:
        return self.phase == self.LAND

    def step(self, t: float, pos: Vec3, vel: Vec3) -> Vec3:
        cruise = self.p("MPC_XY_CRUISE")
        if self.phase == self.CLIMB and abs(pos[2] - self.target[2]) < 0.5:
            self.phase, self.target = self.FLY, (0.0, 0.0, self.target[2])
        if self.phase == self.FLY and math.hypot(pos[0], pos[1]) < self.ARRIVED_M:
            self.phase, self.target = self.LAND, (0.0, 0.0, pos[2])
            self.events.append("RTL: land at destination")
        if self.phase != self.LAND:
            return track_position(self.p, pos, self.target, cruise)
        if self._landing is None:
            self._landing = LandingProfile(self.p, pos[2], vel[2])
        v = track_position(self.p, pos, (0.0, 0.0, pos[2]), cruise)
        return (v[0], v[1], self._landing.step(t, pos[2]))
