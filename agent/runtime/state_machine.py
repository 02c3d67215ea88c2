"""Flight state machine of one agent: pure, clock passed in, every transition logged with a reason.

    CONNECTING -> WAIT_HEALTHY -> READY -> ARMING -> TAKEOFF -> HOVER -> FORMATION -> LANDING -> LANDED
                                                                 |  ^         |  ^
                                                                 v  |         v  |
                                                                 HOLD     FAILSAFE_HOLD
      any airborne phase -> PILOT / AUTOPILOT when PX4 leaves the agent's mode without being asked
PX4's mode is authoritative: a pilot mode (RC switch) or PX4's own action (RTL, Land, a failsafe
Hold) while the agent flies takes the drone out of the agent's hands; it stops sending setpoints
(RELEASE: MAVSDK's re-sent setpoint is zeroed, PX4's mode is left alone), reports PILOT/AUTOPILOT
(an obstacle, not a reference, for the others) and waits for an operator's command issued after the
takeover. An agent restarted in the air over a PX4 landing resumes the landing.
Offboard refusals escalate: each refusal holds and backs off (1, 2, 4, 8 s) before the next try,
and the MAX_OFFBOARD_REFUSALS-th lands.
The machine asks for actions (arm, take off, start offboard, hold, land); the app runs them (they
await a MAVLink ACK) and reports each result back with `action_done`. Only one action is in flight
at a time, so there is never an ACK outstanding that a second command could confuse.

Swarm commands are a level (the mode the swarm should be in), so re-sent commands are idempotent:
TAKEOFF = be airborne and hover; START = fly the formation (from the ground it arms and climbs
first); HOLD = hold position; LAND = land.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from agent.runtime.failsafe import Assessment, Verdict
from agent.runtime.types import AIRBORNE, PILOT_MODES, CommandKind, Phase

ALTITUDE_TOLERANCE_M = 0.3
HOVER_CLIMB_RATE_MPS = 0.15
"""HOVER means holding: within the altitude tolerance *and* no longer climbing faster than this, so
formation flight (START comes as soon as every drone hovers) starts from the batch simulator's
geometry (docs/decisions/0017). 0.15 is ~7 sigma of the simulated 2 cm/s velocity noise, and PX4's
takeoff slows below it on arrival."""
HOVER_SETTLE_TIMEOUT_S = 3.0
"""Arrived (in the altitude band, or PX4's takeoff done) this long: HOVER even if the climb rate never
settles."""
RETRY_S = 1.0
MAX_ATTEMPTS = 5
MAX_OFFBOARD_REFUSALS = 5


class ActionKind(Enum):
    ARM = "arm"
    TAKEOFF = "takeoff"
    START_OFFBOARD = "start_offboard"
    HOLD = "hold"
    LAND = "land"
    RELEASE = "release"
    """Stop steering without touching PX4's mode: zero the setpoint MAVSDK keeps re-sending."""


@dataclass(frozen=True)
class Action:
    kind: ActionKind
    altitude_m: float | None = None
    """TAKEOFF: target altitude (m above the swarm origin)."""


@dataclass(frozen=True)
class VehicleStatus:
    connected: bool = False
    healthy: bool = False
    """Armable: the vehicle's pre-arm checks pass (MAVSDK health.is_armable and position ok)."""
    armed: bool = False
    in_air: bool = False
    altitude_m: float | None = None
    """Height above the swarm origin (-z of the swarm-frame position)."""
    climb_rate_mps: float | None = None
    """Vertical speed, up positive (-vz); None: unknown (not checked)."""
    flight_mode: str | None = None
    """PX4's flight mode as MAVSDK names it (OFFBOARD, HOLD, POSCTL, RETURN_TO_LAUNCH, ...); None: unknown."""
    preflight: str | None = ""
    """The preflight verdict (agent/preflight_gate.py): '' may arm, None not judged yet, else its blocking rows."""


@dataclass(frozen=True)
class Transition:
    t: float
    source: Phase
    target: Phase
    reason: str


PX4_OWN_MODES = frozenset({"RETURN_TO_LAUNCH", "LAND"})
"""Modes the agent never asks for outside LANDING: reported elsewhere, PX4 (or its operator) chose them."""

REQUIRED: dict[Phase, ActionKind] = {
    Phase.ARMING: ActionKind.ARM,
    Phase.TAKEOFF: ActionKind.TAKEOFF,
    Phase.FORMATION: ActionKind.START_OFFBOARD,
    Phase.FAILSAFE_HOLD: ActionKind.HOLD,
    Phase.HOLD: ActionKind.HOLD,
    Phase.LANDING: ActionKind.LAND,
    Phase.PILOT: ActionKind.RELEASE,
    Phase.AUTOPILOT: ActionKind.RELEASE,
}
"""The action each phase needs done once on entry (retried every RETRY_S until it succeeds)."""


@dataclass
class FlightStateMachine:
    takeoff_altitude_m: float
    auto_takeoff: bool = False
    healthy_timeout_s: float = 60.0
    recover_s: float = 0.5
    phase: Phase = Phase.CONNECTING
    entered_t: float = 0.0
    transitions: list[Transition] = field(default_factory=list)
    pending: ActionKind | None = None
    """The action the app is executing (its ACK not yet reported)."""
    entered_formation: int = 0
    """Count of FORMATION entries (the agent resets the controller on each)."""
    _done: bool = False
    _attempts: int = 0
    _retry_at: float = 0.0
    _good_since: float | None = None
    _near_since: float | None = None
    """When the takeoff arrived: within ALTITUDE_TOLERANCE_M of its altitude, or PX4's takeoff done (None: not)."""
    _px4_taking_off: bool = False
    """PX4 reported its TAKEOFF mode since this TAKEOFF entry (only then does its HOLD mean "takeoff done")."""
    _offboard_seen: bool = False
    """PX4 reported OFFBOARD since this FORMATION entry (only then is another mode a takeover)."""
    _handback_mode: str | None = None
    """PX4's mode when an operator's command took the drone back from PILOT/AUTOPILOT: MAVSDK keeps
    reporting it until PX4's next heartbeat after the agent's own mode change, so it is no new takeover
    until PX4 has reported another mode."""
    offboard_refusals: int = 0
    """Consecutive refused offboard starts (reset when one succeeds)."""
    _offboard_retry_at: float = 0.0

    # -- bookkeeping ------------------------------------------------------------------------
    def _go(self, now: float, target: Phase, reason: str) -> None:
        if target is self.phase:
            return
        self.transitions.append(Transition(now, self.phase, target, reason))
        self.phase = target
        self.entered_t = now
        self._done = False
        self._attempts = 0
        self._retry_at = now
        self._near_since = None
        self._offboard_seen = False
        self._px4_taking_off = False
        if target is Phase.FORMATION:
            self.entered_formation += 1

    def drain_transitions(self) -> list[Transition]:
        out, self.transitions = self.transitions, []
        return out

    @property
    def required_done(self) -> bool:
        return self.phase not in REQUIRED or self._done

    # -- inputs -----------------------------------------------------------------------------
    def action_done(self, now: float, kind: ActionKind, ok: bool, detail: str = "") -> None:
        """The app reports an action's outcome (ACK accepted, or the error text)."""
        if self.pending is kind:
            self.pending = None
        if REQUIRED.get(self.phase) is not kind:
            return  # outcome of an action a previous phase asked for
        if ok:
            self._done = True
            if kind is ActionKind.ARM:
                self._go(now, Phase.TAKEOFF, "armed")
            if kind is ActionKind.START_OFFBOARD:
                self.offboard_refusals = 0
            return
        self._retry_at = now + RETRY_S
        if kind is ActionKind.START_OFFBOARD:
            self.offboard_refusals += 1
            n = self.offboard_refusals
            if n >= MAX_OFFBOARD_REFUSALS:
                self._go(now, Phase.LANDING, f"offboard refused {n} times: landing ({detail})")
            else:
                self._offboard_retry_at = now + RETRY_S * 2 ** (n - 1)
                self._go(now, Phase.FAILSAFE_HOLD, f"offboard start failed ({n} of {MAX_OFFBOARD_REFUSALS}, next "
                         f"try in {RETRY_S * 2 ** (n - 1):.0f} s): {detail}")
        elif self._attempts >= MAX_ATTEMPTS and self.phase is not Phase.LANDING:
            if self.phase in AIRBORNE:
                self._go(now, Phase.LANDING, f"{kind.value} failed {self._attempts} times: {detail}")
            else:
                self._go(now, Phase.ABORTED, f"{kind.value} failed {self._attempts} times: {detail}")

    def shutdown(self, now: float, how: str) -> list[Action]:
        """Operator stop (SIGTERM/SIGINT): hold or land if airborne; nothing to do on the ground.

        Returns the action to run right away; an action still awaiting its ACK is abandoned here
        (the app waits for it before tearing MAVSDK down)."""
        if self.phase not in AIRBORNE:
            if self.phase is not Phase.LANDED:
                self._go(now, Phase.ABORTED, "shutdown requested on the ground")
            return []
        if self.phase in (Phase.PILOT, Phase.AUTOPILOT):
            return []  # PX4 (or its pilot) has the drone: the agent leaves it alone
        target = Phase.LANDING if how == "land" else Phase.HOLD
        self._go(now, target, f"shutdown requested: {target.name.lower()}")
        self.pending = REQUIRED[target]
        self._attempts = 1
        return [Action(REQUIRED[target])]

    def step(self, now: float, vehicle: VehicleStatus, mode: CommandKind | None,
             assessment: Assessment, command_t: float | None = None) -> list[Action]:
        """Advance on the current inputs; returns the actions to start now (at most one)."""
        if assessment.ok:
            self._good_since = now if self._good_since is None else self._good_since
        else:
            self._good_since = None
        self._transition(now, vehicle, mode, assessment, command_t)
        want = REQUIRED.get(self.phase)
        if want is None or self._done or self.pending is not None or now < self._retry_at:
            return []
        self.pending = want
        self._attempts += 1
        return [Action(want, self.takeoff_altitude_m if want is ActionKind.TAKEOFF else None)]

    def _takeover(self, now: float, vehicle: VehicleStatus) -> bool:
        """PX4 left the agent's mode without being asked: PILOT or AUTOPILOT (True if so)."""
        fm, ph = vehicle.flight_mode, self.phase
        if fm is None or ph in (Phase.PILOT, Phase.AUTOPILOT) or ph not in AIRBORNE:
            return False
        if self._handback_mode is not None:
            if fm == self._handback_mode:
                return False
            self._handback_mode = None
        if ph is Phase.FORMATION and fm == "OFFBOARD":
            self._offboard_seen = True
        if fm in PILOT_MODES:
            self._go(now, Phase.PILOT, f"PX4 in {fm}: the pilot has the drone")
            return True
        # PX4's own Return or Land in any phase but the agent's LANDING (a takeoff only once PX4 took it:
        # its report may still show the mode before). Leaving OFFBOARD for another mode (a failsafe
        # Hold) counts once PX4 has reported OFFBOARD in this FORMATION.
        unasked = (ph is Phase.FORMATION and self._offboard_seen and fm != "OFFBOARD") or \
            (fm in PX4_OWN_MODES and ph is not Phase.LANDING and (ph is not Phase.TAKEOFF or self._done))
        if unasked:
            self._go(now, Phase.AUTOPILOT, f"PX4 switched to {fm} by itself (failsafe, geofence or operator)")
        return unasked

    def _transition(self, now: float, vehicle: VehicleStatus, mode: CommandKind | None,
                    assessment: Assessment, command_t: float | None = None) -> None:
        ph = self.phase
        if self._takeover(now, vehicle):
            return
        if ph in AIRBORNE and ph not in (Phase.TAKEOFF, Phase.LANDING) and vehicle.connected and not vehicle.armed:
            self._go(now, Phase.LANDED, "vehicle disarmed")
            return
        if ph is Phase.CONNECTING:
            if vehicle.connected:
                self._go(now, Phase.WAIT_HEALTHY, "autopilot connected")
        elif ph is Phase.WAIT_HEALTHY:
            # The preflight gates arming: an agent restarted in flight holds as before, whatever it says.
            flying = vehicle.armed and vehicle.in_air
            if vehicle.preflight and not flying:
                self._go(now, Phase.ABORTED, f"preflight red, not arming: {vehicle.preflight}")
            elif vehicle.healthy and (vehicle.preflight is not None or flying):
                self._go(now, Phase.READY, "vehicle healthy (armable, position ok)")
            elif now - self.entered_t > self.healthy_timeout_s:
                what = "preflight not judged" if vehicle.healthy else "not healthy"
                self._go(now, Phase.ABORTED, f"{what} after {self.healthy_timeout_s:.0f} s")
        elif ph is Phase.READY and vehicle.armed and vehicle.in_air:
            # The agent (re)started while the vehicle flies (e.g. restarted by systemd after a crash;
            # PX4's offboard-loss failsafe is holding it). A takeoff would be refused in the air:
            # hold where it is, and a START re-joins the formation from HOLD as usual; a landing
            # under way is resumed; a pilot's or PX4's own mode is left alone.
            fm = vehicle.flight_mode
            if fm == "LAND":
                self._go(now, Phase.LANDING, "vehicle landing (agent restarted): landing resumed")
            elif fm in PILOT_MODES:
                self._go(now, Phase.PILOT, f"vehicle airborne in {fm} (agent restarted): the pilot has it")
            elif fm == "RETURN_TO_LAUNCH":
                self._go(now, Phase.AUTOPILOT, f"vehicle airborne in {fm} (agent restarted): PX4 has it")
            else:
                self._go(now, Phase.HOLD, "vehicle already airborne (agent restarted): holding")
        elif ph is Phase.READY:
            wants_air = mode in (CommandKind.TAKEOFF, CommandKind.START) or (self.auto_takeoff and mode is None)
            if wants_air and vehicle.healthy:
                self._go(now, Phase.ARMING, "auto_takeoff" if mode is None else f"swarm command {mode.name}")
        elif ph is Phase.TAKEOFF:
            alt = vehicle.altitude_m
            in_band = alt is not None and abs(alt - self.takeoff_altitude_m) < ALTITUDE_TOLERANCE_M
            # PX4's navigator ends its takeoff (TAKEOFF -> HOLD) by its own altitude, on its own frame. The
            # band alone is not enough: the altitude asked for is the target plus one sample of the estimate
            # at arming, and that estimate wanders by more than the band (docs/decisions/0123).
            if self._done and vehicle.flight_mode == "TAKEOFF":
                self._px4_taking_off = True
            px4_done = self._px4_taking_off and vehicle.flight_mode == "HOLD"
            arrived = in_band or px4_done
            # Not arrived (not there yet, an overshoot out of the band) restarts the settle clock.
            near = (now if self._near_since is None else self._near_since) if arrived else None
            self._near_since = near
            if mode is CommandKind.LAND:
                self._go(now, Phase.LANDING, "swarm command LAND during takeoff")
            elif assessment.verdict is Verdict.LAND:
                self._go(now, Phase.LANDING, assessment.reason)
            elif self._done and vehicle.in_air and arrived:
                climb = vehicle.climb_rate_mps
                if in_band and (climb is None or abs(climb) < HOVER_CLIMB_RATE_MPS):
                    self._go(now, Phase.HOVER, f"reached {alt:.2f} m")
                elif near is not None and now - near >= HOVER_SETTLE_TIMEOUT_S:
                    # A vehicle that bobs (gusty air, a soft altitude loop) must not stay in TAKEOFF; PX4 ends
                    # its takeoff up to NAV_MC_ALT_RAD short and climbs the rest in HOLD: give it the time.
                    at = "altitude unknown," if alt is None else f"at {alt:.2f} m,"
                    where = f"reached {alt:.2f} m, still" if in_band else f"PX4's takeoff done, {at}"
                    rate = "climb rate unknown" if climb is None else f"climbing at {climb:+.2f} m/s"
                    self._go(now, Phase.HOVER, f"{where} {rate} after {HOVER_SETTLE_TIMEOUT_S:.0f} s")
            elif self._attempts and not vehicle.armed and vehicle.connected and now - self.entered_t > 5.0:
                self._go(now, Phase.READY, "vehicle disarmed before takeoff")
        elif ph in (Phase.HOVER, Phase.HOLD):
            if mode is CommandKind.LAND:
                self._go(now, Phase.LANDING, "swarm command LAND")
            elif assessment.verdict is Verdict.LAND:
                self._go(now, Phase.LANDING, assessment.reason)
            elif mode is CommandKind.START and assessment.ok and self.pending is None \
                    and now >= self._offboard_retry_at:
                self._go(now, Phase.FORMATION, "swarm command START, inputs fresh")
            elif mode is CommandKind.HOLD and ph is Phase.HOVER:
                self._go(now, Phase.HOLD, "swarm command HOLD")
        elif ph is Phase.FORMATION:
            if mode is CommandKind.LAND:
                self._go(now, Phase.LANDING, "swarm command LAND")
            elif mode in (CommandKind.HOLD, CommandKind.TAKEOFF):
                self._go(now, Phase.HOLD, f"swarm command {mode.name}")
            elif assessment.verdict is Verdict.LAND:
                self._go(now, Phase.LANDING, assessment.reason)
            elif not assessment.ok:
                self._go(now, Phase.FAILSAFE_HOLD, assessment.reason)
        elif ph is Phase.FAILSAFE_HOLD:
            if mode is CommandKind.LAND:
                self._go(now, Phase.LANDING, "swarm command LAND")
            elif assessment.verdict is Verdict.LAND:
                self._go(now, Phase.LANDING, assessment.reason)
            elif mode in (CommandKind.HOLD, CommandKind.TAKEOFF):
                self._go(now, Phase.HOLD, f"swarm command {mode.name}")
            elif (mode is CommandKind.START and self._good_since is not None and self.pending is None
                  and now - self._good_since >= self.recover_s and now >= self._offboard_retry_at):
                self._go(now, Phase.FORMATION, f"inputs fresh for {now - self._good_since:.1f} s: resuming")
        elif ph is Phase.LANDING and vehicle.connected and not vehicle.armed and not vehicle.in_air:
                self._go(now, Phase.LANDED, "landed and disarmed")
        elif ph in (Phase.PILOT, Phase.AUTOPILOT) and command_t is not None and command_t > self.entered_t:
            # Only an operator's command given after the takeover hands the drone back.
            self._handback_mode = vehicle.flight_mode
            if mode is CommandKind.LAND:
                self._go(now, Phase.LANDING, "swarm command LAND after the takeover")
            elif mode is CommandKind.HOLD:
                self._go(now, Phase.HOLD, "swarm command HOLD after the takeover")
            elif mode is CommandKind.START and assessment.ok and self.pending is None:
                self._go(now, Phase.FORMATION, "swarm command START after the takeover")
