"""Real MAVSDK (mavsdk.asyncio, no mocks) flies the SITL stub exactly as it would fly PX4."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync
from sitl_helpers import first, land_and_disarm, latest, mavsdk_vehicle, ned, takeoff, wait_healthy

from sitl.plant import PlantParams, PointMassPlant

pytestmark = [pytest.mark.sitl, pytest.mark.asyncio]


def plant_displacement(segments: list[tuple[tuple[float, float, float], float]], dt: float = 1 / 200,
                       params: PlantParams | None = None) -> np.ndarray:
    """Drive the shared plant directly with a velocity setpoint sequence from rest; final offset."""
    plant = PointMassPlant([params or PlantParams()], dt)
    for v, duration in segments:
        for _ in range(round(duration / dt)):
            plant.step(np.array([v]), np.zeros((1, 3)))
    return plant.position[0].copy()


@pytest.mark.timeout(120)
async def test_full_flight_takeoff_offboard_velocity_hold_land(make_launcher) -> None:
    launcher = make_launcher(1)
    async with mavsdk_vehicle(launcher.urls[0]) as drone:
        action, offboard, tel = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
        await wait_healthy(tel)
        assert await latest(tel.subscribe_flight_mode()) == FlightMode.HOLD  # PX4 idles in Hold
        assert await latest(tel.subscribe_landed_state()) == LandedState.ON_GROUND
        await tel.set_rate_position_velocity_ned(50.0)

        await takeoff(action, tel, 10.0)
        assert await latest(tel.subscribe_landed_state()) == LandedState.IN_AIR
        p_hover = await ned(tel)
        assert abs(p_hover[2] + 10.0) < 0.3

        # Offboard: a setpoint must be streaming before start (MAVSDK itself also insists).
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        assert await first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 3.0)
        p0 = await ned(tel)
        await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(4.0)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(2.5)
        moved = await ned(tel) - p0
        expected = plant_displacement([((1.0, 0.0, 0.0), 4.0), ((0.0, 0.0, 0.0), 2.5)])
        # Tolerance: setpoint switch timing jitter (asyncio sleep + 20 Hz MAVSDK resend) ~ 1-3 cm.
        assert abs(moved[0] - expected[0]) < 0.1, (moved, expected)
        assert abs(moved[1]) < 0.05 and abs(moved[2]) < 0.1, moved
        # The integrated amount: 4 s at 1 m/s less PX4's velocity lag (0.55 s loop, 0.24 s dead time and
        # attitude lag), part of it made up after the stop.
        assert 3.0 < moved[0] < 4.2

        await offboard.stop()
        await action.hold()
        assert await first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 3.0)
        p_hold = await ned(tel)
        await asyncio.sleep(2.0)
        assert np.linalg.norm(await ned(tel) - p_hold) < 0.3  # hold keeps position

        await land_and_disarm(action, tel)
        p_end = await ned(tel)
        assert abs(p_end[2]) < 0.05  # on the ground, not below it
        assert np.hypot(*(p_end[:2] - p_hold[:2])) < 0.5  # landed where it held
        state = launcher.state(1)
        assert not state["armed"] and state["landed_state"] == "ON_GROUND"


@pytest.mark.timeout(90)
async def test_offboard_loss_failsafe_when_agent_dies(make_launcher) -> None:
    launcher = make_launcher(1, specs=None)
    # The field setting (docs/sitl.md): a dead agent leaves its drone hovering where it was, instead
    # of PX4's default Return flying it home through the swarm.
    launcher.set_param(1, "COM_OBL_RC_ACT", 5)
    async with mavsdk_vehicle(launcher.urls[0]) as drone:
        action, offboard, tel = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
        await wait_healthy(tel)
        await takeoff(action, tel, 3.0)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 0.0))
        await offboard.start()
        await asyncio.sleep(2.0)
        assert launcher.state(1)["mode"] == "OFFBOARD"
        # The agent dies (process gone): MAVSDK stops re-sending the last setpoint.
    t_dead = launcher.sim_time
    for _ in range(40):
        await asyncio.sleep(0.1)
        if launcher.state(1)["mode"] == "HOLD":
            break
    state = launcher.state(1)
    t_fs = state["t"] - t_dead
    assert state["mode"] == "HOLD" and state["failsafe"], state
    assert 0.9 <= t_fs <= 1.6, t_fs  # COM_OF_LOSS_T = 1 s
    await asyncio.sleep(3.0)
    state = launcher.state(1)
    assert np.linalg.norm(state["velocity_ned"]) < 0.2  # stopped, not drifting at 1 m/s east
    assert state["armed"] and state["landed_state"] == "IN_AIR"
    # A new agent sees Hold and can take over again.
    async with mavsdk_vehicle(launcher.urls[0]) as drone:
        action, tel = ActionAsync(drone), TelemetryAsync(drone)
        assert await latest(tel.subscribe_flight_mode()) == FlightMode.HOLD
        await land_and_disarm(action, tel)


@pytest.mark.timeout(60)
async def test_offboard_loss_when_setpoints_dropped_is_reported_to_mavsdk(make_launcher) -> None:
    launcher = make_launcher(1)
    async with mavsdk_vehicle(launcher.urls[0]) as drone:
        action, offboard, tel = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
        await wait_healthy(tel)
        await takeoff(action, tel, 2.5)
        await offboard.set_velocity_ned(VelocityNedYaw(0.5, 0.0, 0.0, 0.0))
        await offboard.start()
        launcher.set_fault(1, "drop_setpoints")
        loop = asyncio.get_running_loop()
        t0, sim0 = loop.time(), launcher.state(1)["t"]
        # PX4's default COM_OBL_RC_ACT (0, Position mode) needs RC; without it PX4 returns.
        await first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH, 3.0)
        seen = loop.time() - t0
        st = launcher.state(1)
        assert st["failsafe"]
        # Two delays, each bounded by its own cause (their sum is not: 2.001 s broke a 2.0 s bound).
        # The failsafe: COM_OF_LOSS_T after the last setpoint, checked every physics step.
        loss = st["failsafe_t"] - st["setpoint_t"]
        assert 1.0 < loss <= 1.0 + 1.0 / launcher.physics_hz + 1e-9
        # Its report: MAVSDK reads the mode from HEARTBEAT, sent at 1 Hz as PX4 sends it, so within
        # one period of the switch, plus delivery (sim time runs at wall-clock rate here).
        report = seen - (st["failsafe_t"] - sim0)
        assert -0.05 < report < 1.0 + 0.15
        await offboard.stop()
        launcher.set_fault(1, "drop_setpoints", on=False)
        await land_and_disarm(action, tel)
        assert math.isfinite(launcher.state(1)["local_ned"][0])


@pytest.mark.timeout(90)
async def test_goto_location_and_return_to_launch(make_launcher) -> None:
    from sitl.geo import TangentPlane

    launcher = make_launcher(1)
    launcher.set_param(1, "RTL_RETURN_ALT", 6.0)
    async with mavsdk_vehicle(launcher.urls[0]) as drone:
        action, tel = ActionAsync(drone), TelemetryAsync(drone)
        await wait_healthy(tel)
        home = await latest(tel.subscribe_home())
        await takeoff(action, tel, 4.0)
        plane = TangentPlane(launcher.homes[0])
        lat, lon, alt = plane.to_geodetic(6.0, -4.0, -5.0)
        await action.goto_location(lat, lon, alt, 0.0)  # DO_REPOSITION, absolute altitude
        p = await first(tel.subscribe_position_velocity_ned(),
                        lambda pv: abs(pv.position.north_m - 6.0) < 0.2 and abs(pv.position.east_m + 4.0) < 0.2
                        and abs(pv.position.down_m + 5.0) < 0.2, 20.0)
        assert p is not None
        await action.return_to_launch()
        assert await first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH, 3.0)
        await first(tel.subscribe_armed(), lambda a: not a, 45.0)
        pos = await latest(tel.subscribe_position())
        assert abs(pos.latitude_deg - home.latitude_deg) < 1e-5 and abs(pos.longitude_deg - home.longitude_deg) < 1e-5
