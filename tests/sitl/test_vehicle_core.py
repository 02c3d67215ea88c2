"""The PX4-like state machine without sockets or wall clock: VehicleCore alone, and the launcher's
physics step fast-forwarded with Launcher.advance() (the same code the real-time loop runs)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from sitl.estimate import EstimateParams
from sitl.launcher import Launcher, line_specs
from sitl.modes import FORCE_DISARM_MAGIC, FlightMode, LandedState
from sitl.vehicle import VehicleCore
from sitl.wind import WindParams

ACC, TMP, DEN, UNS = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                      mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED)
ARM, TAKEOFF, LAND, SET_MODE = (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF,
                                mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_DO_SET_MODE)
NAN7 = (math.nan,) * 7
OFFBOARD = (1.0, 6.0, 0.0, 0, 0, 0, 0)
HOLD = (1.0, 4.0, 3.0, 0, 0, 0, 0)
ORIGIN = (0.0, 0.0, 0.0)


@pytest.fixture
def sim() -> Launcher:
    launcher = Launcher(line_specs(1), base_port=9, physics_hz=200.0)  # never started: no traffic
    yield launcher
    launcher.close()


def cmd(sim: Launcher, c: int, *p: float) -> int:
    p7 = (*p, *([0.0] * (7 - len(p))))
    return sim.cores[0].command(sim.sim_time, c, p7, tuple(sim.plant.position[0].tolist()))


def test_heartbeat_mode_encoding_matches_px4() -> None:
    core = VehicleCore()
    assert core.mode.custom_mode == 0x03040000  # what PX4 SITL sends disarmed on the ground
    assert core.base_mode == 29 and core.system_status == mavlink.MAV_STATE_STANDBY
    assert FlightMode.OFFBOARD.custom_mode == 6 << 16
    assert FlightMode.LAND.custom_mode == (6 << 24) | (4 << 16)


def test_offboard_needs_a_live_setpoint_stream() -> None:
    core = VehicleCore()
    assert core.command(0.0, SET_MODE, OFFBOARD, ORIGIN) == TMP  # nothing streamed yet
    core.setpoint(0.0, None, (1.0, 0.0, 0.0))
    assert core.command(1.5, SET_MODE, OFFBOARD, ORIGIN) == TMP  # stale: older than COM_OF_LOSS_T
    core.setpoint(1.6, None, (1.0, 0.0, 0.0))
    assert core.command(1.7, SET_MODE, OFFBOARD, ORIGIN) == ACC
    assert core.mode is FlightMode.OFFBOARD
    assert not core.setpoint(1.8, (math.nan, 0.0, 0.0), None)  # nothing usable: ignored


def test_arming_rules() -> None:
    core = VehicleCore()
    core.position_valid = False
    assert core.command(0.0, ARM, (1, 0, 0, 0, 0, 0, 0), ORIGIN) == DEN
    core.position_valid = True
    assert core.command(0.0, ARM, (1, 0, 0, 0, 0, 0, 0), ORIGIN) == ACC and core.armed
    assert core.command(0.0, ARM, (7, 0, 0, 0, 0, 0, 0), ORIGIN) == DEN  # out of range
    core.landed = False
    assert core.command(0.0, ARM, (0, 0, 0, 0, 0, 0, 0), ORIGIN) == DEN  # no disarm in the air
    assert core.command(0.0, ARM, (0, FORCE_DISARM_MAGIC, 0, 0, 0, 0, 0), ORIGIN) == ACC
    assert not core.armed
    assert core.command(0.0, 4242, NAN7, ORIGIN) == UNS
    assert core.command(0.0, SET_MODE, (1, 3, 0, 0, 0, 0, 0), ORIGIN) == TMP  # POSCTL: no RC


def run_until(sim: Launcher, done, limit_s: float, step_s: float = 0.01) -> float:
    """Advance in steps until done() (True) or limit_s; the sim time then."""
    end = sim.sim_time + limit_s
    while not done() and sim.sim_time < end:
        sim.advance(step_s)
    return sim.sim_time


def fly_to(sim: Launcher, alt_m: float) -> None:
    """Arm, take off to alt_m above home and settle in Hold."""
    core = sim.cores[0]
    sim.set_param(1, "MIS_TAKEOFF_ALT", alt_m)
    assert cmd(sim, ARM, 1) == ACC and cmd(sim, TAKEOFF, *NAN7) == ACC
    run_until(sim, lambda: core.mode is FlightMode.HOLD, 30.0)
    sim.advance(3.0)
    assert sim.plant.position[0, 2] == pytest.approx(-alt_m, abs=0.12)


# PX4 SITL + SIH, arm and takeoff to 8 m, 11 flights (docs/sitl.md): liftoff 3.6-4.4 s after the arm
# command, 1 m at 5.2-6.2 s, "landed" cleared at 1.75-2.0 s, Hold (within NAV_MC_ALT_RAD) at 10.3-11.1 s.
PX4_LIFTOFF_S = (3.6, 4.4)
PX4_ONE_METRE_S = (5.2, 6.2)
PX4_HOLD_8M_S = (10.3, 11.1)


def test_takeoff_spools_up_ramps_and_climbs_like_px4(sim: Launcher) -> None:
    core = sim.cores[0]
    sim.set_param(1, "MIS_TAKEOFF_ALT", 8.0)
    assert cmd(sim, ARM, 1) == ACC
    assert cmd(sim, TAKEOFF, *NAN7) == ACC
    sim.advance(1.0)  # COM_SPOOLUP_TIME: motors idle
    assert core.landed_state is LandedState.ON_GROUND and core.mode is FlightMode.TAKEOFF
    t_lift = run_until(sim, lambda: sim.plant.velocity[0, 2] < -0.05, 10.0)
    assert core.landed_state is LandedState.TAKEOFF  # PX4's land detector saw the thrust first
    assert PX4_LIFTOFF_S[0] <= t_lift <= PX4_LIFTOFF_S[1]
    t_1m = run_until(sim, lambda: sim.plant.position[0, 2] < -1.0, 10.0)
    assert PX4_ONE_METRE_S[0] <= t_1m <= PX4_ONE_METRE_S[1]
    assert -sim.plant.velocity[0, 2] < 1.5  # still accelerating at MPC_TKO_SPEED / MPC_TKO_RAMP_T
    t_hold = run_until(sim, lambda: core.mode is FlightMode.HOLD, 15.0)
    assert PX4_HOLD_8M_S[0] - 0.3 <= t_hold <= PX4_HOLD_8M_S[1]
    assert -sim.plant.position[0, 2] == pytest.approx(8.0 - 0.8, abs=0.05)  # NAV_MC_ALT_RAD
    assert core.landed_state is LandedState.IN_AIR
    heights = []
    for _ in range(400):  # 4 s of Hold
        sim.advance(0.01)
        heights.append(-sim.plant.position[0, 2])
    # PX4 SIH overshoots its takeoff altitude by 0.07-0.17 m (truth, 5-13 m) and settles back.
    assert 7.97 <= max(heights) < 8.15 and heights[-1] == pytest.approx(8.0, abs=0.1)
    # Absolute (AMSL) takeoff altitude in param7, as MAVLink defines it; in the air: no spool-up.
    assert cmd(sim, TAKEOFF, *NAN7[:6], sim.homes[0].alt_m + 11.0) == ACC
    sim.advance(0.5)
    assert sim.plant.velocity[0, 2] < -0.05  # climbing at once, accelerating at 0.5 m/s^2
    sim.advance(9.0)
    assert sim.plant.position[0, 2] == pytest.approx(-11.0, abs=0.12)


def test_takeoff_waits_for_the_spool_up_after_a_late_arm(sim: Launcher) -> None:
    core = sim.cores[0]
    assert cmd(sim, TAKEOFF, *NAN7) == ACC  # told first, armed later: the clock starts at arming
    sim.advance(5.0)
    assert cmd(sim, ARM, 1) == ACC
    t0 = sim.sim_time
    t_lift = run_until(sim, lambda: sim.plant.velocity[0, 2] < -0.05, 10.0)
    assert PX4_LIFTOFF_S[0] <= t_lift - t0 <= PX4_LIFTOFF_S[1]
    run_until(sim, lambda: core.mode is FlightMode.HOLD, 15.0)
    sim.advance(3.0)
    assert sim.plant.position[0, 2] == pytest.approx(-2.5, abs=0.03)  # PX4 MIS_TAKEOFF_ALT


def test_offboard_loss_with_hold_configured_stops_the_drone_and_says_so(sim: Launcher) -> None:
    core = sim.cores[0]
    sim.set_param(1, "COM_OF_LOSS_T", 0.5)
    sim.set_param(1, "COM_OBL_RC_ACT", 5)  # Hold: the field setting (docs/sitl.md)
    fly_to(sim, 2.5)
    for _ in range(40):  # 2 s of 20 Hz velocity setpoints, then the agent falls silent
        core.setpoint(sim.sim_time, None, (0.0, 2.0, 0.0))
        if core.mode is not FlightMode.OFFBOARD:
            assert cmd(sim, SET_MODE, *OFFBOARD[:3]) == ACC
        sim.advance(0.05)
    assert core.mode is FlightMode.OFFBOARD
    v_before = sim.plant.velocity[0, 1]
    assert v_before > 1.5
    sim.advance(0.45)
    assert core.mode is FlightMode.OFFBOARD  # not yet: 0.5 s have not passed since the last one
    sim.advance(0.1)
    assert core.mode is FlightMode.HOLD and core.failsafe
    assert core.system_status == mavlink.MAV_STATE_CRITICAL
    sim.advance(6.0)  # PX4's velocity loop brakes in seconds, not at once
    assert abs(sim.plant.velocity[0, 1]) < 0.05  # stopped instead of flying on at 2 m/s
    # Setpoints coming back do not re-enter offboard by themselves (PX4 neither).
    core.setpoint(sim.sim_time, None, (0.0, 2.0, 0.0))
    sim.advance(0.2)
    assert core.mode is FlightMode.HOLD


def test_land_descends_like_px4_touches_down_then_disarms(sim: Launcher) -> None:
    core = sim.cores[0]
    fly_to(sim, 10.0)
    assert cmd(sim, LAND) == ACC
    t0 = sim.sim_time
    rows = []  # (height, descent rate)
    while not core.landed and sim.sim_time < t0 + 30:
        sim.advance(0.02)
        rows.append((-sim.plant.position[0, 2], sim.plant.velocity[0, 2]))
        if len(rows) == 50:
            assert core.landed_state is LandedState.LANDING
    h, vz = np.array(rows).T

    def band(lo: float, hi: float) -> float:
        return float(np.median(vz[(h >= lo) & (h < hi)]))

    # PX4 SIH from 10 m (truth): 1.2-1.5 m/s above 7 m, 0.8 at 5-6 m, 0.55-0.75 at 1-5 m, crawl
    # 0.3 below 0.8 m (MPC_LAND_ALT3 with SIH's range finder).
    assert 1.0 < band(7.0, 9.0) < 1.5
    assert band(5.0, 6.0) == pytest.approx(0.78, abs=0.1)
    assert band(1.2, 4.5) == pytest.approx(0.7, abs=0.03)  # MPC_LAND_SPEED below MPC_LAND_ALT2
    assert band(0.1, 0.8) == pytest.approx(0.3, abs=0.05)  # MPC_LAND_CRWL below MPC_LAND_ALT3
    touchdown = t0 + 0.02 * (int(np.argmax(h < VehicleCore.TOUCHDOWN_HEIGHT_M)) + 1)
    assert core.landed and core.armed and sim.plant.position[0, 2] == pytest.approx(0.0, abs=1e-6)
    assert sim.sim_time - touchdown == pytest.approx(VehicleCore.TOUCHDOWN_CONFIRM_S, abs=0.1)
    assert 14.5 <= sim.sim_time - t0 <= 16.5  # PX4 SIH: ON_GROUND 15.5 s after LAND from 10 m
    sim.advance(1.9)
    assert core.armed  # COM_DISARM_LAND = 2 s
    sim.advance(0.2)
    assert not core.armed and core.mode is FlightMode.HOLD  # PX4 shows Hold again once disarmed


def test_preflight_auto_disarm(sim: Launcher) -> None:
    core = sim.cores[0]
    cmd(sim, ARM, 1)
    sim.advance(9.9)
    assert core.armed
    sim.advance(0.2)
    assert not core.armed  # COM_DISARM_PRFLT = 10 s, like PX4


def test_deterministic_when_seeded() -> None:
    def fly(seed: int) -> np.ndarray:
        sim = Launcher(line_specs(3), base_port=9, wind=WindParams(mean_mps=2.0, max_mps=3.0), seed=seed)
        try:
            for c in sim.cores:
                c.command(0.0, ARM, (1, 0, 0, 0, 0, 0, 0), ORIGIN)
                c.command(0.0, TAKEOFF, NAN7, ORIGIN)
            sim.advance(6.0)
            return sim.plant.position.copy()
        finally:
            sim.close()

    a, b, c = fly(3), fly(3), fly(4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.allclose(a[0], a[1] - [0, 3, 0])  # vehicles 3 m apart feel different wind


def test_ground_is_solid_and_idle_vehicles_do_not_slide(sim: Launcher) -> None:
    sim.set_wind(WindParams(mean_mps=5.0, max_mps=6.0))
    cmd(sim, ARM, 1)
    sim.advance(2.0)
    assert np.array_equal(sim.plant.position[0], [0.0, 0.0, 0.0])
    sim.cores[0].setpoint(sim.sim_time, None, (0.0, 0.0, 2.0))  # commanded into the ground
    cmd(sim, SET_MODE, *OFFBOARD[:3])
    sim.advance(1.0)
    assert sim.plant.position[0, 2] <= 0.0


commands = st.sampled_from([ARM, TAKEOFF, LAND, SET_MODE, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                            mavlink.MAV_CMD_NAV_LOITER_UNLIM, 0, 31337])
floats = st.floats(allow_nan=True, allow_infinity=True, width=32)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(commands, st.lists(floats, min_size=7, max_size=7),
                          st.tuples(floats, floats, floats)), max_size=12))
def test_any_command_sequence_keeps_the_state_sane(seq: list) -> None:
    sim = Launcher(line_specs(1), base_port=9)
    try:
        core = sim.cores[0]
        for c, p, v in seq:
            r = core.command(sim.sim_time, c, tuple(p), tuple(sim.plant.position[0].tolist()))
            assert r in (ACC, TMP, DEN, UNS)
            core.setpoint(sim.sim_time, None, v)
            sim.advance(0.1)
            assert np.isfinite(sim.plant.position).all() and np.isfinite(sim.plant.velocity).all()
            assert sim.plant.position[0, 2] <= 0.0
            assert isinstance(core.mode, FlightMode)
    finally:
        sim.close()


def lose_offboard(sim: Launcher, velocity: tuple[float, float, float] = (0.0, 0.5, 0.0)) -> float:
    """Fly offboard for 2 s at `velocity` (20 Hz setpoints), then go silent; the last setpoint's time."""
    core = sim.cores[0]
    for _ in range(40):
        core.setpoint(sim.sim_time, None, velocity)
        if core.mode is not FlightMode.OFFBOARD:
            assert cmd(sim, SET_MODE, *OFFBOARD[:3]) == ACC
        sim.advance(0.05)
    assert core.mode is FlightMode.OFFBOARD
    return core.offboard_sp.t


