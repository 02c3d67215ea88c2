"""Several vehicles in one launcher, each with its own home and local origin; telemetry rates."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from sitl_helpers import connect, count_for, first, land_and_disarm, latest, takeoff, wait_healthy

from sitl.geo import SwarmFrame

pytestmark = [pytest.mark.sitl, pytest.mark.asyncio]


@pytest.mark.timeout(120)
async def test_three_vehicles_own_origins_common_swarm_frame(make_launcher) -> None:
    launcher = make_launcher(3)
    frame = SwarmFrame()  # the shared swarm origin (PX4 SITL default home)
    conns = [await connect(url) for url in launcher.urls]
    try:
        drones = [s for _, s in conns]
        tels = [TelemetryAsync(s) for s in drones]
        await asyncio.gather(*(wait_healthy(t) for t in tels))
        homes = [await latest(t.subscribe_home()) for t in tels]
        home_ned = np.array([frame.to_ned(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m) for h in homes])
        # Vehicles power up 3 m apart on a west-east line: distinct homes...
        assert np.allclose(home_ned, [[0, 0, 0], [0, 3, 0], [0, 6, 0]], atol=0.05), home_ned
        # ...and every local frame starts at its own home, so local positions all read ~0.
        for t in tels:
            pv = await latest(t.subscribe_position_velocity_ned())
            assert abs(pv.position.north_m) < 0.01 and abs(pv.position.east_m) < 0.01

        actions = [ActionAsync(s) for s in drones]
        await asyncio.gather(*(takeoff(a, t, 3.0) for a, t in zip(actions, tels, strict=True)))

        # Fly all three to one swarm-frame column 2 m apart at x = 4 m, using only what a real agent
        # has: its GPS/home and the shared swarm origin (never "local origins are equal").
        goals_swarm = np.array([[4.0, 1.0 + 2.0 * k, -4.0] for k in range(3)])
        offboards = [OffboardAsync(s) for s in drones]
        for k, (ob, h) in enumerate(zip(offboards, home_ned, strict=True)):
            local_goal = goals_swarm[k] - h  # swarm = home + local (frames are parallel)
            await ob.set_position_ned(PositionNedYaw(*local_goal.tolist(), 0.0))
            await ob.start()
        await asyncio.sleep(8.0)
        for k, t in enumerate(tels):
            pos = await latest(t.subscribe_position())
            swarm = frame.to_ned(pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m)
            assert np.linalg.norm(swarm - goals_swarm[k]) < 0.3, (k, swarm)
            # The launcher's ground truth agrees with what GPS told the agent.
            truth = np.array(launcher.state(k + 1)["swarm_ned"])
            assert np.linalg.norm(truth - swarm) < 0.05
        for ob in offboards:
            await ob.stop()
        await asyncio.gather(*(land_and_disarm(a, t) for a, t in zip(actions, tels, strict=True)))
        assert [launcher.state(i)["armed"] for i in (1, 2, 3)] == [False, False, False]
        # System ids are 1..N, one per vehicle, as PX4 SITL instances.
        assert sorted(launcher.state(i)["sysid"] for i in (1, 2, 3)) == [1, 2, 3]
    finally:
        for d, _ in conns:
            d.destroy()


@pytest.mark.timeout(60)
async def test_telemetry_rate_requests_are_honoured(make_launcher) -> None:
    launcher = make_launcher(1)
    d, drone = await connect(launcher.urls[0])
    try:
        tel = TelemetryAsync(drone)
        await wait_healthy(tel)
        for hz in (50.0, 10.0, 2.0):
            await tel.set_rate_position_velocity_ned(hz)  # LOCAL_POSITION_NED
            await tel.set_rate_position(hz)  # GLOBAL_POSITION_INT
            await asyncio.sleep(0.3)
            n_local = await count_for(tel.subscribe_position_velocity_ned(), 2.0)
            n_global = await count_for(tel.subscribe_position(), 2.0)
            for n in (n_local, n_global):
                assert abs(n / 2.0 - hz) <= max(1.0, 0.15 * hz), (hz, n_local, n_global)
        assert launcher.state(1)["stream_hz"]["32"] == pytest.approx(2.0)
        await tel.set_rate_battery(5.0)
        await asyncio.sleep(0.3)
        assert 8 <= await count_for(tel.subscribe_battery(), 2.0) <= 12
        # The vehicle stays healthy (no starvation of other streams).
        await first(tel.subscribe_health_all_ok(), lambda ok: ok, 3.0)
    finally:
        d.destroy()
