"""What the autopilot says about itself, for the operator and the agent: battery, GPS, EKF, flight mode, clock.

One task per MAVSDK telemetry stream, each keeping the latest value (a stream that never comes leaves
its value unknown). The agent reads `battery_pct` for its land-on-low-battery layer and `clock` for
transit compensation (agent/clock_sync.py); the diag message carries `info()` to the ground station,
whose dashboard shows it per drone.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

from agent.clock_sync import ClockOffset

log = logging.getLogger("ddsmc.vehicle")


@dataclass(frozen=True)
class VehicleInfo:
    mode: str = ""
    """PX4's flight mode as MAVSDK names it (OFFBOARD, HOLD, LAND, ...); empty: unknown."""
    battery_v: float = math.nan
    battery_pct: float = math.nan
    gps_fix: int = 0
    satellites: int = 0
    ekf_ok: bool = False
    """Local, global and home position all reported ok."""
    armed: bool = False
    clock_offset_ms: float = math.nan


class VehicleWatch:
    def __init__(self, drone_id: int, on_clock_message: Callable[[str], None] | None = None) -> None:
        self.drone_id = drone_id
        self.clock = ClockOffset()
        self.battery_pct: float | None = None
        self._info: dict[str, Any] = {}
        self.seen: set[str] = set()
        """The streams that have delivered at least one sample."""
        self._clock_first = True
        self._on_clock_message = on_clock_message
        self._tasks: list[asyncio.Task[None]] = []

    def info(self) -> VehicleInfo:
        return VehicleInfo(clock_offset_ms=1e3 * self.clock.offset_s, **self._info)

    @property
    def mode(self) -> str:
        """PX4's flight mode as `info().mode` has it, without building the whole record (read every tick)."""
        return str(self._info.get("mode", ""))

    def start(self, telemetry: Any) -> None:
        streams: dict[str, Callable[[], AsyncIterator[Any]]] = {
            "battery": telemetry.subscribe_battery, "gps": telemetry.subscribe_gps_info,
            "health": telemetry.subscribe_health, "mode": telemetry.subscribe_flight_mode,
            "clock": telemetry.subscribe_unix_epoch_time, "armed": telemetry.subscribe_armed}
        for name, sub in streams.items():
            self._tasks.append(asyncio.create_task(self._follow(name, sub), name=f"telemetry-{name}"))

    def stop(self) -> None:
        for t in self._tasks:
            t.cancel()

    async def _follow(self, name: str, subscribe: Callable[[], AsyncIterator[Any]]) -> None:
        with contextlib.suppress(Exception):  # a missing stream just leaves its value unknown
            async for x in subscribe():
                self.on(name, x, time.time())

    def on(self, name: str, x: Any, wall: float) -> None:
        """One telemetry sample (public for tests: the stream's value as MAVSDK gives it)."""
        self.seen.add(name)
        if name == "battery":
            if x.remaining_percent is not None:
                self.battery_pct = float(x.remaining_percent)
                self._info.update(battery_pct=float(x.remaining_percent), battery_v=float(x.voltage_v))
        elif name == "gps":
            self._info.update(gps_fix=int(x.fix_type), satellites=int(x.num_satellites))
        elif name == "health":
            self._info["ekf_ok"] = bool(x.is_local_position_ok and x.is_global_position_ok and x.is_home_position_ok)
        elif name == "armed":
            self._info["armed"] = bool(x)
        elif name == "mode":
            self._info["mode"] = str(getattr(x, "name", x))
        elif name == "clock" and x:
            off = wall - float(x) / 1e6
            if self._clock_first:
                self._clock_first = False
                log.info("drone %d: clock %+.1f ms from PX4's GPS time", self.drone_id, 1e3 * off)
            msg = self.clock.add(off)
            if msg is not None:
                log.warning("drone %d: %s", self.drone_id, msg)
