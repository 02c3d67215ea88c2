"""The stub is the batch plant behind MAVLink, not a second model.

One open-loop offboard velocity sequence is flown through MAVSDK -> MAVLink -> stub, and the same
sequence is fed straight into sitl.plant.PointMassPlant:
1. step-exact: replaying the setpoints the stub applied, step by step, through a fresh plant
   reproduces the stub's trajectory to rounding (1e-9 m): the stub adds no dynamics of its own;
2. end to end: the scripted sequence (as the agent meant it, with ideal timing) through the plant
   gives the displacement MAVSDK observed within 5 cm. The only difference is when the setpoint
   changes land on the physics grid (asyncio sleep jitter + MAVSDK's 20 Hz re-send, a few ms at
   <= 1 m/s, i.e. ~1 cm per switch) plus float32 telemetry.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from sitl_helpers import mavsdk_vehicle, ned, takeoff, wait_healthy

from sitl.launcher import VehicleSpec
from sitl.plant import PlantParams, PointMassPlant

SEQUENCE: list[tuple[tuple[float, float, float], float]] = [
    ((1.0, 0.0, 0.0), 3.0),
    ((0.0, 0.8, -0.5), 2.0),
    ((-0.5, 0.0, 0.3), 1.5),
    ((0.0, 0.0, 0.0), 3.0),
]
# A non-default plant (jerk limit, quadratic drag, longer latency) so a stub that silently used
# its own model, or the default parameters, could not pass.
PLANT = PlantParams(velocity_time_constant_s=0.35, max_jerk_mps3=20.0, quadratic_drag_per_m=0.05,
                    latency_s=0.04, drag_per_s=0.2)


@pytest.mark.sitl
@pytest.mark.asyncio
@pytest.mark.timeout(90)
async def test_stub_trajectory_equals_plant_trajectory(make_launcher) -> None:
    launcher = make_launcher(specs=[VehicleSpec(1, (0.0, 0.0, 0.0), PLANT)], record=True)
    async with mavsdk_vehicle(launcher.urls[0]) as drone:
        action, offboard, tel = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
        await wait_healthy(tel)
        await tel.set_rate_position_velocity_ned(50.0)
        await takeoff(action, tel, 5.0)
        await asyncio.sleep(3.0)  # settle in Hold: the takeoff ends 0.15 m short, still converging
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        p0 = await ned(tel)
        for (vn, ve, vd), duration in SEQUENCE:
            await offboard.set_velocity_ned(VelocityNedYaw(vn, ve, vd, 0.0))
            await asyncio.sleep(duration)
        moved = await ned(tel) - p0
        p_end_telemetry = await ned(tel)
        await offboard.stop()
        trace = list(launcher.trace)  # the flight ends here: landing is tested in test_mavsdk_flight

    # 1. Step-exact replay of what the stub applied, from the first airborne step.
    first = next(k for k, (_, _, _, inert) in enumerate(trace) if 0 not in inert)
    plant = PointMassPlant([PLANT], launcher.dt)
    end = next(k for k in range(first, len(trace)) if 0 in trace[k][3]) if any(
        0 in tr[3] for tr in trace[first:]) else len(trace)
    worst = 0.0
    for _, vsp, pos_after, _ in trace[first:end]:
        plant.step(vsp[:1], np.zeros((1, 3)))
        worst = max(worst, float(np.abs(plant.position[0] - pos_after[0]).max()))
    assert end - first > 1000  # the whole flight, not a few steps
    assert worst < 1e-9, worst

    # 2. The scripted sequence through the plant directly, from hover at rest.
    direct = PointMassPlant([PLANT], launcher.dt)
    for v, duration in SEQUENCE:
        for _ in range(round(duration / launcher.dt)):
            direct.step(np.array([v]), np.zeros((1, 3)))
    expected = direct.position[0]
    assert np.linalg.norm(moved - expected) < 0.05, (moved, expected)
    assert np.linalg.norm(moved) > 2.5  # and it did fly somewhere
    assert np.isfinite(p_end_telemetry).all()
