"""Helpers for flying vehicles with the real MAVSDK in tests (imported by the test modules)."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

T = TypeVar("T")


async def connect(url: str, timeout_s: float = 10.0) -> tuple[Mavsdk, Any]:
    """A GROUND_STATION Mavsdk connected to the first autopilot on `url`."""
    d = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await d.add_any_connection(url)
    system = await d.first_autopilot(timeout_s=timeout_s)
    if system is None:
        d.destroy()
        raise TimeoutError(f"no autopilot on {url} within {timeout_s} s")
    return d, system


@contextlib.asynccontextmanager
async def mavsdk_vehicle(url: str, timeout_s: float = 10.0) -> AsyncIterator[Any]:
    d, system = await connect(url, timeout_s)
    try:
        yield system
    finally:
        d.destroy()


async def first(gen: AsyncIterator[T], pred: Callable[[T], bool], timeout_s: float) -> T:
    """The first item of a MAVSDK subscription that satisfies pred (TimeoutError otherwise)."""

    async def scan() -> T:
        async for item in gen:
            if pred(item):
                return item
        raise AssertionError("subscription ended")

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    finally:
        with contextlib.suppress(Exception):
            await gen.aclose()  # type: ignore[attr-defined]


async def latest(gen: AsyncIterator[T], timeout_s: float = 3.0) -> T:
    return await first(gen, lambda _: True, timeout_s)


async def count_for(gen: AsyncIterator[Any], seconds: float) -> int:
    """How many items a subscription yields in `seconds`."""
    n = 0

    async def scan() -> None:
        nonlocal n
        async for _ in gen:
            n += 1

    with contextlib.suppress(asyncio.TimeoutError):
        await asyncio.wait_for(scan(), seconds)
    with contextlib.suppress(Exception):
        await gen.aclose()  # type: ignore[attr-defined]
    return n


async def wait_healthy(tel: TelemetryAsync, timeout_s: float = 10.0) -> None:
    await first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_local_position_ok
                and h.is_home_position_ok and h.is_armable, timeout_s)


async def ned(tel: TelemetryAsync) -> np.ndarray:
    pv = await latest(tel.subscribe_position_velocity_ned())
    return np.array([pv.position.north_m, pv.position.east_m, pv.position.down_m])


async def takeoff(action: ActionAsync, tel: TelemetryAsync, alt_m: float, timeout_s: float = 30.0) -> None:
    await action.set_takeoff_altitude(alt_m)
    await action.arm()
    await action.takeoff()
    await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > alt_m - 0.3, timeout_s)
    await first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 10.0)


async def land_and_disarm(action: ActionAsync, tel: TelemetryAsync, timeout_s: float = 40.0) -> None:
    await action.land()
    await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, timeout_s)
    await first(tel.subscribe_armed(), lambda a: not a, 10.0)
