"""The launcher's run-time control channel: JSON over UDP on loopback (`ddsmc sitl --control-port P`).

One JSON object per datagram, one JSON reply to the sender; requests and replies are listed in
sitl/faults.py (the client) and docs/sitl.md. Served on the launcher's loop thread, through the
launcher's public API only; a bad request gets {"ok": false, "error": ...}, never an exception.
"""

from __future__ import annotations

import json
import logging
import socket
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sitl.launcher import Launcher

log = logging.getLogger("sitl.launcher")

WIND_KEYS = frozenset({"mean_mps", "max_mps", "direction_deg", "turbulence_mps", "length_scale_m", "vertical_ratio"})


class ControlServer:
    def __init__(self, launcher: Launcher, port: int, host: str = "127.0.0.1") -> None:
        self.launcher = launcher
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port: int = self.sock.getsockname()[1]
        self.requests = 0

    def close(self) -> None:
        self.sock.close()

    def serve(self) -> None:
        """Answer what is waiting (at most 64 requests: the physics must not starve)."""
        for _ in range(64):
            try:
                data, addr = self.sock.recvfrom(65536)
            except OSError:  # nothing waiting (BlockingIOError), or the socket closed
                return
            self.requests += 1
            try:
                reply = self.handle(json.loads(data))
            except Exception as e:  # bad JSON or bad request: answer, never crash
                reply = {"ok": False, "error": f"{type(e).__name__}: {e}"}
                log.warning("control request rejected: %s", reply["error"])
            try:
                self.sock.sendto(json.dumps(reply).encode(), addr)
            except OSError as e:
                log.warning("control reply failed: %s", e)

    def handle(self, req: dict[str, Any]) -> dict[str, Any]:
        la = self.launcher
        cmd = req.get("cmd")
        if cmd == "status":
            return {"ok": True, "t": la.sim_time, "vehicles": [la.state(s.sysid) for s in la.specs]}
        if cmd == "fault":
            la.set_fault(int(req["vehicle"]), str(req["fault"]), bool(req.get("on", True)))
        elif cmd == "kill":
            la.kill(int(req["vehicle"]))
        elif cmd == "wind":
            changes = {k: req[k] for k in WIND_KEYS & req.keys()}
            la.set_wind(la.wind_params.updated(**changes), req.get("seed"))
        elif cmd == "gust":
            la.add_gust(float(req["peak_mps"]), float(req["duration_s"]), req.get("direction_deg"),
                        float(req.get("in_s", 0.0)))
        elif cmd == "param":
            la.set_param(int(req["vehicle"]), str(req["name"]), float(req["value"]))
        elif cmd == "pilot":
            la.pilot_takeover(int(req["vehicle"]))
        elif cmd == "px4_return":
            la.px4_return(int(req["vehicle"]))
        elif cmd == "battery":
            la.set_battery(int(req["vehicle"]), float(req["pct"]))
        elif cmd == "shutdown":
            la.request_stop()
        else:
            raise ValueError(f"unknown cmd {cmd!r}")
        return {"ok": True}
