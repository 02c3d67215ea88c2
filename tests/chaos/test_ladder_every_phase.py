"""The failsafe ladder acts in every airborne phase (issue 17, item 2): battery in HOLD, a restart in the
air without a leader, a stuck takeoff, no battery reading. Stepped swarms (no sockets) and Hypothesis
on the pure ladder."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from agent.runtime.core import AgentCore
from agent.runtime.failsafe import OK, Assessment, Verdict
from agent.runtime.ladder import JUDGED, POWERED, SEVERITY, FailsafeLadder, LadderSettings, battery_assessment
from agent.runtime.state_machine import ActionKind
from agent.runtime.types import CommandKind, Phase
from tests.agent.stepped import SteppedSwarm, settings_for, three_drones


def _scn():
    return three_drones("ladder")


def test_low_battery_in_hold_lands():
    s = SteppedSwarm(_scn(), land_battery_pct=15.0)
    s.fly_to_formation()
    s.command(CommandKind.HOLD)
    assert s.run(1.0, lambda s: s.phases()[2] is Phase.HOLD)
    s.battery[2] = 5.0
    assert s.run(0.2, lambda s: s.phases()[2] is Phase.LANDING), s.phases()
    assert "battery critical 5 %" in s.cores[2].level_reason
    assert s.phases()[1] is Phase.HOLD and s.phases()[3] is Phase.HOLD


def test_low_battery_during_takeoff_lands():
    s = SteppedSwarm(_scn(), land_battery_pct=15.0)
    s.run(0.5)
    s.command(CommandKind.TAKEOFF)
    assert s.run(5, lambda s: s.phases()[3] is Phase.TAKEOFF and s.vehicles[3].p[2] < -2)
    s.battery[3] = 12.0
    assert s.run(0.2, lambda s: s.phases()[3] is Phase.LANDING), s.phases()
    assert "battery 12 % below 15 %" in s.cores[3].level_reason


def test_restart_in_the_air_without_leader_lands_after_the_hold_timeout():
    s = SteppedSwarm(_scn(), hold_before_land_s=5.0)
    s.fly_to_formation()
    s.run(2.0)
    s.leader_on = False
    # Drone 3's agent restarts while the vehicle flies (PX4 holds it): a fresh core, same vehicle.
    s.cores[3] = AgentCore(settings_for(s.scn, 3, hold_before_land_s=5.0))
    assert s.run(3.0, lambda s: s.phases()[3] is Phase.HOLD), s.phases()
    held_at = s.now
    assert s.run(10.0, lambda s: s.phases()[3] is Phase.LANDING), s.phases()
    assert 4.5 <= s.now - held_at <= 6.0
    assert "no path to the leader" in s.cores[3].level_reason
    assert s.run(20.0, lambda s: s.phases()[3] is Phase.LANDED), s.phases()


def test_stuck_takeoff_lands_after_the_takeoff_timeout():
    s = SteppedSwarm(_scn(), takeoff_timeout_s=20.0)
    v = s.vehicles[2]
    act = v.act

    def short_takeoff(kind: ActionKind, altitude: float | None) -> bool:
        # The vehicle climbs to 1 m short of what was asked (a weak motor, a wrong altitude reference).
        return act(kind, None if altitude is None else altitude - 1.0)

    v.act = short_takeoff  # type: ignore[method-assign]
    s.run(0.5)
    s.command(CommandKind.TAKEOFF)
    assert s.run(15, lambda s: s.phases()[1] is Phase.HOVER and s.phases()[3] is Phase.HOVER)
    assert s.phases()[2] is Phase.TAKEOFF
    took_off_at = s.cores[2].sm.entered_t
    assert s.run(20, lambda s: s.phases()[2] is Phase.LANDING), s.phases()
    assert 20.0 <= s.now - took_off_at <= 20.1
    assert "takeoff not done after 20 s" in s.cores[2].level_reason


def test_no_battery_reading_is_a_warning_in_the_record():
    s = SteppedSwarm(_scn(), land_battery_pct=15.0)
    s.fly_to_formation()
    s.run(11.0)
    assert any("no battery reading" in w for w in s.outputs[1].failsafe.warnings)
    s.battery[1] = 80.0
    s.run(0.1)
    assert s.outputs[1].failsafe.warnings == ()
    s.battery[1] = 20.0
    s.run(0.1)
    assert s.outputs[1].failsafe.warnings == ("battery low 20 % (lands below 15 %)",)
    assert s.phases()[1] is Phase.FORMATION


# -- the pure ladder ----------------------------------------------------------------------------

BAD = Assessment(Verdict.HOLD, "own state stale")
PHASES = [Phase.TAKEOFF, Phase.HOVER, Phase.HOLD, Phase.FORMATION, Phase.FAILSAFE_HOLD, Phase.LANDING,
          Phase.READY, Phase.LANDED]
STEP = st.tuples(st.floats(0.0, 3.0), st.sampled_from(PHASES), st.booleans(),
                 st.none() | st.floats(0.0, 100.0))


@settings(max_examples=300, deadline=None)
@given(st.lists(STEP, min_size=1, max_size=60))
def test_ladder_properties(steps):
    ls = LadderSettings(hold_before_land_s=5.0, land_battery_pct=15.0, takeoff_timeout_s=20.0)
    lad = FailsafeLadder(ls)
    now, entered, last_phase = 0.0, 0.0, None
    bad_run_start: float | None = None
    for dt, phase, good, battery in steps:
        now += dt
        if phase is not last_phase:
            entered, last_phase = now, phase
        inputs = OK if good else BAD
        if good or phase not in JUDGED:
            bad_run_start = None
        elif bad_run_start is None:
            bad_run_start = now
        out = lad.judge(now, phase, entered, inputs, battery).assessment
        low, _ = battery_assessment(battery, ls.land_battery_pct)
        assert out.reason
        # The most severe cause wins: never milder than the battery in a powered phase.
        if phase in POWERED and low is not None:
            assert out.verdict is Verdict.LAND and "battery" in out.reason
        # Bad formation inputs in a judged phase hold at least, and land after the hold timeout.
        if phase in JUDGED and not good:
            assert SEVERITY[out.verdict] >= SEVERITY[Verdict.HOLD]
            assert bad_run_start is not None
            if now - bad_run_start >= ls.hold_before_land_s:
                assert out.verdict is Verdict.LAND
        if phase is Phase.TAKEOFF and now - entered >= ls.takeoff_timeout_s:
            assert out.verdict is Verdict.LAND
        # Nothing acts without a cause: good inputs, a good or unknown battery, a takeoff in time.
        takeoff_late = phase is Phase.TAKEOFF and now - entered >= ls.takeoff_timeout_s
        if (good or phase not in JUDGED) and (low is None or phase not in POWERED) and not takeoff_late:
            assert out.verdict is Verdict.OK
        # LANDING and the ground are never escalated or held by the ladder.
        if phase not in POWERED and phase not in JUDGED:
            assert out.verdict is Verdict.OK


def test_battery_grades():
    assert battery_assessment(None, 15.0) == (None, None)
    assert battery_assessment(float("nan"), 15.0) == (None, None)
    assert battery_assessment(50.0, 15.0) == (None, None)
    assert battery_assessment(20.0, 15.0)[1] == "battery low 20 % (lands below 15 %)"
    low, _ = battery_assessment(14.0, 15.0)
    assert low is not None and low.verdict is Verdict.LAND and "landing" in low.reason
    crit, _ = battery_assessment(7.0, 15.0)
    assert crit is not None and "landing now" in crit.reason