# PX4 SITL + SIH without RC, each value flown: 0-2 (Position/Altitude/Stabilized need RC) and 3 run
# Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm, 0.97-1.02 s after the last setpoint, with no Hold
# first (COM_FAIL_ACT_T does not delay this failsafe).
OBL_OUTCOMES = {0: FlightMode.RTL, 1: FlightMode.RTL, 2: FlightMode.RTL, 3: FlightMode.RTL, 4: FlightMode.LAND,
                5: FlightMode.HOLD, 6: "terminated", 7: "disarmed"}


@pytest.mark.parametrize("action", sorted(OBL_OUTCOMES))
def test_offboard_loss_runs_com_obl_rc_act_at_once(sim: Launcher, action: int) -> None:
    core = sim.cores[0]
    if action != 0:  # 0 is PX4's default: the test also pins that the default is PX4's
        sim.set_param(1, "COM_OBL_RC_ACT", action)
    fly_to(sim, 8.0)
    t_last = lose_offboard(sim)
    seen = []
    while sim.sim_time < t_last + 1.5:
        sim.advance(sim.dt)
        state = "terminated" if core.terminated else "disarmed" if not core.armed else core.mode
        if not seen or seen[-1][1] != state:
            seen.append((sim.sim_time, state))
    # One switch, straight from Offboard to the action, in the first step after COM_OF_LOSS_T.
    assert [st for _, st in seen] == [FlightMode.OFFBOARD, OBL_OUTCOMES[action]], seen
    assert 1.0 < core.failsafe_t - t_last <= 1.0 + sim.dt + 1e-9  # COM_OF_LOSS_T, checked every step
    assert seen[1][0] == pytest.approx(core.failsafe_t + sim.dt)  # the step that switched
    if action == 6:
        assert core.armed and core.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION
        assert core.mode is FlightMode.OFFBOARD  # PX4 keeps reporting the mode it was in
    elif action == 7:
        assert core.mode is FlightMode.OFFBOARD and core.system_status == mavlink.MAV_STATE_UNINIT
    else:
        assert core.failsafe and core.system_status == mavlink.MAV_STATE_CRITICAL


