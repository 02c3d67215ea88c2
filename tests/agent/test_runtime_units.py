"""Pure runtime pieces alone: tick scheduling, neighbour slots, hop counts, failsafe ladder, takeoff."""

from __future__ import annotations

import math

import pytest

from agent.runtime.failsafe import OK, Verdict, assess_inputs, escalate
from agent.runtime.loop import TickScheduler, lock_reference, loop_stalled, percentile
from agent.runtime.neighbours import LeaderWatch, NeighbourTable, hops_to_leader, transit_time
from agent.runtime.state_machine import HOVER_SETTLE_TIMEOUT_S, ActionKind, FlightStateMachine, VehicleStatus
from agent.runtime.types import NO_PATH, LeaderMsg, Phase, StateMsg


def state(i: int, seq: int, t: float = 0.0, hops: int = 1) -> StateMsg:
    return StateMsg(i, seq, t, (0, 0, -10), (1, 0, 0), Phase.FORMATION, hops, True, False)


def test_scheduler_keeps_phase_without_drift():
    s = TickScheduler(0.02, 10.0)
    now = 10.0
    for _ in range(100):
        s.begin(now)
        now = s.end(now + 0.001)
    assert math.isclose(now, 10.0 + 100 * 0.02)
    assert s.missed == 0 and s.overruns == 0


def test_overrun_skips_whole_periods_instead_of_bursting():
    s = TickScheduler(0.02, 0.0)
    s.begin(0.0)
    nxt = s.end(0.075)          # a 75 ms tick: deadlines 0.02, 0.04 fully passed
    assert s.overruns == 1 and s.missed == 2
    assert math.isclose(nxt, 0.06)   # the late tick runs at once (15 ms late) ...
    s.begin(0.075)
    assert math.isclose(s.jitter_s[-1], 0.015)
    nxt = s.end(0.076)
    assert math.isclose(nxt, 0.08)   # ... and the one after is back on the grid
    ticks_in_window = 2
    assert s.ticks == ticks_in_window


def _locked_run(phase_s: float, jitter_s: float = 0.0, ticks: int = 200, seed: int = 1) -> list[float]:
    """Ticks at 50 Hz against samples at 50 Hz arriving at phase_s (+ jitter); sample -> tick lag."""
    import random

    rng = random.Random(seed)
    s = TickScheduler(0.02, 0.0)
    lags, now = [], 0.0
    for k in range(ticks):
        s.begin(now)
        sample_t = max(x for x in (phase_s + 0.02 * j + rng.uniform(-jitter_s, jitter_s) for j in range(-1, k + 1))
                       if x <= now) if now >= phase_s else None
        if sample_t is not None:
            lags.append(now - sample_t)
            s.align(sample_t, lead_s=0.002)
        now = s.end(now + 0.0005)
    return lags


def test_align_locks_the_tick_to_the_sample_phase():
    for phase in (0.001, 0.007, 0.013, 0.019):
        lags = _locked_run(phase)
        assert lags[0] > 0.0
        assert all(abs(x - 0.002) < 1e-6 for x in lags[-50:]), (phase, lags[-5:])  # 2 ms after its sample


def test_align_never_moves_the_rate_by_more_than_its_bound_and_tolerates_jitter():
    s = TickScheduler(0.02, 0.0)
    s.begin(0.0)
    assert abs(s.align(0.0113)) <= 0.05 * 0.02 + 1e-12  # at most 1 ms per tick
    lags = _locked_run(0.011, jitter_s=0.001, ticks=400)
    tail = lags[-200:]
    assert max(tail) < 0.02 and sum(tail) / len(tail) < 0.006  # near the sample, not a period behind


