"""One scripted scenario flown identically against the SITL stub and against real PX4 SITL.

Used by test_px4_compare.py (and handy by hand: `python tests/sitl/px4_scenario.py URL`). It
records only what an agent can observe through MAVLink/MAVSDK, so the two records are directly
comparable: discovery and health timing, heartbeat fields, default stream rates, ACK results,
modes through takeoff / offboard / offboard loss / land, and the velocity step response.
"""

from __future__ import annotations

import asyncio
import collections
import math
import socket
import time
from dataclasses import dataclass, field
from typing import Any

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync
from pymavlink.dialects.v20 import common as mavlink
from sitl_helpers import connect, first, latest

RATE_MSGS = ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
             "ATTITUDE_QUATERNION", "GPS_RAW_INT", "HOME_POSITION", "BATTERY_STATUS")


@dataclass
class Record:
    url: str
    raw: dict[str, Any] = field(default_factory=dict)
    acks: dict[str, int | None] = field(default_factory=dict)
    t: dict[str, float] = field(default_factory=dict)
    modes: dict[str, str] = field(default_factory=dict)
    landed: dict[str, str] = field(default_factory=dict)
    step: list[tuple[float, float, float]] = field(default_factory=list)
    """(t since the 1 m/s setpoint, north displacement, north velocity)."""
    loss: dict[str, Any] = field(default_factory=dict)
    rates: dict[str, float] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)


