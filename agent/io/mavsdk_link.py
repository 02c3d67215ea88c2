"""MAVSDK 4.x adapter: telemetry in (converted to the swarm frame), actions and offboard out.

Own position comes from GLOBAL_POSITION_INT (MAVSDK `position`) converted to the swarm NED frame
about the configured swarm origin (pymap3d's WGS-84 formulas); never from LOCAL_POSITION_NED, whose
origin is each vehicle's own home (a few metres apart between drones). Velocity is NED (origin-free), from
`position_velocity_ned`, which carries floats rather than GLOBAL_POSITION_INT's cm/s integers.
Both rates are requested explicitly (MAV_CMD_SET_MESSAGE_INTERVAL).

Safety notes:
* After the first `set_velocity_ned` MAVSDK re-sends the last setpoint at 20 Hz by itself until
  `offboard.stop()`. `hold()` therefore first zeroes the setpoint, then stops offboard (PX4 falls
  back to Hold); the watchdog thread uses `zero_velocity_from_thread()` when the event loop stalls.
* `close()` never calls `Mavsdk.destroy()` while a command still awaits its ACK (that hangs the
  process at exit): it waits for in-flight commands first.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

log = logging.getLogger("ddsmc.mavsdk")

Vec = np.ndarray

UNUSED_STREAM_HZ = 1.0


class LinkError(RuntimeError):
    pass


class GeoToSwarm:
    """Geodetic (lat, lon, AMSL) -> swarm NED about the swarm origin (AMSL treated as ellipsoidal,
    as the SITL stub does; the same convention both ways keeps the frame exact).

    pymap3d's WGS-84 formulas (geodetic2ecef, then the ECEF difference rotated into the origin's
    local frame, as pymap3d.geodetic2ned does), with the origin's ECEF position and sines computed
    once: 2 µs a sample instead of pymap3d's 13 µs on numpy scalars, on MAVSDK's callback thread
    50 times a second. Agrees with pymap3d to 1e-8 m (ECEF rounding) (tests/agent/test_mavsdk_link.py)."""

    def __init__(self, origin: tuple[float, float, float]) -> None:
        self.origin = origin
        lat0, lon0 = math.radians(origin[0]), math.radians(origin[1])
        self._x0, self._y0, self._z0 = _geodetic2ecef(lat0, lon0, origin[2])
        self._sin_lat0, self._cos_lat0 = math.sin(lat0), math.cos(lat0)
        self._sin_lon0, self._cos_lon0 = math.sin(lon0), math.cos(lon0)

    def __call__(self, lat: float, lon: float, alt: float) -> Vec:
        x, y, z = _geodetic2ecef(math.radians(lat), math.radians(lon), alt)
        u, v, w = x - self._x0, y - self._y0, z - self._z0
        t = self._cos_lon0 * u + self._sin_lon0 * v
        east = -self._sin_lon0 * u + self._cos_lon0 * v
        up = self._cos_lat0 * t + self._sin_lat0 * w
        north = -self._sin_lat0 * t + self._cos_lat0 * w
        return np.array([north, east, -up])


_WGS84_A = 6378137.0
_WGS84_B = 6356752.31424518
"""WGS-84 semi-major and semi-minor axes (m), as pymap3d's Ellipsoid.from_name("wgs84") has them."""