def test_lock_reference_is_the_stream_that_comes_later_in_the_period():
    T = 0.02
    assert lock_reference(None, None, T) is None
    assert lock_reference(1.000, None, T) == 1.000
    assert lock_reference(1.000, 1.0002, T) == 1.0002   # same burst: the second of the two
    assert lock_reference(1.000, 0.985, T) == 0.985     # velocity 5 ms after position, last period's
    assert lock_reference(1.005, 1.000, T) == 1.005     # position 5 ms after velocity
    # Locked to it, the tick starts lead_s after the later sample, so both are at most lead_s old.
    s = TickScheduler(T, 0.0)
    now = 0.0
    for k in range(300):
        s.begin(now)
        p_t, q_t = (k - 1) * T + 0.003, (k - 1) * T + 0.008   # velocity 5 ms behind position
        s.align(lock_reference(p_t, q_t, T), lead_s=0.002)
        now = s.end(now + 0.0005)
    assert abs((now - 0.008) % T - 0.002) < 1e-6


def test_stats_and_percentile():
    assert percentile([1, 2, 3, 4], 50) == 2.5
    assert math.isnan(percentile([], 99))
    s = TickScheduler(0.02, 0.0)
    s.begin(0.001)
    s.end(0.002)
    assert s.stats()["jitter_p99_ms"] == 1.0


def test_loop_stalled():
    assert not loop_stalled(None, 5.0, 0.2)
    assert not loop_stalled(4.9, 5.0, 0.2)
    assert loop_stalled(4.7, 5.0, 0.2)


def test_neighbour_table_watches_only_its_row_and_keeps_the_newest():
    tab = NeighbourTable([2, 3], timeout_s=0.5)
    assert not tab.update(state(7, 1), 0.0)
    assert tab.update(state(2, 5), 0.0)
    assert not tab.update(state(2, 4), 0.1)       # out of order
    assert not tab.update(state(2, 5), 0.1)       # duplicate
    assert tab.update(state(2, 0, t=10.0), 0.2)   # sender restarted: seq back, clock on
    assert set(tab.fresh(0.6)) == {2}
    assert tab.stale(0.6) == {3}
    assert tab.stale(0.8) == {2, 3}
    p, _ = tab.slot(2).extrapolated(0.3)
    assert math.isclose(p[0], 0.1)


def test_transit_time_is_trusted_only_inside_its_bound():
    assert math.isclose(transit_time(100.004, 100.0, 0.03), 0.004)
    assert transit_time(100.0, 100.0, 0.03) == 0.0
    assert transit_time(99.9, 100.0, 0.03) == 0.0      # sender's clock ahead: no sync
    assert transit_time(101.0, 100.0, 0.03) == 0.0     # a second "in transit": a clock jump, not a delay
    assert transit_time(100.004, 100.0, 0.0) == 0.0    # compensation off


def test_extrapolation_covers_the_transit_but_staleness_does_not():
    tab = NeighbourTable([2], timeout_s=0.5)
    tab.update(state(2, 1), 1.0, transit_s=0.01)       # velocity (1, 0, 0), received at 1.0
    sl = tab.slot(2)
    p, _ = sl.extrapolated(1.02)
    assert math.isclose(p[0], 0.03)                    # 10 ms in transit + 20 ms since receipt
    assert math.isclose(sl.age(1.02), 0.02)            # staleness: the receiver's clock only
    w = LeaderWatch(0.5)
    w.update(LeaderMsg(1, 0.0, 0.0, (0, 0, -10), (2, 0, 0)), 1.0, transit_s=0.005)
    lp, _ = w.fresh(1.0).extrapolated(1.0)
    assert math.isclose(lp[0], 0.01)


def test_leader_watch_timeout():
    w = LeaderWatch(0.5)
    assert w.fresh(0.0) is None
    w.update(LeaderMsg(1, 0.0, 0.0, (0, 0, -10), (0, 0, 0)), 1.0)
    assert w.fresh(1.4) is not None and w.fresh(1.6) is None


def test_hops():
    assert hops_to_leader(True, True, {}, 5) == 1
    assert hops_to_leader(True, False, {}, 5) == NO_PATH
    assert hops_to_leader(False, True, {2: 1, 3: 3}, 5) == 2
    assert hops_to_leader(False, True, {2: NO_PATH}, 5) == NO_PATH
    assert hops_to_leader(False, True, {2: 5}, 5) == NO_PATH  # a count above n is a cycle


