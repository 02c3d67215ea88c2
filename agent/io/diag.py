"""The diag message (agent/records/publish.py diag_message) at a bounded rate: a flight-log sink.

Best effort for the ground station: a publish that fails (a closed session at shutdown) is
counted and dropped; the dashboard is optional, the flight is not.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from agent.io.log_format import FaultRecord
from agent.io.messages import encode_diag
from agent.io.vehicle_watch import VehicleInfo
from agent.records.publish import diag_message
from agent.records.tick import TickRecord
from agent.version import version


class DiagSink:
    def __init__(self, publish: Callable[[bytes], None], rate_hz: float = 10.0,
                 vehicle: Callable[[], VehicleInfo] | None = None) -> None:
        self.publish = publish
        self.vehicle = vehicle
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self.seq = 0
        self.errors = 0
        self._last_wall = -math.inf

    def tick(self, rec: TickRecord) -> None:
        if rec.wall - self._last_wall < self.period_s:
            return
        self._last_wall = rec.wall
        self.seq += 1
        try:
            info = self.vehicle() if self.vehicle is not None else VehicleInfo()
            self.publish(encode_diag(diag_message(rec, self.seq, version(), info)))
        except Exception:  # a closed session at shutdown: the dashboard is optional
            self.errors += 1

    def fault(self, rec: FaultRecord) -> None:
        pass

    def flush(self, final: bool) -> None:
        pass

    def resume(self) -> None:
        pass

    def close(self) -> None:
        pass
