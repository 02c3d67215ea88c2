"""`VehicleLink`: MAVLink 2 over UDP for one stub vehicle, around its pure VehicleCore.

It owns the vehicle's socket and pymavlink's framing, applies the link's fault flags, sends the
core's STATUSTEXT events and whatever telemetry its StreamSchedule says is due, and dispatches what
arrives: commands (sitl/link/commands.py), parameters (sitl/link/params.py), offboard setpoints and
TIMESYNC. Every handler is guarded: bad input is counted, logged (rate-limited) and dropped, never
raised into the launcher's loop.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import socket
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl.battery import Battery
from sitl.faults import GPS_JUMP_M, TelemetryFaults
from sitl.geo import Geodetic, TangentPlane
from sitl.link import commands
from sitl.link.encoders import ENCODERS, PlantView
from sitl.link.params import ParamServer
from sitl.link.streams import StreamSchedule
from sitl.modes import MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED
from sitl.vehicle import VehicleCore

log = logging.getLogger("sitl.vehicle")

# SET_POSITION_TARGET type_mask bits
IGNORE_POS = 0b111
IGNORE_VEL = 0b111 << 3


LINK_COUNTERS = {
    "rx_messages": "parsed messages, of any type",
    "rx_bad": "garbage or bad-CRC data (pymavlink's BAD_DATA)",
    "rx_unknown": "messages the stub has no handler for (ignored, as PX4 ignores most)",
    "rx_errors": "datagrams that could not be parsed, or whose handler raised (caught)",
    "tx_messages": "frames sent",
}


class LinkStats:
    """Counters of one vehicle's link, named in LINK_COUNTERS, and the commands received by id
    (Launcher.state()["rx"])."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter(dict.fromkeys(LINK_COUNTERS, 0))
        self.commands: Counter[int] = Counter()

    def as_dict(self) -> dict[str, Any]:
        return {**self.counts, "commands": dict(self.commands)}


class _Writer:
    """File-like sink pymavlink's MAVLink.send() writes packed frames into."""

    def __init__(self, send: Callable[[bytes], None]) -> None:
        self.write = send