def test_failsafe_ladder_order_and_escalation():
    good = dict(own_age_s=0.01, own_values=[0.0] * 6, own_timeout_s=0.3, hops=1, stale_neighbours=[],
                leader_fresh=True, sees_leader=True)
    assert assess_inputs(**good).ok
    assert "no own state" in assess_inputs(**{**good, "own_age_s": None}).reason
    assert "stale" in assess_inputs(**{**good, "own_age_s": 0.5, "hops": NO_PATH}).reason
    assert "not finite" in assess_inputs(**{**good, "own_values": [math.nan] * 6}).reason
    a = assess_inputs(**{**good, "hops": NO_PATH, "leader_fresh": False, "stale_neighbours": [3]})
    assert a.verdict is Verdict.HOLD and "leader stale" in a.reason and "[3]" in a.reason
    assert "controller" in assess_inputs(**{**good, "controller_valid": False}).reason
    assert escalate(a, 0.0, 5.0, 10.0).verdict is Verdict.HOLD
    assert escalate(a, 0.0, 10.0, 10.0).verdict is Verdict.LAND


def _taking_off() -> FlightStateMachine:
    sm = FlightStateMachine(takeoff_altitude_m=10.0)
    sm.phase = Phase.TAKEOFF
    sm.action_done(0.0, ActionKind.TAKEOFF, True)
    return sm


def test_hover_waits_until_the_climb_has_stopped():
    """Within the altitude band but still climbing at takeoff speed is not hovering: START would
    begin formation flight from another geometry than the scenario's."""
    sm = _taking_off()
    sm.step(1.0, VehicleStatus(True, True, True, True, 9.75, 0.45), None, OK)
    assert sm.phase is Phase.TAKEOFF
    sm.step(1.5, VehicleStatus(True, True, True, True, 9.97, 0.05), None, OK)
    assert sm.phase is Phase.HOVER


def test_hover_is_reached_by_a_vehicle_that_never_stops_bobbing():
    sm = _taking_off()
    for k in range(40):
        t = 0.1 * k
        sm.step(t, VehicleStatus(True, True, True, True, 10.1, 0.3 if k % 2 else -0.3), None, OK)
        if sm.phase is Phase.HOVER:
            break
    assert sm.phase is Phase.HOVER
    assert t == pytest.approx(HOVER_SETTLE_TIMEOUT_S)
    assert "still climbing" in sm.transitions[-1].reason


def test_leaving_the_altitude_band_restarts_the_settle_clock():
    sm = _taking_off()
    sm.step(0.0, VehicleStatus(True, True, True, True, 9.8, 0.4), None, OK)
    sm.step(2.0, VehicleStatus(True, True, True, True, 10.5, 0.4), None, OK)   # overshoot, out of band
    sm.step(3.5, VehicleStatus(True, True, True, True, 10.2, -0.4), None, OK)  # back in: the clock starts here
    assert sm.phase is Phase.TAKEOFF
    sm.step(3.5 + HOVER_SETTLE_TIMEOUT_S, VehicleStatus(True, True, True, True, 10.2, -0.4), None, OK)
    assert sm.phase is Phase.HOVER


def _air(alt: float, climb: float, mode: str | None) -> VehicleStatus:
    return VehicleStatus(True, True, True, True, alt, climb, mode)


def test_px4s_finished_takeoff_is_arrival_though_the_estimate_sits_outside_the_band():
    """The clean-clone CI stall (docs/decisions/0123): the estimate read 0.6 m low at arming, so the altitude
    asked for was 0.6 m high and the reported altitude settled 0.58 m above the target, outside the band,
    for as long as the estimate stayed there. PX4 had finished its takeoff (TAKEOFF -> HOLD): HOVER once
    it has held for the settle time."""
    sm = _taking_off()
    sm.step(1.0, _air(4.0, 1.2, "TAKEOFF"), None, OK)
    for k in range(100):  # 10 s holding at 10.58 m: before the fix, TAKEOFF for ever
        sm.step(2.0 + 0.1 * k, _air(10.58, 0.05, "HOLD"), None, OK)
        if sm.phase is Phase.HOVER:
            break
    assert sm.phase is Phase.HOVER and sm.entered_t == pytest.approx(2.0 + HOVER_SETTLE_TIMEOUT_S)
    assert sm.transitions[-1].reason.startswith("PX4's takeoff done, at 10.58 m")


