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
from sitl.vehicle import FORCE_DISARM_MAGIC, FlightMode, LandedState, VehicleCore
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


def test_takeoff_to_mis_takeoff_alt_then_hold(sim: Launcher) -> None:
    core = sim.cores[0]
    assert cmd(sim, ARM, 1) == ACC
    assert cmd(sim, TAKEOFF, *NAN7) == ACC
    sim.advance(1.5)  # MPC_TKO_RAMP_T: the climb rate ramps up over 3 s
    assert core.landed_state is LandedState.TAKEOFF
    sim.advance(6.0)
    assert core.mode is FlightMode.HOLD and core.landed_state is LandedState.IN_AIR
    assert sim.plant.position[0, 2] == pytest.approx(-2.5, abs=0.2)  # PX4 MIS_TAKEOFF_ALT
    sim.advance(3.0)
    assert sim.plant.position[0, 2] == pytest.approx(-2.5, abs=0.03)
    # Absolute (AMSL) takeoff altitude in param7, as MAVLink defines it.
    assert cmd(sim, TAKEOFF, *NAN7[:6], sim.homes[0].alt_m + 6.0) == ACC
    sim.advance(8.0)
    assert sim.plant.position[0, 2] == pytest.approx(-6.0, abs=0.05)


def test_offboard_loss_falls_back_to_hold_and_says_so(sim: Launcher) -> None:
    core = sim.cores[0]
    sim.set_param(1, "COM_OF_LOSS_T", 0.5)
    cmd(sim, ARM, 1)
    cmd(sim, TAKEOFF, *NAN7)
    sim.advance(8.0)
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


def test_land_touchdown_then_auto_disarm_after_com_disarm_land(sim: Launcher) -> None:
    core = sim.cores[0]
    cmd(sim, ARM, 1)
    cmd(sim, TAKEOFF, *NAN7)
    sim.advance(8.0)
    assert cmd(sim, LAND) == ACC
    sim.advance(1.0)
    assert core.landed_state is LandedState.LANDING
    vz = sim.plant.velocity[0, 2]
    assert vz == pytest.approx(0.7, abs=0.1)  # MPC_LAND_SPEED below MPC_LAND_ALT2
    t = 0.0
    while not core.landed and t < 10:
        sim.advance(0.05)
        t += 0.05
    assert core.landed and core.armed and sim.plant.position[0, 2] == pytest.approx(0.0, abs=1e-6)
    sim.advance(1.9)
    assert core.armed  # COM_DISARM_LAND = 2 s
    sim.advance(0.2)
    assert not core.armed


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


@pytest.mark.parametrize(("action", "mode"), [(0, FlightMode.HOLD), (3, FlightMode.RTL), (4, FlightMode.LAND),
                                              (5, FlightMode.HOLD)])
def test_offboard_loss_action_follows_com_obl_rc_act(sim: Launcher, action: int, mode: FlightMode) -> None:
    core = sim.cores[0]
    sim.set_param(1, "COM_OBL_RC_ACT", action)
    cmd(sim, ARM, 1)
    cmd(sim, TAKEOFF, *NAN7)
    sim.advance(8.0)
    core.setpoint(sim.sim_time, None, (0.0, 0.0, 0.0))
    assert cmd(sim, SET_MODE, *OFFBOARD[:3]) == ACC
    sim.advance(1.2)
    assert core.mode is mode and core.failsafe


def test_return_to_launch_climbs_flies_home_lands_and_disarms(sim: Launcher) -> None:
    core = sim.cores[0]
    sim.set_param(1, "RTL_RETURN_ALT", 8.0)
    cmd(sim, ARM, 1)
    cmd(sim, TAKEOFF, *NAN7)
    sim.advance(8.0)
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
