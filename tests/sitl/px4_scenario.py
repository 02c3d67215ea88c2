"""One scripted scenario flown identically against the SITL stub and against real PX4 SITL.

Used by test_px4_compare.py (and handy by hand: `python tests/sitl/px4_scenario.py URL`). It
records only what an agent can observe through MAVLink/MAVSDK, so the two records are directly
comparable: discovery and health timing, heartbeat fields, default stream rates, ACK results,
modes through takeoff / offboard / offboard loss / land, the velocity step response, and a
second flight whose offboard loss runs PX4's default action (COM_OBL_RC_ACT 0: Return).
"""

from __future__ import annotations

import asyncio
import collections
import math
import socket
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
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
    truth: dict[str, float] = field(default_factory=dict)
    """truth_timings() of the flight, filled in by whoever holds the vehicle's ground truth."""
    at: dict[str, float] = field(default_factory=dict)
    """time.monotonic() of the scenario's events (arm, land, on_ground, arm2, dead2, on_ground2)."""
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

    def request_heartbeat(self) -> None:
        """REQUEST_MESSAGE(HEARTBEAT), unacknowledged here: mode changes seen within ~0.1 s, not at 1 Hz."""
        assert self.peer is not None
        msg = mavlink.MAVLink_command_long_message(self.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                   mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0)
        self.sock.sendto(msg.pack(self.mav), self.peer)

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


def loss_phase(port: int, seconds: float, rec: Record, t_dead: float, key: str = "loss") -> None:
    """After the agent died: which modes does the vehicle report, when, and what does it say
    (rec.loss[key]: modes as (s after t_dead, custom_mode), texts)."""
    raw = _Raw(port)
    modes: list[tuple[float, int]] = []
    texts: list[str] = []
    polled = 0.0
    try:
        for t, m in raw.messages(seconds):
            if not raw.sysid and m.get_srcComponent() == 1:
                raw.sysid = m.get_srcSystem()  # any telemetry names it: poll before the 1 Hz heartbeat
            if raw.sysid and t - polled >= 0.1:
                raw.request_heartbeat()
                polled = t
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                if not modes or modes[-1][1] != m.custom_mode:
                    modes.append((t - t_dead, m.custom_mode))
            elif m.get_type() == "STATUSTEXT":
                texts.append(m.text)
    finally:
        raw.close()
    rec.loss[key] = {"modes": [(round(t, 2), hex(c)) for t, c in modes], "texts": texts}


async def mode_now(tel: TelemetryAsync) -> str:
    return (await latest(tel.subscribe_flight_mode(), 5.0)).name


async def wait_mode(tel: TelemetryAsync, mode: FlightMode, timeout_s: float) -> str:
    return (await first(tel.subscribe_flight_mode(), lambda m: m == mode, timeout_s)).name


async def crossings(tel: TelemetryAsync, heights: list[float], t0: float, timeout_s: float) -> dict[float, float]:
    """Seconds after t0 (loop time) at which the reported height above home first crosses each of
    `heights`, in the order given (climbing or descending)."""
    loop = asyncio.get_running_loop()
    out: dict[float, float] = {}
    todo = list(heights)
    rising = heights[0] < heights[-1]

    def crossed(p: Any) -> bool:
        h = p.relative_altitude_m
        while todo and (h >= todo[0] if rising else h <= todo[0]):
            out[todo.pop(0)] = loop.time() - t0
        return not todo

    await first(tel.subscribe_position(), crossed, timeout_s)
    return out


async def fly_east(offboard: OffboardAsync) -> None:
    """Offboard at 0.5 m/s east for 1 s (the agent is about to die)."""
    await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.5, 0.0, 0.0))
    await offboard.start()
    await asyncio.sleep(1.0)