def test_px4s_hold_counts_only_after_its_takeoff_mode_was_seen():
    """HOLD before PX4 reported its takeoff (the 1 Hz heartbeat still shows the mode before the command)
    is not "takeoff done": in the air outside the band the drone stays in TAKEOFF."""
    sm = _taking_off()
    for k in range(50):
        sm.step(0.1 * k, _air(8.0, 0.05, "HOLD"), None, OK)
    assert sm.phase is Phase.TAKEOFF
    sm.step(5.0, _air(8.5, 0.9, "TAKEOFF"), None, OK)
    sm.step(6.0, _air(9.3, 0.6, "HOLD"), None, OK)  # PX4 done 0.7 m low (NAV_MC_ALT_RAD), still climbing
    sm.step(7.0, _air(9.6, 0.1, "HOLD"), None, OK)  # a slow reading of the climb is not the end of it
    assert sm.phase is Phase.TAKEOFF
    sm.step(6.0 + HOVER_SETTLE_TIMEOUT_S, _air(9.9, 0.2, "HOLD"), None, OK)
    assert sm.phase is Phase.HOVER and "climbing at +0.20 m/s after 3 s" in sm.transitions[-1].reason


def test_px4s_finished_takeoff_without_an_altitude_reading_hovers_and_says_so():
    """PX4 done (TAKEOFF -> HOLD) while the altitude telemetry is missing: HOVER after the settle time,
    the reason written without a number it does not have (not a TypeError in the tick)."""
    sm = _taking_off()
    sm.step(1.0, _air(4.0, 1.2, "TAKEOFF"), None, OK)
    sm.step(2.0, VehicleStatus(True, True, True, True, None, None, "HOLD"), None, OK)
    sm.step(2.0 + HOVER_SETTLE_TIMEOUT_S, VehicleStatus(True, True, True, True, None, None, "HOLD"), None, OK)
    assert sm.phase is Phase.HOVER
    assert "PX4's takeoff done, altitude unknown" in sm.transitions[-1].reason


def test_px4s_hold_before_the_takeoff_ack_is_not_arrival():
    sm = FlightStateMachine(takeoff_altitude_m=10.0)
    sm.phase = Phase.TAKEOFF
    sm.step(0.0, _air(10.6, 0.0, "TAKEOFF"), None, OK)  # the ACK has not come: the mode says nothing yet
    sm.step(1.0, _air(10.6, 0.0, "HOLD"), None, OK)
    assert sm.phase is Phase.TAKEOFF


# -- the tick planner ------------------------------------------------------------------------
def test_planner_runs_at_once_on_a_fresh_sample_and_aligns_only_to_new_arrivals():
    from agent.runtime.loop import Run, TickPlanner

    p = TickPlanner(0.02, 50.0)
    first = p.plan(10.0005, 10.0, 10.0)
    assert isinstance(first, Run) and first.align_to == 10.0 and not first.waited
    again = p.plan(10.0010, 10.0, 10.0)          # the same sample: nothing new to lock to
    assert isinstance(again, Run) and again.align_to is None
    nxt = p.plan(10.0205, 10.02, 10.021)          # the later of the two streams is the reference
    assert isinstance(nxt, Run) and nxt.align_to == 10.021
    assert p.waits == 0


def test_planner_waits_for_a_late_sample_but_never_longer_than_its_bound():
    from agent.runtime.loop import Run, TickPlanner, Wait

    p = TickPlanner(0.02, 50.0, late_sample_wait_s=0.004, poll_s=0.0005)
    now, pos_t = 10.0, 9.985                       # the newest sample is 15 ms old: the previous period's
    w = p.plan(now, pos_t, pos_t)
    assert isinstance(w, Wait) and w.until == pytest.approx(10.0005)
    # The sample arrives 1.2 ms later: the tick runs on it, after a wait, locked to it.
    r = p.plan(10.0012, 10.0011, 10.0011)
    assert isinstance(r, Run) and r.waited and r.align_to == 10.0011 and p.waits == 1
    # A dead stream: the wait ends at its bound, and the next tick starts a new (counted) wait.
    t = 10.02
    while isinstance(plan := p.plan(t, 10.0011, 10.0011), Wait):
        assert plan.until <= 10.02 + 0.004 + 1e-12
        t = plan.until
    assert t == pytest.approx(10.024) and plan.waited and p.waits == 2


