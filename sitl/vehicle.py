"""One PX4-like vehicle: a pure mode/offboard/failsafe state machine plus a thin MAVLink shell.

`VehicleCore` knows nothing about sockets or MAVLink framing: it takes commands, setpoints and
the plant state (local NED tuples, sim time in seconds) and returns MAV_RESULT codes and the
velocity setpoint the shared plant (sitl/plant.py) should track. It is what tests exercise
without any I/O, and what decides every behaviour MAVSDK can observe: modes, arming, landed
state, offboard entry/loss, land and auto-disarm.

`VehicleLink` is the MAVLink 2 shell around one core (pymavlink encodes and parses every byte):
it owns the vehicle's UDP endpoint, answers the command/parameter/timesync protocols, schedules
telemetry streams at rates MAVSDK can change, and applies the telemetry/link fault hooks.
The launcher (sitl/launcher.py) owns the physics and steps every vehicle's plant row at once.

PX4 behaviour copied here (numbers are PX4 defaults; see docs/sitl.md for what differs):
* heartbeat: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, custom_mode = (sub << 24) | (main << 16);
  on the ground and disarmed PX4 reports AUTO/LOITER ("Hold"), so do we.
* takeoff climbs to MIS_TAKEOFF_ALT (or param7 AMSL) at MPC_TKO_SPEED, then AUTO/LOITER.
* land descends with PX4's altitude-dependent speed (MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1,
  MPC_LAND_SPEED below MPC_LAND_ALT2), detects touchdown, disarms after COM_DISARM_LAND.
* offboard needs a live setpoint stream (newer than COM_OF_LOSS_T) to be entered; when the
  stream stops for COM_OF_LOSS_T the vehicle falls back to Hold and says so (STATUSTEXT), so a
  dead agent never leaves a drone flying at its last velocity.
* an armed vehicle that never takes off disarms after COM_DISARM_PRFLT.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum, IntEnum
from typing import ClassVar

from pymavlink.dialects.v20 import common as mavlink

from sitl.geo import Geodetic, TangentPlane

log = logging.getLogger("sitl.vehicle")

Vec3 = tuple[float, float, float]

# -- MAVLink constants we use by name (values from the common dialect) -------------------------
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = mavlink.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = mavlink.MAV_RESULT_FAILED

FORCE_DISARM_MAGIC = 21196.0
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces a disarm in the air (PX4, MAVSDK kill())."""