class VehicleLink:
    """MAVLink 2 over UDP for one vehicle: sends to `target` from its own bound socket."""

    def __init__(self, core: VehicleCore, home: Geodetic, sock: socket.socket,
                 target: tuple[str, int], clock: Callable[[], float] | None = None,
                 on_setpoint: Callable[[], None] | None = None) -> None:
        self.core = core
        self.sysid = core.sysid
        self.home = home
        self.plane = TangentPlane(home)
        self.sock = sock
        self.target = target
        self.faults = TelemetryFaults()
        self.stats = LinkStats()
        self.streams = StreamSchedule()
        self.battery = Battery()
        self.mav = mavlink.MAVLink(_Writer(self._sendto), srcSystem=self.sysid, srcComponent=1)
        self.rx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        # Keep parsing after garbage or bad CRCs instead of raising: they come back as BAD_DATA.
        self.rx.robust_parsing = True
        self.view = PlantView()
        """The newest plant state handed in by the launcher (true position plus sensor noise)."""
        self._frozen: PlantView | None = None
        self.t = 0.0
        self._clock = clock or time.monotonic
        self.on_setpoint = on_setpoint
        """Called after every accepted offboard setpoint (bench/bench_sitl.py times them)."""
        self._params = ParamServer(core.params, self.mav, self.sysid, self._warn)
        self._warned: dict[str, int] = {}
        # Message type -> (handler, only when addressed to this vehicle).
        self._handlers: dict[str, tuple[Callable[[mavlink.MAVLink_message], None], bool]] = {
            "HEARTBEAT": (self._on_heartbeat, False),
            "COMMAND_LONG": (self._on_command_long, True),
            "COMMAND_INT": (self._on_command_int, True),
            "SET_POSITION_TARGET_LOCAL_NED": (self._on_setpoint_local, True),
            "SET_POSITION_TARGET_GLOBAL_INT": (self._on_setpoint_global, True),
            "PARAM_REQUEST_READ": (self._params.on_request_read, True),
            "PARAM_REQUEST_LIST": (self._params.on_request_list, True),
            "PARAM_SET": (self._params.on_set, True),
            "TIMESYNC": (self._on_timesync, False),
        }

    # -- output ------------------------------------------------------------------------------
    def _sendto(self, buf: bytes) -> None:
        f = self.faults
        if f.severed or f.killed:
            return
        try:
            self.sock.sendto(buf, self.target)
            self.stats.counts["tx_messages"] += 1
        except OSError as e:  # e.g. ECONNREFUSED echoes on loopback: harmless, keep flying
            self._warn("send", f"vehicle {self.sysid}: send failed: {e}")

    def _warn(self, key: str, text: str) -> None:
        # Rate-limited logging: the first few occurrences and then every 100th, so garbage input
        # is visible in the log without flooding it.
        n = self._warned.get(key, 0) + 1
        self._warned[key] = n
        if n <= 5 or n % 100 == 0:
            log.warning("%s (x%d)", text, n)

    def reported(self) -> PlantView:
        """The plant state telemetry reports: the newest view, or the one frozen at a freeze fault's
        start; a GPS jump moves it GPS_JUMP_M north of the truth."""
        if self.faults.freeze_telemetry:
            if self._frozen is None:
                self._frozen = self.view
            view = self._frozen
        else:
            self._frozen = None
            view = self.view
        if self.faults.gps_jump:
            n, e, d = view.pos
            view = dataclasses.replace(view, pos=(n + GPS_JUMP_M, e, d))
        return view

    def tick(self, t: float, view: PlantView, dt_s: float = 0.0) -> None:
        """Sim time t, the plant state `view`, `dt_s` since the last tick: send the core's events and
        the telemetry that is due. Cheap when nothing is due."""
        self.t = t
        self.view = view
        self.battery.step(dt_s, self.core.armed)
        for sev, text in self.core.take_events():
            self.mav.statustext_send(sev, text.encode()[:50])
        for mid in self.streams.due(t):
            if not self.faults.drop_telemetry or mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                ENCODERS[mid](self)

    # -- input -------------------------------------------------------------------------------
    def on_datagram(self, data: bytes) -> None:
        """Parse and dispatch one UDP datagram. Never raises: bad input is logged and dropped."""
        f = self.faults
        if f.severed or f.killed:
            return
        try:
            msgs = self.rx.parse_buffer(data) or []
        except Exception as e:  # pymavlink can still raise on pathological frames
            self.stats.counts["rx_errors"] += 1
            self._warn("parse", f"vehicle {self.sysid}: unparsable datagram ({len(data)} B): {e}")
            return
        for msg in msgs:
            try:
                self._dispatch(msg)
            except Exception as e:  # a handler bug must not take the vehicle down
                self.stats.counts["rx_errors"] += 1
                self._warn("handler", f"vehicle {self.sysid}: error handling {msg.get_type()}: {e!r}")

    def _dispatch(self, msg: mavlink.MAVLink_message) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.stats.counts["rx_bad"] += 1
            self._warn("bad", f"vehicle {self.sysid}: dropped bad MAVLink data ({getattr(msg, 'reason', '')})")
            return
        self.stats.counts["rx_messages"] += 1
        entry = self._handlers.get(mtype)
        if entry is None:
            self.stats.counts["rx_unknown"] += 1
            if mtype.startswith("UNKNOWN"):
                self._warn("unknown", f"vehicle {self.sysid}: ignored unknown message {mtype}")
            return
        handler, addressed = entry
        if addressed and msg.target_system not in (0, self.sysid):
            return
        handler(msg)

    def _on_heartbeat(self, msg: mavlink.MAVLink_message) -> None:
        pass  # GCS heartbeats: no data-link-loss failsafe (NAV_DLL_ACT=0 as PX4's default)

    def _on_command_long(self, msg: mavlink.MAVLink_message) -> None:
        if not self.faults.drop_commands:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self._command(msg, msg.command, p, None)

    def _on_command_int(self, msg: mavlink.MAVLink_message) -> None:
        if not self.faults.drop_commands:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
            self._command(msg, msg.command, p, msg.frame)

    def _command(self, msg: mavlink.MAVLink_message, cmd: int, p: tuple[float, ...], frame: int | None) -> None:
        self.stats.commands[cmd] += 1
        try:
            result = commands.execute(self, cmd, p, frame)
        except (ValueError, OverflowError) as e:  # e.g. int(NaN) of a message id: NACK, keep going
            self._warn("cmd", f"vehicle {self.sysid}: command {cmd} with bad params: {e}")
            result = MAV_RESULT_DENIED
        if result != MAV_RESULT_ACCEPTED:
            log.info("vehicle %d: command %d %s -> result %d", self.sysid, cmd,
                     [round(x, 3) if math.isfinite(x) else x for x in p], result)
        self.mav.command_ack_send(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _on_setpoint_local(self, msg: mavlink.MAVLink_message) -> None:
        if self.faults.drop_setpoints:
            return
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            self._warn("frame", f"vehicle {self.sysid}: setpoint frame {msg.coordinate_frame} unsupported")
            return
        mask = msg.type_mask
        pos = None if mask & IGNORE_POS == IGNORE_POS else (msg.x, msg.y, msg.z)
        vel = None if mask & IGNORE_VEL == IGNORE_VEL else (msg.vx, msg.vy, msg.vz)
        if not self.core.setpoint(self.t, pos, vel):
            self._warn("sp", f"vehicle {self.sysid}: setpoint with type_mask {mask} has nothing usable")
        elif self.on_setpoint is not None:
            self.on_setpoint()

    def _on_setpoint_global(self, msg: mavlink.MAVLink_message) -> None:
        if self.faults.drop_setpoints:
            return
        mask = msg.type_mask
        pos = None
        if mask & IGNORE_POS != IGNORE_POS:
            alt = msg.alt
            if msg.coordinate_frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT):
                alt = self.home.alt_m + alt
            elif msg.coordinate_frame not in (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL):
                self._warn("frame", f"vehicle {self.sysid}: setpoint frame {msg.coordinate_frame} unsupported")
                return
            pos = self.plane.to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt)
        vel = None if mask & IGNORE_VEL == IGNORE_VEL else (msg.vx, msg.vy, msg.vz)
        if self.core.setpoint(self.t, pos, vel) and self.on_setpoint is not None:
            self.on_setpoint()

    def _on_timesync(self, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 == 0:  # a request: answer with our clock, echo theirs (PX4 does the same)
            self.mav.timesync_send(int(self._clock() * 1e9), msg.ts1)
