"""PX4's mode is authoritative (issue 17, item 4): a pilot's or PX4's own mode change takes the drone
out of the agent's hands until an operator's command; offboard refusals escalate instead of flapping;
an agent restarted during a landing resumes it. Stepped swarms, no sockets."""

from __future__ import annotations

from agent.io.messages import new_epoch
from agent.runtime.core import AgentCore
from agent.runtime.failsafe import Assessment, Verdict
from agent.runtime.state_machine import ActionKind, FlightStateMachine, VehicleStatus
from agent.runtime.types import CommandKind, CommandMsg, CommandSender, Phase
from tests.agent.stepped import SteppedSwarm, settings_for, three_drones


def _scn():
    return three_drones("px4mode", third_hears=2, third_offset=(-6.0, -6.0, 0.0))


def _ground(s: SteppedSwarm, kind: CommandKind) -> None:
    msg = CommandMsg(1, s.now, kind, epoch=new_epoch(), sender=CommandSender.GROUND)
    for c in s.cores.values():
        c.on_command(msg, s.now)


def test_a_pilot_taking_over_is_left_alone_and_is_no_reference():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    s.run(1.0)
    s.vehicles[2].px4_mode = "POSCTL"  # the safety pilot flips the RC mode switch
    assert s.run(0.1, lambda s: s.phases()[2] is Phase.PILOT), s.phases()
    s.run(3.0)
    out = s.outputs[2]
    assert out.setpoint is None and out.actions == () and s.vehicles[2].released == 1
    assert s.phases()[2] is Phase.PILOT  # the leader's re-sent START does not take it back
    # Drone 3 followed drone 2: no reference any more, so it holds; drone 2 is still its obstacle.
    assert s.phases()[3] is Phase.FAILSAFE_HOLD and 2 in s.cores[3].proximity
    assert s.phases()[1] is Phase.FORMATION
    # The operator's START after the takeover hands it back.
    s.vehicles[2].px4_mode = None
    _ground(s, CommandKind.START)
    assert s.run(2.0, lambda s: s.phases()[2] is Phase.FORMATION), s.phases()


def test_px4_switching_to_rtl_by_itself_is_autopilot():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    s.run(1.0)
    s.vehicles[1].px4_mode = "RETURN_TO_LAUNCH"  # e.g. PX4's geofence or data-link failsafe
    assert s.run(0.1, lambda s: s.phases()[1] is Phase.AUTOPILOT), s.phases()
    assert any("RETURN_TO_LAUNCH by itself" in tr.reason for tr in s.outputs[1].transitions)
    assert s.cores[1].level_reason.startswith("autopilot: PX4 in RETURN_TO_LAUNCH")
    s.run(2.0)
    assert s.outputs[1].setpoint is None
    assert s.phases()[2] is Phase.FAILSAFE_HOLD  # drone 1 is no path to the leader while PX4 flies it


def test_persistent_offboard_refusal_escalates_instead_of_flapping():
    s = SteppedSwarm(_scn())
    s.vehicles[3].reject = {ActionKind.START_OFFBOARD}
    s.run(0.5)
    s.command(CommandKind.TAKEOFF)
    assert s.run(30, lambda s: all(p is Phase.HOVER for p in s.phases().values())), s.phases()
    s.command(CommandKind.START)
    s.t0 = s.now
    s.run(60.0)
    core = s.cores[3]
    assert core.sm.entered_formation <= 5, core.sm.entered_formation
    assert s.phases()[3] in (Phase.LANDING, Phase.LANDED)
    assert core.sm.offboard_refusals == 5


def test_an_agent_restarted_during_a_landing_resumes_it():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    s.command(CommandKind.LAND)
    s.run(1.0)
    assert s.vehicles[2].flight_mode == "LAND" and s.vehicles[2].in_air
    s.cores[2] = AgentCore(settings_for(s.scn, 2))  # crashed and restarted by systemd mid-landing
    assert s.run(1.0, lambda s: s.phases()[2] is Phase.LANDING), s.phases()
    assert s.run(20.0, lambda s: s.phases()[2] is Phase.LANDED), s.phases()


def test_a_land_after_the_takeover_holds_while_px4_still_reports_the_pilot_mode():
    """MAVSDK reports PX4's mode from its heartbeat (1 Hz): after the operator's LAND is accepted it
    still says POSCTL for up to a second. That is no new takeover (the chaos row 'pilot takeover' saw
    LANDING -> PILOT 20 ms after the LAND)."""
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    s.run(1.0)
    v = s.vehicles[2]
    v.px4_mode = "POSCTL"
    assert s.run(0.1, lambda s: s.phases()[2] is Phase.PILOT), s.phases()
    s.run(1.0)
    act = v.act

    def act_reported_late(kind: ActionKind, altitude: float | None) -> bool:
        ok = act(kind, altitude)
        if kind is ActionKind.LAND:
            v.px4_mode = "POSCTL"  # accepted, PX4 lands; the report still shows the old mode
        return ok

    v.act = act_reported_late  # type: ignore[method-assign]
    _ground(s, CommandKind.LAND)
    seen: list[Phase] = []
    s.run(0.8, lambda s: seen.append(s.phases()[2]) and False)
    assert Phase.LANDING in seen and seen[-1] is Phase.LANDING, seen
    v.px4_mode = None  # the next heartbeat: LAND
    s.run(0.3)
    assert s.phases()[2] is Phase.LANDING
    v.px4_mode = "POSCTL"  # once PX4 has reported Land, the pilot's switch is a takeover again
    assert s.run(0.1, lambda s: s.phases()[2] is Phase.PILOT), s.phases()


def test_px4_returning_by_itself_while_the_swarm_hovers_or_resumes_is_autopilot():
    """In HOVER PX4's own Return was never seen (HOVER has no action to be 'done'); in a FORMATION
    resumed from FAILSAFE_HOLD a mode other than OFFBOARD counted only once OFFBOARD had been seen (the
    'PX4 RTL' chaos row: PX4's Return came while drone 4 held on a load-stale own state)."""
    s = SteppedSwarm(_scn())
    s.run(0.5)
    s.command(CommandKind.TAKEOFF)
    assert s.run(30, lambda s: all(p is Phase.HOVER for p in s.phases().values())), s.phases()
    s.vehicles[3].px4_mode = "RETURN_TO_LAUNCH"
    assert s.run(0.1, lambda s: s.phases()[3] is Phase.AUTOPILOT), s.phases()
    s.run(1.0)
    assert s.phases()[3] is Phase.AUTOPILOT and s.outputs[3].setpoint is None

    # Resumed FORMATION (from FAILSAFE_HOLD), offboard start not yet done: a Return reported now is PX4's.
    sm = FlightStateMachine(takeoff_altitude_m=10.0, phase=Phase.FORMATION)
    flying = VehicleStatus(connected=True, healthy=True, armed=True, in_air=True, altitude_m=10.0,
                           flight_mode="RETURN_TO_LAUNCH")
    actions = sm.step(0.0, flying, CommandKind.START, Assessment(Verdict.OK, ""))
    assert sm.phase is Phase.AUTOPILOT and [a.kind for a in actions] == [ActionKind.RELEASE]