async def watch_loss(port: int, rec: Record, key: str) -> float:
    """The agent just died: 4 s of what the vehicle reports (rec.loss[key]); the moment it died."""
    t_dead = time.monotonic()
    await asyncio.to_thread(loss_phase, port, 4.0, rec, t_dead, key)
    return t_dead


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
        # The first offboard loss runs the field setting, Hold (5); the second flight PX4's default.
        rec.raw["COM_OBL_RC_ACT_default"] = await param.get_param_int("COM_OBL_RC_ACT")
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
        t_arm = rec.at["arm"] = loop.time()
        await action.arm()
        rec.modes["armed"] = await mode_now(tel)
        await action.takeoff()
        rec.modes["takeoff"] = await wait_mode(tel, FlightMode.TAKEOFF, 5.0)
        # Arm -> 1 m (spool-up, ramp, liftoff), -> alt - 1 m (the climb), -> alt - 0.3 m (the approach,
        # where an estimate's drift of tenths of a metre shows as seconds).
        up = await crossings(tel, [1.0, alt_m - 1.0, alt_m - 0.3], t_arm, 40.0)
        rec.t["takeoff_1m"], rec.t["takeoff_climb"], rec.t["takeoff"] = up[1.0], up[alt_m - 1.0], up[alt_m - 0.3]
        await first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 15.0)
        rec.modes["after_takeoff"] = "HOLD"
        rec.landed["after_takeoff"] = (await latest(tel.subscribe_landed_state())).name
        await asyncio.sleep(2.0)

        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        rec.modes["offboard"] = await wait_mode(tel, FlightMode.OFFBOARD, 3.0)
        p0 = (await latest(tel.subscribe_position_velocity_ned())).position.north_m
        # The step's clock starts when it is asked for: MAVSDK's call returns after the setpoint left,
        # and on a loaded host that can be tenths of a second into the motion.
        ts = rec.at["step"] = loop.time()
        await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))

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
        rec.modes["after_offboard_stop"] = await wait_mode(tel, FlightMode.HOLD, 3.0)

        await fly_east(offboard)
    finally:
        d.destroy()  # the agent process dies in offboard: MAVSDK's 20 Hz re-send stops
    await watch_loss(port, rec, "loss")
    d, drone = await connect(url, 15.0)
    try:
        action, offboard, tel = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
        rec.modes["after_loss"] = await mode_now(tel)
        v = (await latest(tel.subscribe_position_velocity_ned())).velocity
        rec.loss["speed_after"] = math.hypot(v.north_m_s, v.east_m_s)
        t_land = rec.at["land"] = loop.time()
        await action.land()
        rec.raw["height_at_land"] = (await latest(tel.subscribe_position())).relative_altitude_m
        rec.modes["land"] = await wait_mode(tel, FlightMode.LAND, 5.0)
        down = await crossings(tel, [4.0, 2.0, 1.0], t_land, 30.0)
        rec.t["land_4m_to_2m"], rec.t["land_to_1m"] = down[2.0] - down[4.0], down[1.0]
        await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 60.0)
        rec.at["on_ground"] = loop.time()
        rec.t["land"] = rec.at["on_ground"] - t_land
        t_ground = loop.time()
        await first(tel.subscribe_armed(), lambda a: not a, 15.0)
        rec.t["disarm_after_touchdown"] = loop.time() - t_ground
        await asyncio.sleep(1.5)
        rec.modes["after_disarm"] = await mode_now(tel)
        # Disarmed back in Offboard, the user's last mode, which cannot run without setpoints.
        rec.raw["armable_after_disarm"] = (await latest(tel.subscribe_health())).is_armable
        await action.hold()
        await first(tel.subscribe_health(), lambda h: h.is_armable, 5.0)
        rec.modes["armable_again_in"] = await mode_now(tel)

        # Second flight: PX4's default offboard-loss action (0, Position mode; no RC: Return).
        param = ParamAsync(drone)
        await param.set_param_int("COM_OBL_RC_ACT", 0)
        rec.at["arm2"] = loop.time()
        await action.arm()
        await action.takeoff()
        await first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 30.0)
        await fly_east(offboard)
    finally:
        d.destroy()
    t_dead = rec.at["dead2"] = await watch_loss(port, rec, "default")
    d, drone = await connect(url, 15.0)
    try:
        tel = TelemetryAsync(drone)
        rec.modes["after_default_loss"] = await mode_now(tel)
        rec.landed["after_default_loss"] = (await latest(tel.subscribe_landed_state())).name
        await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 40.0)
        rec.at["on_ground2"] = time.monotonic()
        rec.t["default_loss_to_ground"] = rec.at["on_ground2"] - t_dead
        await first(tel.subscribe_armed(), lambda a: not a, 15.0)
        await asyncio.sleep(1.5)
        rec.modes["after_default_disarm"] = await mode_now(tel)
    finally:
        d.destroy()
    return rec