def test_planner_without_phase_lock_never_waits_or_aligns():
    from agent.runtime.loop import Run, TickPlanner

    for p in (TickPlanner(0.02, 50.0, phase_lock=False), TickPlanner(0.02, 30.0)):  # off, or 30 Hz vs 50 Hz
        r = p.plan(10.0, 9.9, 9.9)
        assert isinstance(r, Run) and r.align_to is None and p.waits == 0


def test_overruns_are_reported_at_most_every_five_seconds_and_gate_the_watchdog():
    from agent.runtime.loop import OverrunReport

    o = OverrunReport()
    assert o.check(0.0, 0, 0) == (False, None)
    overran, msg = o.check(1.0, 1, 0)
    assert overran and msg is not None and "1 overruns" in msg
    assert o.check(2.0, 2, 1) == (True, None)   # counted, not logged again within 5 s
    assert o.check(3.0, 2, 1) == (False, None)  # no new overrun: the watchdog may be pinged
    assert o.check(6.5, 3, 1)[1] is not None


def test_a_silent_drone_is_avoided_where_it_coasts_to_not_where_it_last_reported():
    from agent.runtime.neighbours import Slot, obstacle_state
    from agent.runtime.types import Phase, StateMsg

    sl = Slot(StateMsg(2, 1, 0.0, (10.0, 0.0, -5.0), (1.0, 0.0, 0.0), Phase.FORMATION, 1, True, False), 100.0)
    fresh = obstacle_state(sl, 100.3, timeout_s=0.5, coast_s=1.0, memory_s=300.0)
    assert fresh is not None and fresh[0].tolist() == pytest.approx([10.3, 0.0, -5.0]) and fresh[1][0] == 1.0
    coasting = obstacle_state(sl, 100.7, timeout_s=0.5, coast_s=1.0, memory_s=300.0)
    assert coasting is not None and coasting[0][0] == pytest.approx(10.7) and coasting[1][0] == 1.0
    parked = obstacle_state(sl, 103.0, timeout_s=0.5, coast_s=1.0, memory_s=300.0)
    assert parked is not None and parked[0][0] == pytest.approx(11.0) and parked[1].tolist() == [0.0, 0.0, 0.0]
    assert obstacle_state(sl, 500.0, timeout_s=0.5, coast_s=1.0, memory_s=300.0) is None
    # PX4's Hold stops it only ~0.75 s of its speed further on (a slow velocity loop): the guard takes
    # the point of that stretch closest to the guarding drone, ahead, behind or beside it.
    kw = dict(timeout_s=0.5, coast_s=1.0, memory_s=300.0, brake_s=0.75)
    ahead = obstacle_state(sl, 103.0, toward=(20.0, 0.0, -5.0), **kw)  # type: ignore[arg-type]
    behind = obstacle_state(sl, 103.0, toward=(0.0, 0.0, -5.0), **kw)  # type: ignore[arg-type]
    beside = obstacle_state(sl, 103.0, toward=(11.5, 2.0, -5.0), **kw)  # type: ignore[arg-type]
    assert ahead is not None and ahead[0][0] == pytest.approx(11.75)
    assert behind is not None and behind[0][0] == pytest.approx(11.0)
    assert beside is not None and beside[0][0] == pytest.approx(11.5) and beside[1].tolist() == [0.0, 0.0, 0.0]
    flying = obstacle_state(sl, 100.7, toward=(20.0, 0.0, -5.0), **kw)  # type: ignore[arg-type]
    assert flying is not None and flying[0][0] == pytest.approx(10.7)  # still on its setpoint: no stretch yet
