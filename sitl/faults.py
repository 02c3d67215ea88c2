"""Fault hooks of the SITL stub: their names and a client for the run-time control channel.

The control channel is JSON over UDP on loopback (`ddsmc sitl --control-port P`): one JSON object
per datagram, one JSON reply to the sender. Requests (docs/sitl.md has the full list):

    {"cmd": "status"}
    {"cmd": "fault", "vehicle": 2, "fault": "drop_telemetry", "on": true}
    {"cmd": "kill", "vehicle": 2}
    {"cmd": "wind", "mean_mps": 3.0, "direction_deg": 90, "turbulence_mps": 0.5, "seed": 7}
    {"cmd": "gust", "peak_mps": 4.0, "duration_s": 2.0, "direction_deg": 0, "in_s": 0.0}
    {"cmd": "param", "vehicle": 1, "name": "COM_OF_LOSS_T", "value": 0.5}
    {"cmd": "pilot", "vehicle": 2}                  # the pilot's RC mode switch to Position
    {"cmd": "px4_return", "vehicle": 2}             # PX4 starts a Return by itself
    {"cmd": "battery", "vehicle": 2, "pct": 10.0}   # the pack's charge (and voltage) falls to 10 %
    {"cmd": "shutdown"}

Replies are {"ok": true, ...} or {"ok": false, "error": "..."}.
"""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass
from typing import Any

GPS_JUMP_M = 25.0
"""How far north of the truth a `gps_jump` reports the vehicle (GPS, global and local position)."""

FAULTS: dict[str, str] = {
    "freeze_telemetry": "keep sending telemetry, but with the values frozen at the fault's start",
    "drop_telemetry": "stop every telemetry stream except HEARTBEAT",
    "drop_commands": "drop inbound COMMAND_LONG/COMMAND_INT (no ACK: the sender times out)",
    "drop_setpoints": "drop inbound offboard setpoints (the offboard-loss failsafe follows)",
    "nan_position": "report NaN local position, no global position, GPS unhealthy",
    "sever": "link cut both ways (heartbeats too); the vehicle keeps flying its current mode",
    "gps_jump": f"report the position {GPS_JUMP_M:.0f} m north of the truth (a GPS glitch); the vehicle flies on",
    "refuse_offboard": "refuse every switch to OFFBOARD with MAV_RESULT_TEMPORARILY_REJECTED (PX4: not available)",
}
"""Fault name -> what it does. `kill` (power loss: silent, motors off) is separate: irreversible."""

FAULT_ATTR: dict[str, str] = {name: ("severed" if name == "sever" else name) for name in FAULTS}
"""Fault name -> attribute of TelemetryFaults."""


@dataclass
class TelemetryFaults:
    """The fault flags of one vehicle's link, named as in FAULTS (`sever` sets `severed`)."""

    freeze_telemetry: bool = False
    drop_telemetry: bool = False
    drop_commands: bool = False
    drop_setpoints: bool = False
    nan_position: bool = False
    severed: bool = False
    gps_jump: bool = False
    refuse_offboard: bool = False
    killed: bool = False


class ControlClient:
    """Blocking client for the launcher's JSON-over-UDP control socket."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout_s: float = 2.0) -> None:
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(timeout_s)

    def request(self, **req: Any) -> dict[str, Any]:
        self.sock.sendto(json.dumps(req).encode(), self.addr)
        data, _ = self.sock.recvfrom(65536)
        reply: dict[str, Any] = json.loads(data)
        return reply

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> ControlClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
