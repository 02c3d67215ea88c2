"""One PX4-like vehicle's behaviour: a pure mode/offboard/failsafe state machine.

`VehicleCore` knows nothing about sockets or MAVLink framing: it takes commands, setpoints and
the plant state (local NED tuples, sim time in seconds) and returns MAV_RESULT codes and the
velocity setpoint the shared plant (sitl/plant.py) should track. It is what tests exercise
without any I/O, and what decides every behaviour MAVSDK can observe: modes, arming, landed
state, offboard entry/loss, land and auto-disarm.

Its MAVLink 2 shell is sitl/link/, which only calls its methods; the launcher (sitl/launcher.py) owns
the physics and steps every vehicle's plant row at once.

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
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import ClassVar

from pymavlink.dialects.v20 import common as mavlink

from sitl.params import ParamStore

log = logging.getLogger("sitl.vehicle")

Vec3 = tuple[float, float, float]

# -- MAVLink constants we use by name (values from the common dialect) -------------------------
MAV_RESULT_ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED: int = mavlink.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED: int = mavlink.MAV_RESULT_FAILED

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

@dataclass
class OffboardSetpoint:
    position: Vec3 | None
    velocity: Vec3 | None
    t: float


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

    def __init__(self, sysid: int = 1, params: dict[str, float] | None = None, home_alt_m: float = 0.0) -> None:
        self.sysid = sysid
        self.params = ParamStore(overrides={"MAV_SYS_ID": float(sysid), **(params or {})})
        self.home_alt_m = float(home_alt_m)
        """Home altitude AMSL: an absolute takeoff altitude (param7) is relative to it."""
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
        return self.params.get(name)

    def set_param(self, name: str, value: float) -> bool:
        return self.params.set(name, value)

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

    def take_events(self) -> list[tuple[int, str]]:
        """The (severity, text) events since the last call, oldest first (the shell's STATUSTEXT)."""
        if not self.events:
            return []
        out, self.events = self.events, []
        return out

    def cut_power(self) -> None:
        """Power loss: the motors stop wherever the vehicle is (it falls; control() descends at once)."""
        self.armed = False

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
            rel = self.p("MIS_TAKEOFF_ALT") if not math.isfinite(alt_amsl) else alt_amsl - self.home_alt_m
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
        if position is not None and not all(math.isfinite(c) for c in position):
            position = None
        if velocity is not None:
            # PX4 treats a NaN velocity component as "not controlled"; we hold it at zero.
            vx, vy, vz = (c if math.isfinite(c) else 0.0 for c in velocity)
            velocity = (vx, vy, vz)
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
            elif sp.velocity is not None:
                v = sp.velocity
            else:  # setpoint() never stores one without either part
                v = (0.0, 0.0, 0.0)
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
