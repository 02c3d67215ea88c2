"""One function per telemetry message: what a stub vehicle reports, as PX4 fills it.

Each encoder reads a `TelemetrySource` (the vehicle's shell: sitl/link/shell.py) and sends one
message through its pymavlink encoder. Adding a stream is an encoder here, a row in ENCODERS and a
default rate in sitl/link/streams.py (0 = on request only).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from sitl.battery import Battery
from sitl.faults import TelemetryFaults
from sitl.geo import Geodetic, TangentPlane
from sitl.vehicle import Vec3, VehicleCore

G = 9.80665

SYS_STATUS_PRESENT = 50348079
SYS_STATUS_ENABLED = 50413615
SYS_STATUS_HEALTH = 320915519
"""PX4 SITL's SYS_STATUS sensor bit fields when ready to fly (copied from the real SITL)."""

# What we advertise in AUTOPILOT_VERSION. Not PX4's full set: no mission, FTP, fence or rally,
# so MAVSDK does not try those protocols against a stub that lacks them.
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)


@dataclass(frozen=True, slots=True)
class PlantView:
    """The plant state of one vehicle that telemetry reports (local NED, floats)."""

    pos: Vec3 = (0.0, 0.0, 0.0)
    vel: Vec3 = (0.0, 0.0, 0.0)
    acc: Vec3 = (0.0, 0.0, 0.0)


class TelemetrySource(Protocol):
    """What an encoder reads: the vehicle's core, its reported plant state and its link's state."""

    mav: mavlink.MAVLink
    """pymavlink's encoder: every `*_send` goes out on the vehicle's socket."""
    sysid: int
    t: float
    """Sim time of the sample being reported (s)."""
    core: VehicleCore
    home: Geodetic
    plane: TangentPlane
    battery: Battery
    faults: TelemetryFaults

    def reported(self) -> PlantView: ...


def boot_ms(t: float) -> int:
    return int(t * 1000.0) & 0xFFFFFFFF


def tilt(acc: Vec3) -> tuple[float, float]:
    """(roll, pitch) that produce the commanded horizontal acceleration at hover thrust (yaw north)."""
    return math.atan2(acc[1], G), -math.atan2(acc[0], G)


def _latlonalt(src: TelemetrySource, s: PlantView) -> tuple[int, int, int]:
    lat, lon, alt = src.plane.to_geodetic(*s.pos)
    return round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0)


def heartbeat(src: TelemetrySource) -> None:
    c = src.core
    src.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, c.base_mode, c.mode.custom_mode,
                           c.system_status, 3)


def sys_status(src: TelemetrySource) -> None:
    health = SYS_STATUS_HEALTH
    if src.faults.nan_position or not src.core.position_valid:
        health &= ~(mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
    elif not src.core.armable:  # PX4's pre-flight checks fail (e.g. Offboard without setpoints)
        health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
    b = src.battery
    src.mav.sys_status_send(SYS_STATUS_PRESENT, SYS_STATUS_ENABLED, health, 100, b.voltage_mv, -1,
                            int(b.remaining_pct), 0, 0, 0, 0, 0, 0, 0, 0, 1)


def extended_sys_state(src: TelemetrySource) -> None:
    src.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, int(src.core.landed_state))


def local_position(src: TelemetrySource) -> None:
    s = src.reported()
    if src.faults.nan_position:
        nan = math.nan
        src.mav.local_position_ned_send(boot_ms(src.t), nan, nan, nan, nan, nan, nan)
        return
    p, v = s.pos, s.vel
    src.mav.local_position_ned_send(boot_ms(src.t), p[0], p[1], p[2], v[0], v[1], v[2])


def global_position(src: TelemetrySource) -> None:
    if src.faults.nan_position:
        return  # PX4 stops publishing a global position it does not have
    s = src.reported()
    lat, lon, alt = _latlonalt(src, s)
    v = s.vel
    src.mav.global_position_int_send(boot_ms(src.t), lat, lon, alt, round(-s.pos[2] * 1000.0),
                                     int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), 0)


def attitude_quaternion(src: TelemetrySource) -> None:
    roll, pitch = tilt(src.reported().acc)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    src.mav.attitude_quaternion_send(boot_ms(src.t), cr * cp, sr * cp, cr * sp, -sr * sp,
                                     0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0])


def attitude(src: TelemetrySource) -> None:
    roll, pitch = tilt(src.reported().acc)
    src.mav.attitude_send(boot_ms(src.t), roll, pitch, 0.0, 0.0, 0.0, 0.0)


def gps_raw(src: TelemetrySource) -> None:
    if src.faults.nan_position:
        src.mav.gps_raw_int_send(int(src.t * 1e6), 0, 0, 0, 0, 65535, 65535, 0, 65535, 0)
        return
    s = src.reported()
    lat, lon, alt = _latlonalt(src, s)
    v = s.vel
    speed = math.hypot(v[0], v[1])
    cog = int(math.degrees(math.atan2(v[1], v[0])) % 360.0 * 100) if speed > 0.1 else 65535
    src.mav.gps_raw_int_send(int(src.t * 1e6), 3, lat, lon, alt, 70, 110, int(speed * 100), cog, 10,
                             alt, 900, 1780, 400, 0, 0)


def home_position(src: TelemetrySource) -> None:
    h = src.home
    src.mav.home_position_send(round(h.lat_deg * 1e7), round(h.lon_deg * 1e7), round(h.alt_m * 1000.0),
                               0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(src.t * 1e6))


def battery_status(src: TelemetrySource) -> None:
    b = src.battery
    src.mav.battery_status_send(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                32767, [b.voltage_mv] + [65535] * 9, -1, -1, -1, int(b.remaining_pct), 0,
                                mavlink.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)


def vfr_hud(src: TelemetrySource) -> None:
    s = src.reported()
    gs = math.hypot(s.vel[0], s.vel[1])
    src.mav.vfr_hud_send(gs, gs, 0, 50 if src.core.armed else 0, src.home.alt_m - s.pos[2], -s.vel[2])


def autopilot_version(src: TelemetrySource) -> None:
    """On request only (REQUEST_MESSAGE / REQUEST_AUTOPILOT_CAPABILITIES), never streamed."""
    uid = 0x5354554200000000 | src.sysid  # "STUB" + sysid: unique per vehicle, stable
    src.mav.autopilot_version_send(CAPABILITIES, 0x010F0000, 0, 0, 1, [0] * 8, [0] * 8, [0] * 8,
                                   0, 0, uid, [src.sysid] + [0] * 17)


def system_time(src: TelemetrySource) -> None:
    """PX4 sends SYSTEM_TIME with its GPS-derived UNIX time; the stub's GPS clock is this host's."""
    src.mav.system_time_send(int(time.time() * 1e6), boot_ms(src.t))


Encoder = Callable[[TelemetrySource], None]

ENCODERS: dict[int, Encoder] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
}
"""Streamable messages (what SET_MESSAGE_INTERVAL and REQUEST_MESSAGE accept)."""
