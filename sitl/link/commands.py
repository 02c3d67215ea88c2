"""COMMAND_LONG / COMMAND_INT of one stub vehicle: the link's own commands, the rest to VehicleCore.

The link answers what only it can (message intervals, message requests, the autopilot's
capabilities) and turns DO_REPOSITION's geodetic target into local NED; every other command is the
core's (modes, arming, takeoff, land, RTL). The result is the MAV_RESULT the shell ACKs.
"""

from __future__ import annotations

import math
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from sitl.geo import Geodetic, TangentPlane
from sitl.link.encoders import ENCODERS, PlantView, TelemetrySource, autopilot_version
from sitl.link.streams import DEFAULT_STREAM_HZ, StreamSchedule
from sitl.modes import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    FlightMode,
)
from sitl.vehicle import VehicleCore


class CommandTarget(TelemetrySource, Protocol):
    """What a command may act on: the telemetry source plus its stream schedule and newest plant view."""

    streams: StreamSchedule
    view: PlantView


def execute(v: CommandTarget, cmd: int, p: tuple[float, ...], frame: int | None) -> int:
    """Run one command (params p1..p7; `frame` for COMMAND_INT, None for COMMAND_LONG)."""
    t = v.t
    if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
        return _set_interval(v.streams, int(p[0]), p[1], t)
    if cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
        mid = int(p[0])
        iv = v.streams.interval_s(mid)
        v.mav.message_interval_send(mid, -1 if iv is None else int(iv * 1e6))
        return MAV_RESULT_ACCEPTED
    if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
        mid = int(p[0])
        if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            autopilot_version(v)
        elif mid in ENCODERS:
            ENCODERS[mid](v)
        else:
            return MAV_RESULT_DENIED
        return MAV_RESULT_ACCEPTED
    if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        autopilot_version(v)
        return MAV_RESULT_ACCEPTED
    if cmd == mavlink.MAV_CMD_DO_REPOSITION:
        return _reposition(v.core, v.plane, v.home, v.view, p, frame)
    if v.faults.refuse_offboard and cmd == mavlink.MAV_CMD_DO_SET_MODE and (p[1], p[2]) == FlightMode.OFFBOARD.value:
        return MAV_RESULT_TEMPORARILY_REJECTED  # PX4's answer to a mode switch it cannot make now
    return v.core.command(t, cmd, p, v.view.pos)


def _set_interval(streams: StreamSchedule, mid: int, us: float, t: float) -> int:
    if mid not in ENCODERS:
        return MAV_RESULT_FAILED  # what PX4 answers for a stream it does not have
    if us == -1:
        streams.set_rate(mid, 0.0, t)
    elif us == 0:
        streams.set_rate(mid, DEFAULT_STREAM_HZ[mid], t)
    elif us > 0:
        streams.set_rate(mid, 1e6 / us, t)
    else:
        return MAV_RESULT_DENIED
    return MAV_RESULT_ACCEPTED


def _reposition(core: VehicleCore, plane: TangentPlane, home: Geodetic, view: PlantView, p: tuple[float, ...],
                frame: int | None) -> int:
    """DO_REPOSITION (MAVSDK goto_location): COMMAND_INT carries lat/lon as 1e7 integers (scaled by the
    shell), COMMAND_LONG as degrees."""
    lat, lon, alt = p[4], p[5], p[6]
    if not (math.isfinite(lat) and math.isfinite(lon)):
        return MAV_RESULT_DENIED
    if frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
        alt = home.alt_m + alt
    n, e, d = plane.to_ned(lat, lon, alt if math.isfinite(alt) else home.alt_m - view.pos[2])
    return core.reposition((n, e, d), p[0])