class _Raw:
    """Blocking pymavlink 'GCS' on the vehicle's udpin port (before MAVSDK binds it)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("0.0.0.0", port))
        self.sock.settimeout(0.1)
        self.peer: tuple[str, int] | None = None
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.sysid = 0

    def messages(self, seconds: float):  # -> Iterator[(t, msg)]
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            self.peer = addr
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                        self.sysid = m.get_srcSystem()
                    yield time.monotonic(), m

    def command(self, cmd: int, *params: float, timeout_s: float = 2.5) -> int | None:
        assert self.peer is not None
        p = [*params, *([0.0] * (7 - len(params)))]
        self.sock.sendto(mavlink.MAVLink_command_long_message(self.sysid, 1, cmd, 0, *p).pack(self.mav), self.peer)
        for _, m in self.messages(timeout_s):
            if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                return int(m.result)
        return None

    def close(self) -> None:
        self.sock.close()


def raw_phase(port: int, rec: Record) -> None:
    raw = _Raw(port)
    try:
        for _, m in raw.messages(10.0):
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                break
        counts: collections.Counter[str] = collections.Counter()
        last: dict[str, Any] = {}
        window = 3.0
        for _, m in raw.messages(window):
            if m.get_srcComponent() == 1:
                counts[m.get_type()] += 1
                last[m.get_type()] = m
        rec.raw["rates"] = {k: counts[k] / window for k in RATE_MSGS}
        hb = last.get("HEARTBEAT")
        if hb is not None:
            rec.raw["heartbeat"] = {"type": hb.type, "autopilot": hb.autopilot, "base_mode": hb.base_mode,
                                    "custom_mode": hb.custom_mode, "system_status": hb.system_status}
        ss = last.get("SYS_STATUS")
        if ss is not None:
            rec.raw["sys_status"] = {"present": ss.onboard_control_sensors_present,
                                     "enabled": ss.onboard_control_sensors_enabled,
                                     "health": ss.onboard_control_sensors_health}
        es = last.get("EXTENDED_SYS_STATE")
        rec.raw["landed_state"] = None if es is None else es.landed_state
        rec.acks["unknown_command"] = raw.command(31337)
        rec.acks["request_autopilot_version"] = raw.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        rec.acks["request_unknown_message"] = raw.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 4242)
        rec.acks["interval_local_20hz"] = raw.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 50_000)
        n = sum(1 for _, m in raw.messages(2.0) if m.get_type() == "LOCAL_POSITION_NED")
        rec.raw["local_rate_after_20hz"] = n / 2.0
        rec.acks["interval_local_default"] = raw.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 0)
        rec.acks["interval_unknown_message"] = raw.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 4242, 100_000)
        rec.acks["disarm_when_disarmed"] = raw.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        rec.acks["set_mode_posctl"] = raw.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3, 0)
        rec.acks["set_mode_hold"] = raw.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3)
    finally:
        raw.close()


def loss_phase(port: int, seconds: float, rec: Record, t_dead: float) -> None:
    """After the agent died: which modes does the vehicle report, when, and what does it say."""
    raw = _Raw(port)
    modes: list[tuple[float, int]] = []
    texts: list[str] = []
    try:
        for t, m in raw.messages(seconds):
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                if not modes or modes[-1][1] != m.custom_mode:
                    modes.append((t - t_dead, m.custom_mode))
            elif m.get_type() == "STATUSTEXT":
                texts.append(m.text)
    finally:
        raw.close()
    rec.loss["modes"] = [(round(t, 2), hex(c)) for t, c in modes]
    rec.loss["texts"] = texts


async def mode_now(tel: TelemetryAsync) -> str:
    return (await latest(tel.subscribe_flight_mode(), 5.0)).name


async def wait_mode(tel: TelemetryAsync, mode: FlightMode, timeout_s: float) -> str:
    return (await first(tel.subscribe_flight_mode(), lambda m: m == mode, timeout_s)).name


async def fly(url: str, port: int, alt_m: float = 5.0) -> Record:
    rec = Record(url)
    await asyncio.to_thread(raw_phase, port, rec)
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    d, drone = await connect(url, 15.0)
    try:
        rec.t["connect"] = loop.time() - t0
        action, offboard, tel = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
        await first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_local_position_ok
                    and h.is_home_position_ok and h.is_armable, 30.0)
        rec.t["healthy"] = loop.time() - t0
        rec.modes["initial"] = await mode_now(tel)
        rec.landed["initial"] = (await latest(tel.subscribe_landed_state())).name
        param = ParamAsync(drone)
        rec.raw["MIS_TAKEOFF_ALT"] = await param.get_param_float("MIS_TAKEOFF_ALT")
        # Both vehicles get the same offboard-loss action: Hold (5). PX4's default (0, Position)
        # needs RC and ends in RTL without one; the stub holds by default (docs/sitl.md).
        await param.set_param_int("COM_OBL_RC_ACT", 5)
        rec.raw["COM_OBL_RC_ACT"] = await param.get_param_int("COM_OBL_RC_ACT")

        async def measure(gen: Any, seconds: float = 2.0) -> float:
            n = 0
            end = loop.time() + seconds
            async for _ in gen:
                n += 1
                if loop.time() >= end:
                    break
            return n / seconds

        rec.rates["position_velocity_ned_default"] = await measure(tel.subscribe_position_velocity_ned())
        await tel.set_rate_position_velocity_ned(50.0)
        await asyncio.sleep(0.3)
        rec.rates["position_velocity_ned_50"] = await measure(tel.subscribe_position_velocity_ned())
        await tel.set_rate_position(10.0)
        await asyncio.sleep(0.3)
        rec.rates["position_10"] = await measure(tel.subscribe_position())

        await action.set_takeoff_altitude(alt_m)
        t_arm = loop.time()
        await action.arm()
        rec.modes["armed"] = await mode_now(tel)
        await action.takeoff()
        rec.modes["takeoff"] = await wait_mode(tel, FlightMode.TAKEOFF, 5.0)
        await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > alt_m - 0.3, 40.0)
        rec.t["takeoff"] = loop.time() - t_arm
        await first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 15.0)
        rec.modes["after_takeoff"] = "HOLD"
        rec.landed["after_takeoff"] = (await latest(tel.subscribe_landed_state())).name
        await asyncio.sleep(2.0)

        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        rec.modes["offboard"] = await wait_mode(tel, FlightMode.OFFBOARD, 3.0)
        p0 = (await latest(tel.subscribe_position_velocity_ned())).position.north_m
        await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        ts = loop.time()

        async def sample(seconds: float) -> None:
            end = loop.time() + seconds
            async for pv in tel.subscribe_position_velocity_ned():
                rec.step.append((loop.time() - ts, pv.position.north_m - p0, pv.velocity.north_m_s))
                if loop.time() >= end:
                    break

        await sample(4.0)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await sample(3.0)
        await offboard.stop()
        rec.modes["after_offboard_stop"] = await mode_now(tel)

        # Offboard loss: the agent process dies while in offboard (MAVSDK's 20 Hz re-send stops).
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.5, 0.0, 0.0))
        await offboard.start()
        await asyncio.sleep(1.0)
    finally:
        d.destroy()
    t_dead = time.monotonic()
    await asyncio.to_thread(loss_phase, port, 4.0, rec, t_dead)
    d, drone = await connect(url, 15.0)
    try:
        action, tel = ActionAsync(drone), TelemetryAsync(drone)
        rec.modes["after_loss"] = await mode_now(tel)
        v = (await latest(tel.subscribe_position_velocity_ned())).velocity
        rec.loss["speed_after"] = math.hypot(v.north_m_s, v.east_m_s)
        t_land = loop.time()
        await action.land()
        rec.modes["land"] = await wait_mode(tel, FlightMode.LAND, 5.0)
        await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 60.0)
        rec.t["land"] = loop.time() - t_land
        t_ground = loop.time()
        await first(tel.subscribe_armed(), lambda a: not a, 15.0)
        rec.t["disarm_after_touchdown"] = loop.time() - t_ground
        await asyncio.sleep(1.5)
        rec.modes["after_disarm"] = await mode_now(tel)
    finally:
        d.destroy()
    return rec


if __name__ == "__main__":
    import sys

    port = int(sys.argv[1].rsplit(":", 1)[1])
    print(asyncio.run(fly(sys.argv[1], port)))
