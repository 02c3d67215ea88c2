"""One PX4-like vehicle's behaviour: a pure mode/offboard/failsafe state machine.

`VehicleCore` knows nothing about sockets or MAVLink framing: it takes commands, setpoints and
the plant state (local NED tuples, sim time in seconds) and returns MAV_RESULT codes and the
velocity setpoint the shared plant (sitl/plant.py) should track. It is what tests exercise
without any I/O, and what decides every behaviour MAVSDK can observe: modes, arming, landed
state, offboard entry/loss, land and auto-disarm.

Long on purpose: PX4's commander, navigator and land detector are one state machine here, whose mode
changes (the user's, the RC switch's, its own failsafes') read and reset each other's timers and
profiles; split apart they would write each other's privates.

Its MAVLink 2 shell is sitl/link/, which only calls its methods; the launcher (sitl/launcher.py) owns
the physics and steps every vehicle's plant row at once.

PX4 behaviour copied here (numbers are PX4 defaults, measured on PX4 SITL + SIH; docs/sitl.md says
what differs):
* heartbeat: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, custom_mode = (sub << 24) | (main << 16);
  on the ground and disarmed PX4 reports AUTO/LOITER ("Hold"), so do we. After a disarm the mode
  is the last one the user chose that allows arming (Hold or Offboard), as PX4's.
* takeoff and land follow PX4's vertical profiles (sitl/profiles.py): spool-up, thrust ramp,
  smoothed climb to MIS_TAKEOFF_ALT (or param7 AMSL), Hold within NAV_MC_ALT_RAD; a descent
  interpolated over MPC_LAND_ALT1/2/3; "landed" ~2 s after touchdown; disarm after COM_DISARM_LAND.
* offboard needs a live setpoint stream (newer than COM_OF_LOSS_T) to be entered; when the
  stream stops for COM_OF_LOSS_T the vehicle runs COM_OBL_RC_ACT at once (no COM_FAIL_ACT_T
  delay for this failsafe), and says so (STATUSTEXT). Without RC, 0-2 run NAV_RCL_ACT (Return).
* an armed vehicle that never takes off disarms after COM_DISARM_PRFLT.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl.modes import (
    AUTO_MODES,
    FORCE_DISARM_MAGIC,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    PILOT_MODES,
    FlightMode,
    LandedState,
    offboard_loss_action,
)
from sitl.params import ParamStore
from sitl.profiles import LandingProfile, ReturnProfile, TakeoffProfile, Vec3, track_position

log = logging.getLogger("sitl.vehicle")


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
    TOUCHDOWN_CONFIRM_S = 2.0
    """PX4's land detector (ground contact, maybe landed, landed, with the thrust winding down in
    between) reports 'landed' 1.7-3.5 s after touchdown on SIH, median 2.1 s (11 landings; once
    7.8 s, while EKF2's height estimate still sank after touchdown)."""

    def __init__(self, sysid: int = 1, params: dict[str, float] | None = None, home_alt_m: float = 0.0) -> None:
        self.sysid = sysid
        self.params = ParamStore(overrides={"MAV_SYS_ID": float(sysid), **(params or {})})
        self.home_alt_m = float(home_alt_m)
        """Home altitude AMSL: an absolute takeoff altitude (param7) is relative to it."""
        self.armed = False
        self.mode = FlightMode.HOLD
        self.landed = True
        """PX4's land detector: what EXTENDED_SYS_STATE reports (ON_GROUND while True)."""
        self.failsafe = False
        self.failsafe_t: float | None = None
        """Sim time the last offboard-loss failsafe fired (what MAVSDK learns a HEARTBEAT later)."""
        self.terminated = False
        """Flight termination (COM_OBL_RC_ACT 6): motors off for good, latched as PX4 latches it."""
        self.position_valid = True
        """False when the estimator has no position (fault hook): arming is then refused."""
        self.target: Vec3 | None = None
        """Position target of HOLD/TAKEOFF/LAND/RTL (local NED)."""
        self.offboard_sp: OffboardSetpoint | None = None
        self.events: list[tuple[int, str]] = []
        self._t = 0.0
        self._armed_at = 0.0
        self._home_z = 0.0
        """Home's height in the estimate's local frame: where the estimate stood at the last arming."""
        self._airborne = False
        """Left the ground (height above LIFTOFF_HEIGHT_M) since the last landing."""
        self._has_flown = False
        self._ground_since: float | None = None
        self._landed_since: float | None = None
        self._return: ReturnProfile | None = None
        self._hold_speed = math.inf
        self._takeoff_t = 0.0
        self._takeoff: TakeoffProfile | None = None
        self._landing: LandingProfile | None = None
        self._mode_after_disarm = FlightMode.HOLD
        """PX4's user-intended mode after a disarm: the last mode the user chose that allows arming."""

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
        if self.mode is FlightMode.LAND or (self.mode is FlightMode.RTL and self._return is not None
                                            and self._return.landing):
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
        elif self.mode in PILOT_MODES:
            bm |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            bm |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return bm

    @property
    def armable(self) -> bool:
        """PX4's pre-flight checks pass: a position, no latched termination, and a mode that can
        run (Offboard needs its setpoint stream)."""
        return (self.position_valid and not self.terminated
                and not (self.mode is FlightMode.OFFBOARD and not self.offboard_signal_ok(self._t)))

    @property
    def system_status(self) -> int:
        if self.terminated:
            return mavlink.MAV_STATE_FLIGHT_TERMINATION
        if self.armed:
            return mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE
        # PX4 reports STANDBY only while its pre-flight checks pass, UNINIT otherwise (e.g.
        # disarmed in Offboard after an offboard-loss landing).
        return mavlink.MAV_STATE_STANDBY if self.armable else mavlink.MAV_STATE_UNINIT

    def _say(self, severity: int, text: str) -> None:
        self.events.append((severity, text))
        log.info("vehicle %d: %s", self.sysid, text)

    def take_events(self) -> list[tuple[int, str]]:
        """The (severity, text) events since the last call, oldest first (the shell's STATUSTEXT)."""
        if not self.events:
            return []
        out, self.events = self.events, []
        return out

    def rc_mode_switch(self, mode: FlightMode, pos: Vec3) -> None:
        """The pilot flips the RC mode switch (the stub has no RC otherwise): PX4 takes a pilot mode at
        once, from any mode, and ignores offboard setpoints from then on. With the sticks centred
        Position mode holds where it is (what control() flies for it)."""
        if mode not in PILOT_MODES:
            raise ValueError(f"{mode.name} is not a mode the RC switch selects")
        self._say(mavlink.MAV_SEVERITY_INFO, f"RC: switched to {mode.name}")
        self._choose(mode, pos)

    def return_by_itself(self, pos: Vec3, why: str) -> None:
        """PX4 starts a Return on its own (a geofence breach, a low battery, a lost data link)."""
        self.failsafe = True
        self._say(mavlink.MAV_SEVERITY_CRITICAL, f"Failsafe activated: {why}, RTL")
        self._enter_rtl(pos)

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
        self._takeoff = None
        self._landing = None
        self._return = None
        if mode is not FlightMode.OFFBOARD:
            self.failsafe = self.failsafe and mode in (FlightMode.HOLD, FlightMode.RTL, FlightMode.LAND)

    def _choose(self, mode: FlightMode, pos: Vec3, target: Vec3 | None = None) -> None:
        """A mode the user asked for: PX4 returns to it after a disarm if it allows arming."""
        self._enter(mode, pos, target)
        if mode in (FlightMode.HOLD, FlightMode.OFFBOARD):
            self._mode_after_disarm = mode

    def offboard_signal_ok(self, t: float) -> bool:
        sp = self.offboard_sp
        return sp is not None and (t - sp.t) <= self.p("COM_OF_LOSS_T")

    # -- inputs ------------------------------------------------------------------------------
    def command(self, t: float, cmd: int, p: tuple[float, ...], pos: Vec3) -> int:
        """Execute one COMMAND_LONG/INT (params p1..p7); returns the MAV_RESULT to ACK."""
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(t, p[0], p[1], pos)
        if self.terminated:
            return MAV_RESULT_DENIED  # PX4 never leaves flight termination
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            alt_amsl = p[6]
            # param7 is AMSL; NaN means "use MIS_TAKEOFF_ALT above home" (what MAVSDK sends).
            rel = self.p("MIS_TAKEOFF_ALT") if not math.isfinite(alt_amsl) else alt_amsl - self.home_alt_m
            if not rel > 0:
                return MAV_RESULT_DENIED
            self._enter(FlightMode.TAKEOFF, pos, (pos[0], pos[1], self._home_z - rel))
            self._takeoff_t = t
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            self._enter(FlightMode.LAND, pos)
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._enter_rtl(pos)
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            self._choose(FlightMode.HOLD, pos)
            return MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            return self._set_mode(t, p, pos)
        return MAV_RESULT_UNSUPPORTED

    def reposition(self, target: Vec3, speed: float) -> int:
        """DO_REPOSITION (MAVSDK goto_location): PX4 switches to Hold with a new target."""
        if not self.armed or self.landed or self.terminated:
            return MAV_RESULT_DENIED
        self._choose(FlightMode.HOLD, target, target)
        self._hold_speed = speed if speed > 0 else self.p("MPC_XY_CRUISE")
        return MAV_RESULT_ACCEPTED

    def _arm_disarm(self, t: float, p1: float, p2: float, pos: Vec3) -> int:
        if p1 == 1.0:
            if self.armed:
                return MAV_RESULT_ACCEPTED
            if self.terminated:
                self._say(mavlink.MAV_SEVERITY_CRITICAL, "Preflight Fail: Flight termination active")
                return MAV_RESULT_DENIED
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
            self._home_z = pos[2]  # PX4 sets home where its estimate stands at arming
            self._has_flown = False
            self.failsafe = False
            self._takeoff = None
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
        self.failsafe = False
        self._say(mavlink.MAV_SEVERITY_INFO, why)
        self._enter(self._mode_after_disarm, pos)

    def _set_mode(self, t: float, p: tuple[float, ...], pos: Vec3) -> int:
        if not all(math.isfinite(x) and abs(x) < 2**31 for x in p[:3]):
            return MAV_RESULT_DENIED  # found by hypothesis: int(inf) would raise
        if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MAV_RESULT_UNSUPPORTED
        mode = FlightMode.from_main_sub(int(p[1]), int(p[2]))
        if mode is None:
            return MAV_RESULT_UNSUPPORTED
        if mode is self.mode:
            if mode in (FlightMode.HOLD, FlightMode.OFFBOARD):
                self._mode_after_disarm = mode
            return MAV_RESULT_ACCEPTED
        if mode is FlightMode.OFFBOARD:
            if not self.offboard_signal_ok(t):
                self._say(mavlink.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
                return MAV_RESULT_TEMPORARILY_REJECTED
            self.failsafe = False
            self._choose(FlightMode.OFFBOARD, pos)
            return MAV_RESULT_ACCEPTED
        if mode in (FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.MISSION):
            # No RC and no mission in the stub: PX4 without RC refuses manual modes as well.
            self._say(mavlink.MAV_SEVERITY_CRITICAL, f"Switching to {mode.name} is currently not available")
            return MAV_RESULT_TEMPORARILY_REJECTED
        if mode is FlightMode.TAKEOFF:
            return self.command(t, mavlink.MAV_CMD_NAV_TAKEOFF, (math.nan,) * 7, pos)
        if mode is FlightMode.RTL:
            self._enter_rtl(pos)
        else:
            self._choose(mode, pos)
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
    def update(self, t: float, pos: Vec3, vel: Vec3, height_m: float | None = None) -> None:
        """Land detection, failsafes and timers; call once per physics step before control().

        `pos`, `vel`: the vehicle's *estimate* (local NED), the frame PX4 flies and sets every target
        in. `height_m`: its true height above the ground, the land detector's stand-in for what PX4's
        reads (thrust and accelerations: physical contact, not the position estimate); None: -pos[2]."""
        self._t = t
        height = -pos[2] if height_m is None else height_m
        if self.armed and not self._airborne and height > self.LIFTOFF_HEIGHT_M:
            self._airborne = True
            self._has_flown = True
            self._ground_since = None
            if self.landed:
                self._takeoff_detected()
        if self.landed or self.terminated or (self.mode is FlightMode.TAKEOFF and not self._airborne):
            pass  # on the ground by PX4's land detector, latched, or sitting out the takeoff ramp
        elif height < self.TOUCHDOWN_HEIGHT_M and abs(vel[2]) < 0.3:
            if self._ground_since is None:
                self._ground_since = t
            elif t - self._ground_since >= self.TOUCHDOWN_CONFIRM_S:
                self.landed = True
                self._airborne = False
                self._landed_since = t
                self._ground_since = None
                self._say(mavlink.MAV_SEVERITY_INFO, "Landing detected")
        else:
            self._ground_since = None

        if self.armed and self.landed and not self.terminated:
            if self._has_flown:
                if self._landed_since is not None and t - self._landed_since >= self.p("COM_DISARM_LAND"):
                    self._disarm("Disarmed by landing", pos)
            elif t - self._armed_at >= self.p("COM_DISARM_PRFLT") and self.mode is not FlightMode.TAKEOFF \
                    and self.p("COM_DISARM_PRFLT") > 0:
                self._disarm("Disarmed by auto preflight disarming", pos)

        if self.mode is FlightMode.OFFBOARD and self.armed and not self.terminated and not self.offboard_signal_ok(t):
            self._offboard_lost(t, pos)

        if self.mode is FlightMode.TAKEOFF and self.target is not None and self.armed and not self.landed \
                and abs(pos[2] - self.target[2]) < self.p("NAV_MC_ALT_RAD"):
            self._enter(FlightMode.HOLD, pos, self.target)  # PX4's navigator: takeoff done

    def _takeoff_detected(self) -> None:
        self.landed = False
        self._landed_since = None
        self._say(mavlink.MAV_SEVERITY_INFO, "Takeoff detected")

    def _offboard_lost(self, t: float, pos: Vec3) -> None:
        """COM_OF_LOSS_T elapsed without setpoints: PX4's offboard-loss failsafe, at once (PX4 does
        not apply COM_FAIL_ACT_T's Hold delay to it). The user's mode stays Offboard: PX4 shows
        it again after the disarm."""
        if self.landed:
            self._enter(FlightMode.HOLD, pos)  # armed on the ground: nothing to fly
            return
        action = offboard_loss_action(int(self.p("COM_OBL_RC_ACT")), int(self.p("NAV_RCL_ACT")))
        self.failsafe = True
        self.failsafe_t = t
        self._say(mavlink.MAV_SEVERITY_CRITICAL, f"Failsafe activated: offboard signal lost, {action}")
        if action == "RTL":
            self._enter_rtl(pos)
        elif action == "LAND":
            self._enter(FlightMode.LAND, pos)
        elif action == "HOLD":
            self._enter(FlightMode.HOLD, pos)
        elif action == "DISARM":
            self._disarm("Disarmed by failsafe", pos)
        else:  # TERMINATE: motors off, mode left as it was (PX4 keeps reporting it), latched
            self.terminated = True

    def _enter_rtl(self, pos: Vec3) -> None:
        self._enter(FlightMode.RTL, pos)
        self._return = ReturnProfile(self.p, pos, on_ground=self.landed)
        self._say_return()

    def _say_return(self) -> None:
        if self._return is not None and self._return.events:
            for text in self._return.events:
                self._say(mavlink.MAV_SEVERITY_INFO, text)
            self._return.events.clear()

    def control(self, t: float, pos: Vec3, vel: Vec3, height_m: float | None = None) -> Vec3 | None:
        """Velocity setpoint (local NED) for the plant, or None: inert (on the ground, idle).
        `pos`, `vel`, `height_m` as for update(): PX4's position controller flies its estimate."""
        if not self.armed or self.terminated:
            if (self.landed and not self.terminated) or (-pos[2] if height_m is None else height_m) <= 0.0:
                return None  # on the ground (the launcher clamps z at 0): lies still
            # Motors off in the air: the stub's stand-in for free fall is a maximal descent.
            return (0.0, 0.0, 1e3)
        mode = self.mode
        if mode is FlightMode.OFFBOARD:
            sp = self.offboard_sp
            if sp is None:
                v: Vec3 = (0.0, 0.0, 0.0)
            elif sp.position is not None:
                v = track_position(self.p, pos, sp.position, math.inf)
                if sp.velocity is not None:
                    v = (v[0] + sp.velocity[0], v[1] + sp.velocity[1], v[2] + sp.velocity[2])
            elif sp.velocity is not None:
                v = sp.velocity
            else:  # setpoint() never stores one without either part
                v = (0.0, 0.0, 0.0)
        elif mode is FlightMode.TAKEOFF:
            return self._takeoff_velocity(t, pos, vel)
        elif mode is FlightMode.LAND:
            v = self._land_velocity(t, pos, vel)
        elif mode is FlightMode.RTL and self._return is not None:
            v = self._return.step(t, pos, vel)
            self._say_return()
        else:  # HOLD (also the fallback of unsupported modes)
            v = track_position(self.p, pos, self.target or pos, self._hold_speed)
        if self.landed and v[2] >= -0.1:
            return None
        return v

    # -- controllers -------------------------------------------------------------------------
    def _takeoff_velocity(self, t: float, pos: Vec3, vel: Vec3) -> Vec3 | None:
        tgt = self.target or pos
        if self._takeoff is None:
            # The ramp clock starts when the vehicle is armed, spooled up and told to take off.
            ready = max(self._takeoff_t, self._armed_at + self.p("COM_SPOOLUP_TIME")) if self.landed else t
            self._takeoff = TakeoffProfile(self.p, ready, pos[2], vel[2], tgt[2], on_ground=self.landed)
        profile = self._takeoff
        vz = profile.step(t, pos[2])
        if self.landed and profile.detected:
            self._takeoff_detected()
        if vz is None:
            return None
        v = track_position(self.p, pos, tgt, self.p("MPC_XY_CRUISE"))
        return (v[0], v[1], vz)

    def _land_velocity(self, t: float, pos: Vec3, vel: Vec3) -> Vec3:
        tgt = self.target or pos
        if self._landing is None:
            self._landing = LandingProfile(self.p, pos[2], vel[2])
        v = track_position(self.p, pos, (tgt[0], tgt[1], pos[2]), self.p("MPC_XY_CRUISE"))
        return (v[0], v[1], self._landing.step(t, pos[2]))