def _geodetic2ecef(lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    """pymap3d.geodetic2ecef in radians on WGS-84, on floats."""
    n = _WGS84_A**2 / math.hypot(_WGS84_A * math.cos(lat), _WGS84_B * math.sin(lat))
    return ((n + alt) * math.cos(lat) * math.cos(lon), (n + alt) * math.cos(lat) * math.sin(lon),
            (n * (_WGS84_B / _WGS84_A) ** 2 + alt) * math.sin(lat))


class MavsdkLink:
    def __init__(self, url: str, origin: tuple[float, float, float]) -> None:
        self.url = url
        self.to_swarm = GeoToSwarm(origin)
        self.mavsdk: Mavsdk | None = None
        self.system: Any = None
        self.action: ActionAsync | None = None
        self.offboard: OffboardAsync | None = None
        self.telemetry: TelemetryAsync | None = None
        self.streaming = False
        """True once a setpoint has been set and until offboard.stop(): MAVSDK is re-sending one."""
        self.nonfinite_setpoints = 0
        """Setpoints refused by set_velocity_now's last-line check (sent as zero instead)."""
        self._tasks: list[asyncio.Task[None]] = []
        self._in_flight = 0
        self._stream_lock = threading.Lock()
        self._pos_slot: tuple[Vec, float] | None = None
        self._vel_slot: tuple[Vec, float] | None = None
        self._taken: tuple[float, float] = (-1.0, -1.0)
        self._unsubscribe: list[tuple[Callable[[Any], None], Any]] = []
        self._on_position: Callable[[Vec, float], None] | None = None
        self._on_velocity: Callable[[Vec, float], None] | None = None

    def drain_telemetry(self) -> None:
        """Hand the newest position/velocity samples (if new) to the callbacks; called each tick."""
        pos, vel = self._pos_slot, self._vel_slot  # one read each: the MAVSDK thread replaces tuples
        if pos is not None and pos[1] != self._taken[0] and self._on_position is not None:
            self._on_position(pos[0], pos[1])
            self._taken = (pos[1], self._taken[1])
        if vel is not None and vel[1] != self._taken[1] and self._on_velocity is not None:
            self._on_velocity(vel[0], vel[1])
            self._taken = (self._taken[0], vel[1])

    # -- connection ----------------------------------------------------------------------
    async def connect(self, timeout_s: float) -> None:
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await self.mavsdk.add_any_connection(self.url)
        self.system = await self.mavsdk.first_autopilot(timeout_s=timeout_s)
        if self.system is None:
            raise LinkError(f"no autopilot on {self.url} within {timeout_s:.0f} s")
        self.action = ActionAsync(self.system)
        self.offboard = OffboardAsync(self.system)
        self.telemetry = TelemetryAsync(self.system)

    async def start_telemetry(self, rate_hz: float, on_position: Callable[[Vec, float], None],
                              on_velocity: Callable[[Vec, float], None],
                              on_status: Callable[[str, Any], None]) -> None:
        tel = self.telemetry
        assert tel is not None
        # What the agent reads, at the control rate; the attitude stream PX4 sends at 50 Hz on an
        # onboard link, which nothing here reads, and GPS_RAW_INT (8 Hz; only the operator's fix and
        # satellite count come from it) down to 1 Hz: every message costs MAVSDK's receive thread
        # parsing time (and a serial link its bandwidth), and every one the agent subscribes to an
        # event-loop wake-up.
        for setter, hz in ((tel.set_rate_position, rate_hz), (tel.set_rate_position_velocity_ned, rate_hz),
                           (tel.set_rate_attitude_quaternion, UNUSED_STREAM_HZ),
                           (tel.set_rate_gps_info, UNUSED_STREAM_HZ)):
            try:
                await setter(hz)
            except Exception as exc:  # a vehicle that refuses keeps its default rate; say so
                log.warning("telemetry rate request %s(%.0f Hz) failed: %s", setter.__name__, hz, exc)

        # Position and velocity (the 50 Hz streams) go through the synchronous plugin's callbacks,
        # which run on MAVSDK's thread and only overwrite a latest-value slot: no event-loop wake-up
        # per message (that was half of an agent's CPU). The control tick drains the slots.
        def on_pos(pos: Any, _ud: Any) -> None:
            t = time.monotonic()
            self._pos_slot = (self.to_swarm(pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m), t)

        def on_pv(pv: Any, _ud: Any) -> None:
            v = pv.velocity
            self._vel_slot = (np.array([v.north_m_s, v.east_m_s, v.down_m_s]), time.monotonic())

        plugin = tel._plugin
        self._unsubscribe.append((plugin.unsubscribe_position, plugin.subscribe_position(on_pos)))
        self._unsubscribe.append((plugin.unsubscribe_position_velocity_ned,
                                  plugin.subscribe_position_velocity_ned(on_pv)))
        self._on_position, self._on_velocity = on_position, on_velocity

        async def health() -> None:
            async for h in tel.subscribe_health():
                on_status("healthy", bool(h.is_armable and h.is_global_position_ok and h.is_home_position_ok))

        async def armed() -> None:
            async for a in tel.subscribe_armed():
                on_status("armed", bool(a))

        async def in_air() -> None:
            async for a in tel.subscribe_in_air():
                on_status("in_air", bool(a))

        async def connected() -> None:
            async for c in self.system.is_connected_state():
                on_status("connected", bool(c))

        for fn in (health, armed, in_air, connected):
            self._tasks.append(asyncio.create_task(self._guard(fn), name=f"telemetry-{fn.__name__}"))

    @staticmethod
    async def _guard(fn: Callable[[], Any]) -> None:
        try:
            await fn()
        except asyncio.CancelledError:
            raise
        except Exception:
            log.exception("telemetry stream %s ended", fn.__name__)

    # -- commands (each awaits an ACK) ------------------------------------------------------
    async def _command(self, coro: Any) -> None:
        self._in_flight += 1
        try:
            await coro
        finally:
            self._in_flight -= 1

    async def arm(self) -> None:
        assert self.action is not None
        await self._command(self.action.arm())

    async def takeoff(self, relative_altitude_m: float) -> None:
        assert self.action is not None
        await self._command(self.action.set_takeoff_altitude(float(relative_altitude_m)))
        await self._command(self.action.takeoff())

    async def land(self) -> None:
        assert self.action is not None
        # Stop the setpoint stream first: offboard.stop() switches PX4 to Hold, so calling it after
        # land() would cancel the landing; stream stopped, Hold, then Land is the safe order.
        await self._stop_stream()
        await self._command(self.action.land())

    async def start_offboard(self) -> None:
        assert self.offboard is not None
        if not self.streaming:
            await self.set_velocity(np.zeros(3))  # MAVSDK refuses start() without a setpoint
        await self._command(self.offboard.start())

    async def hold(self) -> None:
        """Stop formation velocity reaching the vehicle and put it in position hold."""
        assert self.action is not None and self.offboard is not None
        if self.streaming:
            await self.zero_velocity()
            await self._command(self.offboard.stop())  # PX4 falls back to Hold
            with self._stream_lock:
                self.streaming = False
        else:
            await self._command(self.action.hold())

    async def stop_offboard(self, timeout_s: float = 3.0) -> None:
        """Shutdown's last resort (an ACK timed out on the way): at least stop MAVSDK re-sending."""
        if self.streaming and self.offboard is not None:
            await asyncio.wait_for(self.offboard.stop(), timeout_s)

    async def _stop_stream(self) -> None:
        if self.streaming and self.offboard is not None:
            await self.zero_velocity()
            with contextlib.suppress(Exception):
                await self._command(self.offboard.stop())
            with self._stream_lock:
                self.streaming = False

    # -- setpoints ----------------------------------------------------------------------------
    async def set_velocity(self, v: Vec | Sequence[float]) -> None:
        self.set_velocity_now(v)

    def set_velocity_now(self, v: Vec | Sequence[float]) -> None:
        """A local C call (~0.2 ms, no ACK): made on the loop thread rather than through the
        executor, which would cost two thread hand-offs per tick for nothing."""
        assert self.offboard is not None
        x, y, z = float(v[0]), float(v[1]), float(v[2])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            # The last line: whatever the core computed, PX4 never gets a NaN or inf velocity.
            self.nonfinite_setpoints += 1
            log.error("non-finite setpoint (%r, %r, %r) replaced by zero (%d so far)", x, y, z,
                      self.nonfinite_setpoints)
            x = y = z = 0.0
        with self._stream_lock:
            self.streaming = True
            self.offboard._plugin.set_velocity_ned(VelocityNedYaw(x, y, z, 0.0))

    async def zero_velocity(self) -> None:
        if self.streaming:
            await self.set_velocity(np.zeros(3))

    def zero_velocity_from_thread(self) -> bool:
        """Watchdog path (any thread, event loop possibly stuck): overwrite the setpoint MAVSDK keeps
        re-sending with zero. Calls the plugin's synchronous method (a local C call, no ACK)."""
        with self._stream_lock:
            if not self.streaming or self.offboard is None:
                return False
            self.offboard._plugin.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        return True

    # -- teardown -------------------------------------------------------------------------------
    async def close(self, timeout_s: float = 5.0) -> None:
        for unsub, handle in self._unsubscribe:
            with contextlib.suppress(Exception):
                unsub(handle)
        self._unsubscribe.clear()
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(BaseException):
                await t
        self._tasks.clear()
        t0 = time.monotonic()
        while self._in_flight and time.monotonic() - t0 < timeout_s:
            await asyncio.sleep(0.05)
        if self.mavsdk is not None:
            if self._in_flight:
                log.error("a MAVLink command still awaits its ACK: not destroying MAVSDK (it would hang)")
                return
            self.mavsdk.destroy()
            self.mavsdk = None


def relative_takeoff_altitude(target_altitude_m: float, current_position: Vec) -> float:
    """MAVSDK takes off to an altitude above home; the target is above the swarm origin."""
    z = float(current_position[2])
    if not math.isfinite(z):
        raise LinkError("no own position: cannot compute the takeoff altitude")
    return target_altitude_m + z
