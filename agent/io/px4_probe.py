"""Read a Px4Snapshot (agent/px4_preflight.py) from an autopilot through MAVSDK: its param plugin and telemetry.

One MAVSDK instance of its own (before the agent starts, it is the only user of the link). Parameters
are read one by one (an unknown name times out after MAVSDK's retries, ~3 s, and is reported as "no
answer"); telemetry takes the first sample of each stream; the clock offset is this computer's wall
clock at receipt minus SYSTEM_TIME's UNIX time (MAVSDK's `unix_epoch_time`), the median of a few.
"""

from __future__ import annotations

import asyncio
import contextlib
import statistics
import time
from collections.abc import AsyncIterator
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from agent.px4_preflight import INT_PARAMS, PARAMS, Px4Snapshot

HEALTH_FIELDS = ("is_local_position_ok", "is_global_position_ok", "is_home_position_ok", "is_armable")


class ProbeError(RuntimeError):
    pass


async def _first(gen: AsyncIterator[Any], timeout_s: float) -> Any:
    async def take() -> Any:
        async for x in gen:
            return x
        return None

    try:
        return await asyncio.wait_for(take(), timeout_s)
    except Exception:  # a timeout, or a stream the vehicle does not send: reported as missing
        return None


async def _clock_offset(telemetry: TelemetryAsync, samples: int, timeout_s: float) -> float | None:
    offsets: list[float] = []

    async def collect() -> None:
        async for us in telemetry.subscribe_unix_epoch_time():
            offsets.append(time.time() - float(us) / 1e6)
            if len(offsets) >= samples:
                return

    with contextlib.suppress(Exception):  # fewer samples than asked: the median of those that came
        await asyncio.wait_for(collect(), timeout_s)
    return statistics.median(offsets) if offsets else None


async def read_params(system: Any) -> dict[str, float | None]:
    """PARAMS one by one through MAVSDK's param plugin (None: no answer, or another type)."""
    param = ParamAsync(system)
    params: dict[str, float | None] = {}
    for name in PARAMS:
        try:
            params[name] = float(await (param.get_param_int(name) if name in INT_PARAMS
                                        else param.get_param_float(name)))
        except Exception:  # MAVSDK's ParamError: no answer, or another type
            params[name] = None
    return params


async def probe(url: str, connect_timeout_s: float = 20.0, stream_timeout_s: float = 5.0) -> Px4Snapshot:
    d = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await d.add_any_connection(url)
        system = await d.first_autopilot(timeout_s=connect_timeout_s)
        if system is None:
            raise ProbeError(f"no autopilot on {url} within {connect_timeout_s:.0f} s")
        tel = TelemetryAsync(system)
        params = await read_params(system)
        bat = await _first(tel.subscribe_battery(), stream_timeout_s)
        gps = await _first(tel.subscribe_gps_info(), stream_timeout_s)
        health = await _first(tel.subscribe_health(), stream_timeout_s)
        offset = await _clock_offset(tel, 3, stream_timeout_s)
        return Px4Snapshot(
            params=params,
            battery_v=float(bat.voltage_v) if bat is not None else None,
            battery_pct=float(bat.remaining_percent) if bat is not None else None,
            gps_fix=int(gps.fix_type) if gps is not None else None,
            satellites=int(gps.num_satellites) if gps is not None else None,
            health={k: bool(getattr(health, k)) for k in HEALTH_FIELDS} if health is not None else {},
            clock_offset_s=offset)
    finally:
        d.destroy()