@pytest.mark.parametrize(("rcl", "mode"), [(1, FlightMode.HOLD), (3, FlightMode.LAND), (7, FlightMode.HOLD)])
def test_offboard_loss_in_a_manual_setting_runs_the_rc_loss_action(sim: Launcher, rcl: int, mode: FlightMode) -> None:
    sim.set_param(1, "COM_OBL_RC_ACT", 1)  # Altitude mode: needs RC, which the stub never has
    sim.set_param(1, "NAV_RCL_ACT", rcl)
    fly_to(sim, 5.0)
    t_last = lose_offboard(sim)
    run_until(sim, lambda: sim.cores[0].mode is not FlightMode.OFFBOARD, 3.0, sim.dt)
    assert sim.cores[0].mode is mode and 1.0 < sim.cores[0].failsafe_t - t_last <= 1.0 + sim.dt + 1e-9


def test_default_offboard_loss_near_home_lands_at_home_without_climbing(sim: Launcher) -> None:
    core = sim.cores[0]
    fly_to(sim, 8.0)
    lose_offboard(sim, (0.0, 2.0, 0.0))  # ~4 m east of home: inside RTL_MIN_DIST (10 m)
    run_until(sim, lambda: core.mode is FlightMode.RTL, 3.0)
    assert core.landed_state is LandedState.LANDING  # PX4: "RTL: land at destination" at once
    top = -sim.plant.position[0, 2]
    highest = top
    while core.armed and sim.sim_time < 60:
        sim.advance(0.05)
        highest = max(highest, -sim.plant.position[0, 2])
    assert highest < top + 0.3  # no climb to RTL_RETURN_ALT
    assert not core.armed and np.hypot(*sim.plant.position[0, :2]) < 0.5  # landed at home