def truth_step(rec: Record, north: list[tuple[float, float]], seconds: float = 4.0) -> float:
    """How far the vehicle truly went north in the first `seconds` of the 1 m/s step: the integral of
    its ground-truth north velocity (time.monotonic(), m/s) from the moment the setpoint was sent."""
    t0 = rec.at["step"]
    t = np.array([x[0] for x in north])
    v = np.array([x[1] for x in north])
    inside = (t >= t0) & (t <= t0 + seconds)
    return float(np.trapezoid(v[inside], t[inside]))


def truth_timings(rec: Record, samples: list[tuple[float, float, float]]) -> dict[str, float]:
    """The flight on the vehicle's ground truth: samples (time.monotonic(), altitude up m, vz NED m/s).
    Heights are above where it stood the second before each arming; seconds after the named events."""
    t = np.array([x[0] for x in samples])
    alt = np.array([x[1] for x in samples])
    vz = np.array([x[2] for x in samples])
    out: dict[str, float] = {}

    def after(t0: float, mask: np.ndarray) -> float:
        hit = np.nonzero((t >= t0) & mask)[0]
        return float(t[hit[0]] - t0) if len(hit) else math.nan

    def touchdown(t_on_ground: float) -> float:  # the last motion before the still final stretch
        moving = np.nonzero((t < t_on_ground) & (np.abs(vz) > 0.05))[0]
        return float(t[moving[-1]]) if len(moving) else math.nan

    for arm, suffix in (("arm", ""), ("arm2", "2")):
        if arm not in rec.at:
            continue
        t0 = rec.at[arm]
        ground = float(np.median(alt[(t >= t0 - 1.0) & (t < t0)]))
        h = alt - ground
        out["liftoff" + suffix] = after(t0, h > 0.15)
        out["climb_1m" + suffix] = after(t0, h > 1.0)
        out["climb_4m" + suffix] = after(t0, h > 4.0)
        if not suffix and "land" in rec.at:
            tl = rec.at["land"]
            out["land_4m_to_2m"] = after(tl, h < 2.0) - after(tl, h < 4.0)
            td = touchdown(rec.at["on_ground"])
            out["touchdown"] = td - tl
            out["landed_after_touchdown"] = rec.at["on_ground"] - td
        if suffix and "on_ground2" in rec.at:
            out["return_touchdown"] = touchdown(rec.at["on_ground2"]) - rec.at["dead2"]
    return out


def figures(stub: Record, px4: Record) -> str:
    """The timings both records hold, side by side (s; heights m), as the comparison prints them."""
    rows = [f"{'':28s}{'stub':>8s}{'PX4':>8s}"]
    for key in stub.t:
        if key in px4.t:
            rows.append(f"{key:28s}{stub.t[key]:8.2f}{px4.t[key]:8.2f}")
    for key in stub.truth:
        if key in px4.truth:
            rows.append(f"{'truth: ' + key:28s}{stub.truth[key]:8.2f}{px4.truth[key]:8.2f}")
    rows.append(f"{'height_at_land':28s}{stub.raw['height_at_land']:8.2f}{px4.raw['height_at_land']:8.2f}")
    for key, label in (("loss", "loss, act 5 -> mode switch"), ("default", "loss, act 0 -> mode switch")):
        if key in stub.loss and key in px4.loss:
            a, b = stub.loss[key]["modes"], px4.loss[key]["modes"]
            if len(a) > 1 and len(b) > 1:
                rows.append(f"{label:28s}{a[1][0]:8.2f}{b[1][0]:8.2f}")
    rows.append(f"{'speed 5 s after the loss':28s}{stub.loss['speed_after']:8.2f}{px4.loss['speed_after']:8.2f}")
    return "\n".join(rows)


if __name__ == "__main__":
    import sys

    port = int(sys.argv[1].rsplit(":", 1)[1])
    print(asyncio.run(fly(sys.argv[1], port)))