class LandedState(IntEnum):
    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class FlightMode(Enum):
    """PX4 (main mode, sub mode) pairs; custom_mode packs them as (sub << 24) | (main << 16)."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)  # AUTO_LOITER
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    OFFBOARD = (6, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (sub << 24) | (main << 16)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> FlightMode | None:
        for m in cls:
            if m.value == (main, sub):
                return m
        # PX4 accepts DO_SET_MODE with sub 0 for non-AUTO main modes only.
        return None


AUTO_MODES = frozenset({FlightMode.TAKEOFF, FlightMode.HOLD, FlightMode.MISSION, FlightMode.RTL,
                        FlightMode.LAND})

# PARAM types
PARAM_INT32 = mavlink.MAV_PARAM_TYPE_INT32
PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

DEFAULT_PARAMS: dict[str, tuple[float, int]] = {
    # name: (default, MAV_PARAM_TYPE). Only parameters the stub honours, plus identity ones MAVSDK
    # or agents may read. Values are PX4's defaults.
    "MIS_TAKEOFF_ALT": (2.5, PARAM_REAL32),
    "MPC_TKO_SPEED": (1.5, PARAM_REAL32),
    "MPC_TKO_RAMP_T": (3.0, PARAM_REAL32),
    "MPC_LAND_SPEED": (0.7, PARAM_REAL32),
    "MPC_LAND_ALT1": (10.0, PARAM_REAL32),
    "MPC_LAND_ALT2": (5.0, PARAM_REAL32),
    "MPC_Z_VEL_MAX_DN": (1.5, PARAM_REAL32),
    "MPC_Z_VEL_MAX_UP": (3.0, PARAM_REAL32),
    "MPC_XY_CRUISE": (5.0, PARAM_REAL32),
    "MPC_XY_P": (0.95, PARAM_REAL32),
    "MPC_Z_P": (1.0, PARAM_REAL32),
    "COM_OF_LOSS_T": (1.0, PARAM_REAL32),
    "COM_OBL_RC_ACT": (0.0, PARAM_INT32),
    "COM_DISARM_LAND": (2.0, PARAM_REAL32),
    "COM_DISARM_PRFLT": (10.0, PARAM_REAL32),
    "NAV_DLL_ACT": (0.0, PARAM_INT32),
    "RTL_RETURN_ALT": (30.0, PARAM_REAL32),
    "MAV_SYS_ID": (1.0, PARAM_INT32),
    "MAV_TYPE": (2.0, PARAM_INT32),
    "SYS_AUTOSTART": (10040.0, PARAM_INT32),
}


@dataclass
class OffboardSetpoint:
    position: Vec3 | None
    velocity: Vec3 | None
    t: float


def _finite3(v: Vec3) -> bool:
    return all(math.isfinite(c) for c in v)


class VehicleCore:
    """PX4's commander/navigator/position-controller behaviour, reduced to what MAVSDK sees.

    Pure: every method takes the sim time `t` and the local NED state, so it is deterministic and
    testable without sockets. `events` collects (severity, text) for STATUSTEXT.
    """

    LIFTOFF_HEIGHT_M = 0.15
    TOUCHDOWN_HEIGHT_M = 0.05
    TOUCHDOWN_CONFIRM_S = 0.3
    """PX4's land detector needs its conditions to hold for a while before declaring 'landed'."""
    ACCEPTANCE_RADIUS_M = 0.15

    def __init__(self, sysid: int = 1, params: dict[str, float] | None = None) -> None:
        self.sysid = sysid
        self.params: dict[str, list[float | int]] = {k: [v, t] for k, (v, t) in DEFAULT_PARAMS.items()}
        self.params["MAV_SYS_ID"][0] = float(sysid)
        for k, v in (params or {}).items():
            self.set_param(k, v)
        self.armed = False
        self.mode = FlightMode.HOLD
        self.landed = True
        self.failsafe = False
        self.failsafe_t: float | None = None
        """Sim time the last offboard-loss failsafe fired (what MAVSDK learns a HEARTBEAT later)."""
        self.position_valid = True
        """False when the estimator has no position (fault hook): arming is then refused."""
        self.target: Vec3 | None = None
        """Position target of HOLD/TAKEOFF/LAND/RTL (local NED)."""
        self.offboard_sp: OffboardSetpoint | None = None
        self.events: list[tuple[int, str]] = []
        self._armed_at = 0.0
        self._has_flown = False
        self._ground_since: float | None = None
        self._landed_since: float | None = None
        self._rtl_phase = 0
        self._hold_speed = math.inf
        self._takeoff_t = 0.0

    # -- parameters --------------------------------------------------------------------------
    def p(self, name: str) -> float:
        return float(self.params[name][0])

    def set_param(self, name: str, value: float) -> bool:
        if name not in self.params:
            return False
        if self.params[name][1] == PARAM_INT32:
            value = float(int(value))
        self.params[name][0] = float(value)
        return True

    # -- derived outputs ---------------------------------------------------------------------
    @property
    def landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode is FlightMode.LAND or (self.mode is FlightMode.RTL and self._rtl_phase == 2):
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def base_mode(self) -> int:
        # What PX4's heartbeat carries: CUSTOM_MODE_ENABLED always, STABILIZE|GUIDED for
        # position-controlled modes, AUTO for navigator modes, SAFETY_ARMED when armed.
        bm = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode in AUTO_MODES:
            bm |= (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                   | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
        elif self.mode is FlightMode.OFFBOARD:
            bm |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            bm |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return bm

    @property
    def system_status(self) -> int:
        if self.failsafe and self.armed:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY

    def _say(self, severity: int, text: str) -> None:
        self.events.append((severity, text))
        log.info("vehicle %d: %s", self.sysid, text)

    # -- mode changes ------------------------------------------------------------------------
    def _enter(self, mode: FlightMode, pos: Vec3, target: Vec3 | None = None) -> None:
        if mode is not self.mode:
            log.info("vehicle %d: mode %s -> %s", self.sysid, self.mode.name, mode.name)
        self.mode = mode
        self.target = pos if target is None else target
        self._hold_speed = math.inf
        if mode is FlightMode.RTL:
            self._rtl_phase = 0
        if mode is not FlightMode.OFFBOARD:
            self.failsafe = self.failsafe and mode in (FlightMode.HOLD, FlightMode.RTL, FlightMode.LAND)

    def offboard_signal_ok(self, t: float) -> bool:
        sp = self.offboard_sp
        return sp is not None and (t - sp.t) <= self.p("COM_OF_LOSS_T")

    # -- inputs ------------------------------------------------------------------------------
    def command(self, t: float, cmd: int, p: tuple[float, ...], pos: Vec3) -> int:
        """Execute one COMMAND_LONG/INT (params p1..p7); returns the MAV_RESULT to ACK."""
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(t, p[0], p[1], pos)
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            alt_amsl = p[6]
            # param7 is AMSL; NaN means "use MIS_TAKEOFF_ALT above home" (what MAVSDK sends).
            rel = self.p("MIS_TAKEOFF_ALT") if not math.isfinite(alt_amsl) else alt_amsl - self.home_alt
            if not rel > 0:
                return MAV_RESULT_DENIED
            self._enter(FlightMode.TAKEOFF, pos, (pos[0], pos[1], -rel))
            self._takeoff_t = t
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            self._enter(FlightMode.LAND, pos)
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._enter(FlightMode.RTL, pos)
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            self._enter(FlightMode.HOLD, pos)
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            return self._set_mode(t, p, pos)
        return MAV_RESULT_UNSUPPORTED

    home_alt = 0.0
    """Home altitude AMSL; set by the shell, needed to interpret absolute takeoff altitudes."""

    def reposition(self, target: Vec3, speed: float) -> int:
        """DO_REPOSITION (MAVSDK goto_location): PX4 switches to Hold with a new target."""
        if not self.armed or self.landed:
            return MAV_RESULT_DENIED
        self._enter(FlightMode.HOLD, target, target)
        self._hold_speed = speed if speed > 0 else self.p("MPC_XY_CRUISE")
        return MAV_RESULT_ACCEPTED

    def _arm_disarm(self, t: float, p1: float, p2: float, pos: Vec3) -> int:
        if p1 == 1.0:
            if self.armed:
                return MAV_RESULT_ACCEPTED
            if not self.position_valid:
                self._say(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: no valid position")
                return MAV_RESULT_DENIED
            if not self.landed and p2 != FORCE_DISARM_MAGIC:
                return MAV_RESULT_DENIED
            if self.mode is FlightMode.OFFBOARD and not self.offboard_signal_ok(t):
                self._say(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: offboard signal lost")
                return MAV_RESULT_DENIED
            self.armed = True
            self._armed_at = t
            self._has_flown = False
            self.failsafe = False
            self._say(mavlink.MAV_SEVERITY_INFO, "Armed by external command")
            return MAV_RESULT_ACCEPTED
        if p1 == 0.0:
            if not self.armed:
                return MAV_RESULT_ACCEPTED
            if not self.landed and p2 != FORCE_DISARM_MAGIC:
                self._say(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
                return MAV_RESULT_DENIED
            self._disarm("Disarmed by external command", pos)
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_DENIED

    def _disarm(self, why: str, pos: Vec3) -> None:
        self.armed = False
        self._say(mavlink.MAV_SEVERITY_INFO, why)
        if self.mode is FlightMode.OFFBOARD:
            self._enter(FlightMode.HOLD, pos)

    def _set_mode(self, t: float, p: tuple[float, ...], pos: Vec3) -> int:
        if not all(math.isfinite(x) and abs(x) < 2**31 for x in p[:3]):
            return MAV_RESULT_DENIED  # found by hypothesis: int(inf) would raise
        if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MAV_RESULT_UNSUPPORTED
        mode = FlightMode.from_main_sub(int(p[1]), int(p[2]))
        if mode is None:
            return MAV_RESULT_UNSUPPORTED
        if mode is self.mode:
            return MAV_RESULT_ACCEPTED
        if mode is FlightMode.OFFBOARD:
            if not self.offboard_signal_ok(t):
                self._say(mavlink.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
                return MAV_RESULT_TEMPORARILY_REJECTED
            self.failsafe = False
            self._enter(FlightMode.OFFBOARD, pos)
            return MAV_RESULT_ACCEPTED
        if mode in (FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.MISSION):
            # No RC and no mission in the stub: PX4 without RC refuses manual modes as well.
            self._say(mavlink.MAV_SEVERITY_CRITICAL, f"Switching to {mode.name} is currently not available")
            return MAV_RESULT_TEMPORARILY_REJECTED
        if mode is FlightMode.TAKEOFF:
            return self.command(t, mavlink.MAV_CMD_NAV_TAKEOFF, (math.nan,) * 7, pos)
        self._enter(mode, pos)
        return MAV_RESULT_ACCEPTED

    def setpoint(self, t: float, position: Vec3 | None, velocity: Vec3 | None) -> bool:
        """An offboard setpoint (local NED). Either part may be None (ignored by type_mask)."""
        if position is not None and not _finite3(position):
            position = None
        if velocity is not None:
            # PX4 treats a NaN velocity component as "not controlled"; we hold it at zero.
            velocity = tuple(c if math.isfinite(c) else 0.0 for c in velocity)  # type: ignore[assignment]
        if position is None and velocity is None:
            return False
        self.offboard_sp = OffboardSetpoint(position, velocity, t)
        return True

    # -- per physics step --------------------------------------------------------------------
    def update(self, t: float, pos: Vec3, vel: Vec3) -> None:
        """Land detection, failsafes and timers; call once per physics step before control()."""
        height = -pos[2]
        if self.landed:
            if self.armed and height > self.LIFTOFF_HEIGHT_M:
                self.landed = False
                self._has_flown = True
                self._landed_since = None
        else:
            touching = height < self.TOUCHDOWN_HEIGHT_M and abs(vel[2]) < 0.3
            if touching:
                if self._ground_since is None:
                    self._ground_since = t
                elif t - self._ground_since >= self.TOUCHDOWN_CONFIRM_S:
                    self.landed = True
                    self._landed_since = t
                    self._ground_since = None
                    self._say(mavlink.MAV_SEVERITY_INFO, "Landing detected")
            else:
                self._ground_since = None

        if self.armed and self.landed:
            if self._has_flown:
                if self._landed_since is not None and t - self._landed_since >= self.p("COM_DISARM_LAND"):
                    self._disarm("Disarmed by landing", pos)
            elif t - self._armed_at >= self.p("COM_DISARM_PRFLT") and self.mode is not FlightMode.TAKEOFF \
                    and self.p("COM_DISARM_PRFLT") > 0:
                self._disarm("Disarmed by auto preflight disarming", pos)

        if self.mode is FlightMode.OFFBOARD and not self.offboard_signal_ok(t):
            self._offboard_lost(t, pos)

        if self.mode is FlightMode.TAKEOFF and self.target is not None \
                and abs(pos[2] - self.target[2]) < self.ACCEPTANCE_RADIUS_M and self.armed:
            self._enter(FlightMode.HOLD, pos, self.target)

    OBL_ACTIONS: ClassVar[dict[int, FlightMode]] = {3: FlightMode.RTL, 4: FlightMode.LAND, 5: FlightMode.HOLD}

    def _offboard_lost(self, t: float, pos: Vec3) -> None:
        """COM_OF_LOSS_T elapsed without setpoints: PX4's offboard-loss failsafe (COM_OBL_RC_ACT).

        3 Return, 4 Land, 5 Hold as PX4. 0..2 (Position/Altitude/Manual, the default 0) need RC;
        real PX4 without RC then returns (RTL). The stub holds instead (docs/sitl.md): a dead
        agent must leave the drone parked where it was, not flying home through the swarm.
        """
        action = self.OBL_ACTIONS.get(int(self.p("COM_OBL_RC_ACT")), FlightMode.HOLD)
        if not self.armed or self.landed:
            self._enter(FlightMode.HOLD, pos)
            return
        self._enter(action, pos)
        self.failsafe = True
        self.failsafe_t = t
        self._say(mavlink.MAV_SEVERITY_CRITICAL, f"Failsafe activated: offboard signal lost, {action.name}")

    def control(self, t: float, pos: Vec3, vel: Vec3) -> Vec3 | None:
        """Velocity setpoint (local NED) for the plant, or None: inert (on the ground, idle)."""
        if not self.armed:
            if self.landed:
                return None
            # Motors off in the air: the stub's stand-in for free fall is a maximal descent.
            return (0.0, 0.0, 1e3)
        mode = self.mode
        if mode is FlightMode.OFFBOARD:
            sp = self.offboard_sp
            if sp is None:
                v: Vec3 = (0.0, 0.0, 0.0)
            elif sp.position is not None:
                v = self._track(pos, sp.position, math.inf)
                if sp.velocity is not None:
                    v = (v[0] + sp.velocity[0], v[1] + sp.velocity[1], v[2] + sp.velocity[2])
            else:
                v = sp.velocity  # type: ignore[assignment]
        elif mode is FlightMode.TAKEOFF:
            tgt = self.target or pos
            v = self._track(pos, tgt, self.p("MPC_XY_CRUISE"))
            # PX4 ramps the climb-rate limit up over MPC_TKO_RAMP_T for a smooth liftoff. The
            # ramp clock starts when the vehicle is armed and told to take off, whichever is later.
            ramp_t = self.p("MPC_TKO_RAMP_T")
            since = t - max(self._takeoff_t, self._armed_at)
            ramp = 1.0 if ramp_t <= 0 else min(1.0, max(0.1, since / ramp_t))
            v = (v[0], v[1], max(v[2], -self.p("MPC_TKO_SPEED") * ramp))
        elif mode is FlightMode.LAND:
            v = self._land_velocity(pos)
        elif mode is FlightMode.RTL:
            v = self._rtl_velocity(pos)
        else:  # HOLD (also the fallback of unsupported modes)
            v = self._track(pos, self.target or pos, self._hold_speed)
        if self.landed and v[2] >= -0.1:
            return None
        return v

    # -- controllers -------------------------------------------------------------------------
    def _track(self, pos: Vec3, tgt: Vec3, max_h: float) -> Vec3:
        """PX4's position P loop: velocity = gain * error, horizontally capped at max_h."""
        kxy, kz = self.p("MPC_XY_P"), self.p("MPC_Z_P")
        vx, vy = kxy * (tgt[0] - pos[0]), kxy * (tgt[1] - pos[1])
        h = math.hypot(vx, vy)
        if h > max_h:
            vx, vy = vx * max_h / h, vy * max_h / h
        vz = kz * (tgt[2] - pos[2])
        vz = min(max(vz, -self.p("MPC_Z_VEL_MAX_UP")), self.p("MPC_Z_VEL_MAX_DN"))
        return (vx, vy, vz)

    def _land_velocity(self, pos: Vec3) -> Vec3:
        tgt = self.target or pos
        v = self._track(pos, (tgt[0], tgt[1], pos[2]), self.p("MPC_XY_CRUISE"))
        height = -pos[2]
        alt1, alt2 = self.p("MPC_LAND_ALT1"), self.p("MPC_LAND_ALT2")
        slow, fast = self.p("MPC_LAND_SPEED"), self.p("MPC_Z_VEL_MAX_DN")
        if height >= alt1:
            vz = fast
        elif height <= alt2 or alt1 <= alt2:
            vz = slow
        else:
            vz = slow + (fast - slow) * (height - alt2) / (alt1 - alt2)
        return (v[0], v[1], vz)

    def _rtl_velocity(self, pos: Vec3) -> Vec3:
        # Phases: 0 climb to RTL_RETURN_ALT, 1 fly home at that altitude, 2 land at home.
        rtl_z = min(pos[2], -self.p("RTL_RETURN_ALT")) if self._rtl_phase == 0 else None
        if self._rtl_phase == 0:
            if self.target is None or self.target[2] > (rtl_z or 0.0):
                self.target = (pos[0], pos[1], rtl_z if rtl_z is not None else pos[2])
            if abs(pos[2] - self.target[2]) < 0.5:
                self._rtl_phase = 1
                self.target = (0.0, 0.0, self.target[2])
            return self._track(pos, self.target, self.p("MPC_XY_CRUISE"))
        if self._rtl_phase == 1:
            tgt = self.target or (0.0, 0.0, pos[2])
            if math.hypot(pos[0] - tgt[0], pos[1] - tgt[1]) < 1.0:
                self._rtl_phase = 2
                self.target = (0.0, 0.0, pos[2])
            return self._track(pos, tgt, self.p("MPC_XY_CRUISE"))
        return self._land_velocity(pos)


# ---------------------------------------------------------------------------------------------
# MAVLink shell
# ---------------------------------------------------------------------------------------------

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
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.0,
}

SYS_STATUS_PRESENT = 50348079
SYS_STATUS_ENABLED = 50413615
SYS_STATUS_HEALTH = 320915519
"""PX4 SITL's SYS_STATUS sensor bit fields when ready to fly (copied from the real SITL)."""

# What we advertise in AUTOPILOT_VERSION. Not PX4's full set: no mission, FTP, fence or rally,
# so MAVSDK does not try those protocols against a stub that lacks them.
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

G = 9.80665

GRID_EPS_S = 1e-9
"""Tolerance of the stream schedule's sim-time comparisons (grid points are float multiples)."""


def _next_on_grid(t: float, interval_s: float, phase_s: float = 0.0) -> float:
    """The first point of the grid `phase_s + k * interval_s` at or after sim time t.

    Every stream is sent on its own rate's grid anchored at the vehicle's phase (the same for all its
    streams; sitl/launcher.py stream_phase_offsets), not from the moment its rate was
    requested: then streams of one rate go out in the same physics step (PX4 fills GLOBAL_POSITION_INT
    and LOCAL_POSITION_NED from the same estimator output). Anchored at the request instead, MAVSDK's
    two back-to-back rate requests landed in different steps on about half the vehicles, and an
    agent's velocity then lagged its position by one physics step (5 ms) at every sample, i.e. by
    15 ms at its tick (measured with the agent's MAVSDK adapter).
    """
    return phase_s + math.ceil((t - phase_s) / interval_s - GRID_EPS_S / interval_s) * interval_s


# SET_POSITION_TARGET type_mask bits
_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111 << 3


@dataclass
class TelemetryFaults:
    """Fault flags of one vehicle's link (see sitl/faults.py for the public names)."""

    freeze_telemetry: bool = False
    drop_telemetry: bool = False
    drop_commands: bool = False
    drop_setpoints: bool = False
    nan_position: bool = False
    severed: bool = False
    killed: bool = False


@dataclass
class PlantView:
    """The plant state of one vehicle that telemetry reports (local NED, floats)."""

    pos: Vec3 = (0.0, 0.0, 0.0)
    vel: Vec3 = (0.0, 0.0, 0.0)
    acc: Vec3 = (0.0, 0.0, 0.0)


@dataclass
class LinkStats:
    rx_messages: int = 0
    rx_bad: int = 0
    rx_unknown: int = 0
    rx_errors: int = 0
    tx_messages: int = 0
    commands: dict[int, int] = field(default_factory=dict)


class _Writer:
    """File-like sink pymavlink's MAVLink.send() writes packed frames into."""

    def __init__(self, link: VehicleLink) -> None:
        self.link = link

    def write(self, buf: bytes) -> None:
        self.link._sendto(buf)


class VehicleLink:
    """MAVLink 2 over UDP for one vehicle: sends to `target` from its own bound socket."""

    def __init__(self, core: VehicleCore, home: Geodetic, sock: socket.socket,
                 target: tuple[str, int], clock: Callable[[], float] | None = None,
                 on_setpoint: Callable[[], None] | None = None) -> None:
        self.core = core
        self.sysid = core.sysid
        self.home = home
        core.home_alt = home.alt_m
        self.plane = TangentPlane(home)
        self.sock = sock
        self.target = target
        self.faults = TelemetryFaults()
        self.stats = LinkStats()
        self.mav = mavlink.MAVLink(_Writer(self), srcSystem=self.sysid, srcComponent=1)
        self.rx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        # Keep parsing after garbage or bad CRCs instead of raising: they come back as BAD_DATA.
        self.rx.robust_parsing = True
        self.view = PlantView()
        self._frozen: PlantView | None = None
        self.t = 0.0
        self._clock = clock or time.monotonic
        self.on_setpoint = on_setpoint
        self._interval: dict[int, float] = {}
        self._due: dict[int, float] = {}
        self.stream_phase_s = 0.0
        for mid, hz in DEFAULT_STREAM_HZ.items():
            self._set_rate(mid, hz, 0.0)
        self._next_any = 0.0
        self._battery = 100.0
        self._warned: dict[str, int] = {}

    # -- output ------------------------------------------------------------------------------
    def _sendto(self, buf: bytes) -> None:
        f = self.faults
        if f.severed or f.killed:
            return
        try:
            self.sock.sendto(buf, self.target)
            self.stats.tx_messages += 1
        except OSError as e:  # e.g. ECONNREFUSED echoes on loopback: harmless, keep flying
            self._warn("send", f"vehicle {self.sysid}: send failed: {e}")

    def _warn(self, key: str, text: str) -> None:
        # Rate-limited logging: the first few occurrences and then every 100th, so garbage input
        # is visible in the log without flooding it.
        n = self._warned.get(key, 0) + 1
        self._warned[key] = n
        if n <= 5 or n % 100 == 0:
            log.warning("%s (x%d)", text, n)

    def _set_rate(self, msg_id: int, hz: float, t: float) -> None:
        if hz <= 0:
            self._interval.pop(msg_id, None)
            self._due.pop(msg_id, None)
        else:
            iv = self._interval[msg_id] = 1.0 / hz
            self._due[msg_id] = _next_on_grid(t, iv, self.stream_phase_s)
        self._next_any = min(self._due.values(), default=math.inf)

    def set_stream_phase(self, phase_s: float, t: float) -> None:
        """Put every stream on the grid `phase_s + k / rate` (see _next_on_grid) from sim time t."""
        self.stream_phase_s = float(phase_s)
        for mid, iv in self._interval.items():
            self._due[mid] = _next_on_grid(t, iv, self.stream_phase_s)
        self._next_any = min(self._due.values(), default=math.inf)

    def stream_rate_hz(self, msg_id: int) -> float:
        iv = self._interval.get(msg_id)
        return 0.0 if iv is None else 1.0 / iv

    def tick(self, t: float, view: PlantView) -> None:
        """Send due telemetry at sim time t. Cheap when nothing is due (one comparison)."""
        self.t = t
        self.view = view
        if self.core.events:
            for sev, text in self.core.events:
                self.mav.statustext_send(sev, text.encode()[:50])
            self.core.events.clear()
        if t < self._next_any - GRID_EPS_S:
            return
        due = self._due
        for mid, when in due.items():
            if t >= when - GRID_EPS_S:
                iv = self._interval[mid]
                nxt = when + iv
                # After a stall re-anchor (on the grid) instead of bursting to catch up.
                due[mid] = nxt if nxt > t + GRID_EPS_S else _next_on_grid(t + iv, iv, self.stream_phase_s)
                self._send_stream(mid)
        self._next_any = min(due.values(), default=math.inf)

    def _send_stream(self, mid: int) -> None:
        f = self.faults
        if f.drop_telemetry and mid != mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return
        encode = self._encoders.get(mid)
        if encode is not None:
            encode(self)

    # Each encoder reads the (possibly frozen) plant view and the core's state.
    def _state(self) -> PlantView:
        if self.faults.freeze_telemetry:
            if self._frozen is None:
                self._frozen = self.view
            return self._frozen
        self._frozen = None
        return self.view

    def _boot_ms(self) -> int:
        return int(self.t * 1000.0) & 0xFFFFFFFF

    def send_heartbeat(self) -> None:
        c = self.core
        self.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, c.base_mode,
                                c.mode.custom_mode, c.system_status, 3)

    def send_sys_status(self) -> None:
        health = SYS_STATUS_HEALTH
        if self.faults.nan_position or not self.core.position_valid:
            health &= ~(mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        mv = int(16200 - 1200 * (1.0 - self._battery / 100.0))
        self.mav.sys_status_send(SYS_STATUS_PRESENT, SYS_STATUS_ENABLED, health, 100, mv, -1,
                                 int(self._battery), 0, 0, 0, 0, 0, 0, 0, 0, 1)

    def send_extended_sys_state(self) -> None:
        self.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.core.landed_state))

    def send_local_position(self) -> None:
        s = self._state()
        if self.faults.nan_position:
            nan = math.nan
            self.mav.local_position_ned_send(self._boot_ms(), nan, nan, nan, nan, nan, nan)
            return
        p, v = s.pos, s.vel
        self.mav.local_position_ned_send(self._boot_ms(), p[0], p[1], p[2], v[0], v[1], v[2])

    def _latlonalt(self, s: PlantView) -> tuple[int, int, int]:
        lat, lon, alt = self.plane.to_geodetic(*s.pos)
        return round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0)

    def send_global_position(self) -> None:
        if self.faults.nan_position:
            return  # PX4 stops publishing a global position it does not have
        s = self._state()
        lat, lon, alt = self._latlonalt(s)
        v = s.vel
        self.mav.global_position_int_send(self._boot_ms(), lat, lon, alt, round(-s.pos[2] * 1000.0),
                                          int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), 0)

    def _attitude(self, s: PlantView) -> tuple[float, float]:
        # Tilt that produces the commanded horizontal acceleration at hover thrust (yaw north).
        a = s.acc
        return math.atan2(a[1], G), -math.atan2(a[0], G)

    def send_attitude_quaternion(self) -> None:
        roll, pitch = self._attitude(self._state())
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        self.mav.attitude_quaternion_send(self._boot_ms(), cr * cp, sr * cp, cr * sp, -sr * sp,
                                          0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0])

    def send_attitude(self) -> None:
        roll, pitch = self._attitude(self._state())
        self.mav.attitude_send(self._boot_ms(), roll, pitch, 0.0, 0.0, 0.0, 0.0)

    def send_gps_raw(self) -> None:
        if self.faults.nan_position:
            self.mav.gps_raw_int_send(int(self.t * 1e6), 0, 0, 0, 0, 65535, 65535, 0, 65535, 0)
            return
        s = self._state()
        lat, lon, alt = self._latlonalt(s)
        v = s.vel
        speed = math.hypot(v[0], v[1])
        cog = int(math.degrees(math.atan2(v[1], v[0])) % 360.0 * 100) if speed > 0.1 else 65535
        self.mav.gps_raw_int_send(int(self.t * 1e6), 3, lat, lon, alt, 70, 110, int(speed * 100), cog, 10,
                                  alt, 900, 1780, 400, 0, 0)

    def send_home(self) -> None:
        h = self.home
        self.mav.home_position_send(round(h.lat_deg * 1e7), round(h.lon_deg * 1e7),
                                    round(h.alt_m * 1000.0), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                    0.0, 0.0, 0.0, int(self.t * 1e6))

    def send_battery(self) -> None:
        mv = int(16200 - 1200 * (1.0 - self._battery / 100.0))
        self.mav.battery_status_send(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                     32767, [mv] + [65535] * 9, -1, -1, -1, int(self._battery), 0,
                                     mavlink.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)

    def send_vfr_hud(self) -> None:
        s = self._state()
        gs = math.hypot(s.vel[0], s.vel[1])
        self.mav.vfr_hud_send(gs, gs, 0, 50 if self.core.armed else 0, self.home.alt_m - s.pos[2], -s.vel[2])

    _encoders: ClassVar[dict[int, Callable[[VehicleLink], None]]] = {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: send_heartbeat,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: send_sys_status,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: send_extended_sys_state,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: send_local_position,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: send_global_position,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: send_attitude_quaternion,
        mavlink.MAVLINK_MSG_ID_ATTITUDE: send_attitude,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: send_gps_raw,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION: send_home,
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: send_battery,
        mavlink.MAVLINK_MSG_ID_VFR_HUD: send_vfr_hud,
    }

    def send_autopilot_version(self) -> None:
        uid = 0x5354554200000000 | self.sysid  # "STUB" + sysid: unique per vehicle, stable
        self.mav.autopilot_version_send(CAPABILITIES, 0x010F0000, 0, 0, 1, [0] * 8, [0] * 8, [0] * 8,
                                        0, 0, uid, [self.sysid] + [0] * 17)

    def battery_step(self, dt: float) -> None:
        # ~1 %/min while armed: enough for agents to see it move, no battery failsafe modelled.
        if self.core.armed:
            self._battery = max(0.0, self._battery - dt / 60.0)

    # -- input -------------------------------------------------------------------------------
    def on_datagram(self, data: bytes) -> None:
        """Parse and dispatch one UDP datagram. Never raises: bad input is logged and dropped."""
        f = self.faults
        if f.severed or f.killed:
            return
        try:
            msgs = self.rx.parse_buffer(data) or []
        except Exception as e:  # pymavlink can still raise on pathological frames
            self.stats.rx_errors += 1
            self._warn("parse", f"vehicle {self.sysid}: unparsable datagram ({len(data)} B): {e}")
            return
        for msg in msgs:
            try:
                self._dispatch(msg)
            except Exception as e:  # a handler bug must not take the vehicle down
                self.stats.rx_errors += 1
                self._warn("handler", f"vehicle {self.sysid}: error handling {msg.get_type()}: {e!r}")

    def _dispatch(self, msg: mavlink.MAVLink_message) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.stats.rx_bad += 1
            self._warn("bad", f"vehicle {self.sysid}: dropped bad MAVLink data ({getattr(msg, 'reason', '')})")
            return
        self.stats.rx_messages += 1
        handler = self._handlers.get(mtype)
        if handler is None:
            self.stats.rx_unknown += 1
            if mtype.startswith("UNKNOWN"):
                self._warn("unknown", f"vehicle {self.sysid}: ignored unknown message {mtype}")
            return
        handler(self, msg)

    def _for_me(self, target_system: int) -> bool:
        return target_system in (0, self.sysid)

    def _ack(self, msg: mavlink.MAVLink_message, command: int, result: int) -> None:
        self.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _on_heartbeat(self, msg: mavlink.MAVLink_message) -> None:
        pass  # GCS heartbeats: no data-link-loss failsafe (NAV_DLL_ACT=0 as PX4's default)

    def _on_command_long(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_me(msg.target_system) or self.faults.drop_commands:
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, p, None)

    def _on_command_int(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_me(msg.target_system) or self.faults.drop_commands:
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
        self._command(msg, msg.command, p, msg.frame)

    def _command(self, msg: mavlink.MAVLink_message, cmd: int, p: tuple[float, ...], frame: int | None) -> None:
        self.stats.commands[cmd] = self.stats.commands.get(cmd, 0) + 1
        try:
            result = self._execute(cmd, p, frame)
        except (ValueError, OverflowError) as e:  # e.g. int(NaN) of a message id: NACK, keep going
            self._warn("cmd", f"vehicle {self.sysid}: command {cmd} with bad params: {e}")
            result = MAV_RESULT_DENIED
        if result not in (MAV_RESULT_ACCEPTED,):
            log.info("vehicle %d: command %d %s -> result %d", self.sysid, cmd,
                     [round(x, 3) if math.isfinite(x) else x for x in p], result)
        self._ack(msg, cmd, result)

    def _execute(self, cmd: int, p: tuple[float, ...], frame: int | None) -> int:
        t = self.t
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, us = int(p[0]), p[1]
            if mid not in self._encoders:
                return MAV_RESULT_FAILED  # what PX4 answers for a stream it does not have
            if us == -1:
                self._set_rate(mid, 0.0, t)
            elif us == 0:
                self._set_rate(mid, DEFAULT_STREAM_HZ[mid], t)
            elif us > 0:
                self._set_rate(mid, min(1e6 / us, 1000.0), t)
            else:
                return MAV_RESULT_DENIED
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0])
            iv = self._interval.get(mid)
            self.mav.message_interval_send(mid, -1 if iv is None else int(iv * 1e6))
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0])
            if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self.send_autopilot_version()
            elif mid in self._encoders:
                self._encoders[mid](self)
            else:
                return MAV_RESULT_DENIED
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send_autopilot_version()
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_REPOSITION:
            lat, lon, alt = p[4], p[5], p[6]
            if not (math.isfinite(lat) and math.isfinite(lon)):
                return MAV_RESULT_DENIED
            if frame is None:  # COMMAND_LONG carries degrees as floats, not 1e7 integers
                lat, lon = p[4], p[5]
            if frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
                alt = self.home.alt_m + alt
            n, e, d = self.plane.to_ned(lat, lon, alt if math.isfinite(alt) else self.home.alt_m - self.view.pos[2])
            return self.core.reposition((n, e, d), p[0])
        return self.core.command(t, cmd, p, self.view.pos)

    def _on_set_position_target_local_ned(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_me(msg.target_system) or self.faults.drop_setpoints:
            return
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            self._warn("frame", f"vehicle {self.sysid}: setpoint frame {msg.coordinate_frame} unsupported")
            return
        mask = msg.type_mask
        pos = None if mask & _IGNORE_POS == _IGNORE_POS else (msg.x, msg.y, msg.z)
        vel = None if mask & _IGNORE_VEL == _IGNORE_VEL else (msg.vx, msg.vy, msg.vz)
        if not self.core.setpoint(self.t, pos, vel):
            self._warn("sp", f"vehicle {self.sysid}: setpoint with type_mask {mask} has nothing usable")
        elif self.on_setpoint is not None:
            self.on_setpoint()

    def _on_set_position_target_global_int(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_me(msg.target_system) or self.faults.drop_setpoints:
            return
        mask = msg.type_mask
        pos = None
        if mask & _IGNORE_POS != _IGNORE_POS:
            alt = msg.alt
            if msg.coordinate_frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT):
                alt = self.home.alt_m + alt
            elif msg.coordinate_frame not in (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL):
                self._warn("frame", f"vehicle {self.sysid}: setpoint frame {msg.coordinate_frame} unsupported")
                return
            pos = self.plane.to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt)
        vel = None if mask & _IGNORE_VEL == _IGNORE_VEL else (msg.vx, msg.vy, msg.vz)
        if self.core.setpoint(self.t, pos, vel) and self.on_setpoint is not None:
            self.on_setpoint()

    # -- parameters (PX4 bytewise encoding: INT32 bits travel inside the float field) ---------
    def _param_index(self) -> list[str]:
        return sorted(self.core.params)

    @staticmethod
    def _encode(value: float, ptype: int) -> float:
        if ptype == PARAM_INT32:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return value

    @staticmethod
    def _decode(raw: float, ptype: int) -> float:
        if ptype == PARAM_INT32:
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        return raw

    def _send_param(self, name: str) -> None:
        names = self._param_index()
        value, ptype = self.core.params[name]
        self.mav.param_value_send(name.encode(), self._encode(float(value), int(ptype)), int(ptype),
                                  len(names), names.index(name))

    def _on_param_request_read(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_me(msg.target_system):
            return
        names = self._param_index()
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode()
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                self._warn("param", f"vehicle {self.sysid}: param index {msg.param_index} out of range")
                return
            name = names[msg.param_index]
        if name not in self.core.params:
            self._warn("param", f"vehicle {self.sysid}: unknown param {name!r} requested")
            return
        self._send_param(name)

    def _on_param_request_list(self, msg: mavlink.MAVLink_message) -> None:
        if self._for_me(msg.target_system):
            for name in self._param_index():
                self._send_param(name)

    def _on_param_set(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_me(msg.target_system):
            return
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode()
        if name not in self.core.params:
            self._warn("param", f"vehicle {self.sysid}: PARAM_SET of unknown param {name!r} ignored")
            return
        ptype = int(self.core.params[name][1])
        value = self._decode(msg.param_value, ptype)
        if not math.isfinite(value):
            self._warn("param", f"vehicle {self.sysid}: PARAM_SET {name} to non-finite value ignored")
        else:
            self.core.set_param(name, value)
            log.info("vehicle %d: param %s = %s", self.sysid, name, value)
        self._send_param(name)  # PX4 answers with the (possibly unchanged) current value

    def _on_timesync(self, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 == 0:  # a request: answer with our clock, echo theirs (PX4 does the same)
            self.mav.timesync_send(int(self._clock() * 1e9), msg.ts1)

    _handlers: ClassVar[dict[str, Callable[[VehicleLink, mavlink.MAVLink_message], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "COMMAND_LONG": _on_command_long,
        "COMMAND_INT": _on_command_int,
        "SET_POSITION_TARGET_LOCAL_NED": _on_set_position_target_local_ned,
        "SET_POSITION_TARGET_GLOBAL_INT": _on_set_position_target_global_int,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_SET": _on_param_set,
        "TIMESYNC": _on_timesync,
    }