def test_after_an_offboard_loss_landing_px4_needs_a_mode_change_to_arm(sim: Launcher) -> None:
    core = sim.cores[0]
    sim.set_param(1, "COM_OBL_RC_ACT", 4)  # Land
    fly_to(sim, 3.0)
    lose_offboard(sim)
    run_until(sim, lambda: not core.armed, 30.0)
    # PX4 returns to the user's last mode that allows arming: Offboard, which cannot run without
    # setpoints: not armable, heartbeat UNINIT, until the user picks another mode.
    assert not core.armed and core.mode is FlightMode.OFFBOARD
    assert not core.armable and core.system_status == mavlink.MAV_STATE_UNINIT
    assert cmd(sim, ARM, 1) == DEN
    assert cmd(sim, SET_MODE, *HOLD[:3]) == ACC
    assert core.armable and core.system_status == mavlink.MAV_STATE_STANDBY
    assert cmd(sim, ARM, 1) == ACC


def test_flight_termination_is_latched(sim: Launcher) -> None:
    core = sim.cores[0]
    sim.set_param(1, "COM_OBL_RC_ACT", 6)
    fly_to(sim, 5.0)
    lose_offboard(sim)
    run_until(sim, lambda: core.terminated, 3.0)
    run_until(sim, lambda: sim.plant.position[0, 2] > -0.01, 20.0)  # motors off: it falls
    sim.advance(5.0)
    assert core.armed and core.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION
    assert sim.plant.position[0, 2] == pytest.approx(0.0, abs=1e-6)
    for c, p in ((TAKEOFF, NAN7), (LAND, ()), (SET_MODE, HOLD[:3]), (mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, ())):
        assert cmd(sim, c, *p) == DEN
    core.setpoint(sim.sim_time, None, (0.0, 0.0, -2.0))
    sim.advance(1.0)
    assert sim.plant.position[0, 2] == pytest.approx(0.0, abs=1e-6)  # nothing makes it fly again
    assert cmd(sim, ARM, 0, FORCE_DISARM_MAGIC) == ACC and not core.armed
    assert cmd(sim, ARM, 1) == DEN  # PX4: "Flight termination active" until reboot


def test_return_to_launch_climbs_flies_home_lands_and_disarms(sim: Launcher) -> None:
    core = sim.cores[0]
    sim.set_param(1, "RTL_RETURN_ALT", 8.0)
    fly_to(sim, 2.5)
    core.setpoint(sim.sim_time, (20.0, -10.0, -4.0), None)
    cmd(sim, SET_MODE, *OFFBOARD[:3])
    for _ in range(150):  # a 10 Hz position setpoint stream (offboard needs it to stay alive)
        core.setpoint(sim.sim_time, (20.0, -10.0, -4.0), None)
        sim.advance(0.1)
    assert core.mode is FlightMode.OFFBOARD
    assert np.allclose(sim.plant.position[0], [20.0, -10.0, -4.0], atol=0.2)
    assert cmd(sim, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ACC
    highest = 0.0
    for _ in range(600):
        sim.advance(0.1)
        highest = min(highest, float(sim.plant.position[0, 2]))
        if not core.armed:
            break
    assert highest == pytest.approx(-8.0, abs=0.3)  # climbed to RTL_RETURN_ALT first
    assert not core.armed and core.landed
    assert np.hypot(*sim.plant.position[0, :2]) < 1.0  # landed at home


def test_estimate_errors_are_on_the_reports_not_on_the_truth() -> None:
    est = EstimateParams(white_position_m=0.01, white_velocity_mps=0.02)
    sim = Launcher(line_specs(2), base_port=9, seed=5, estimate=est, estimate_hz=200.0)
    try:
        dp, dv = [], []
        for _ in range(500):
            sim.advance(sim.dt)
            for i, view in enumerate(link.view for link in sim.links):
                dp.append(np.subtract(view.pos, sim.plant.position[i]))
                dv.append(np.subtract(view.vel, sim.plant.velocity[i]))
        dp_a, dv_a = np.array(dp), np.array(dv)
        assert np.allclose(dp_a.std(axis=0), 0.01, rtol=0.1) and np.allclose(dv_a.std(axis=0), 0.02, rtol=0.1)
        assert np.all(np.abs(dp_a.mean(axis=0)) < 0.002)
        assert not np.allclose(dp_a[0::2], dp_a[1::2])  # each vehicle its own draw
        assert not sim.plant.position.any()  # idle on the ground: the truth stays exactly 0
    finally:
        sim.close()
    with pytest.raises(ValueError, match="estimate_hz"):
        Launcher(line_specs(1), base_port=9, estimate_hz=0.0)


class _ShiftingEstimate:
    """An estimate error that reads `before` until `switch_s` of sim time, then `after`."""

    def __init__(self, sim: Launcher, before: tuple[float, float, float], after: tuple[float, float, float],
                 switch_s: float) -> None:
        self.sim, self.before, self.after, self.switch_s = sim, np.array([before]), np.array([after]), switch_s
        self.position_error, self.velocity_error = self.before.copy(), np.zeros((1, 3))

    def step(self, true_velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.position_error = self.before if self.sim.sim_time < self.switch_s else self.after
        return self.position_error, self.velocity_error


def test_px4_takes_off_from_and_holds_on_its_estimate() -> None:
    """PX4 sets home where its estimate stands at arming and climbs MIS_TAKEOFF_ALT above it; Hold
    keeps the *estimate* on the target, so when the estimate's error changes the truth moves and the
    reported position does not (docs/decisions/0123: the field rehearsal's band misses came from a
    stub that did the opposite)."""
    sim = Launcher(line_specs(1), base_port=9, physics_hz=200.0)
    try:
        # Reads 0.4 m high (and off north/east) at arming; 10 s later the error is the other way.
        sim.estimate = _ShiftingEstimate(sim, (0.3, -0.2, -0.4), (-0.3, 0.2, 0.3), switch_s=12.0)  # type: ignore[assignment]
        core = sim.cores[0]
        reported = lambda: sim.plant.position[0] + sim.estimate.position_error[0]  # noqa: E731
        sim.set_param(1, "MIS_TAKEOFF_ALT", 5.0)
        assert core.command(sim.sim_time, ARM, (1.0, 0, 0, 0, 0, 0, 0), tuple(reported().tolist())) == ACC
        assert core.command(sim.sim_time, TAKEOFF, NAN7, tuple(reported().tolist())) == ACC
        run_until(sim, lambda: core.mode is FlightMode.HOLD, 20.0)
        assert sim.sim_time < 12.0
        sim.advance(12.0 - sim.sim_time + 6.0)  # 6 s of Hold after the estimate's error changed
        est, truth = reported(), sim.plant.position[0]
        assert est[2] == pytest.approx(-0.4 - 5.0, abs=0.1)  # 5 m above the home it estimated
        assert est[:2] == pytest.approx([0.3, -0.2], abs=0.05)  # held where it believed it was
        assert truth == pytest.approx([0.6, -0.4, -5.7], abs=0.1)  # the truth carries the difference
    finally:
        sim.close()
