"""What a tick record turns into on the swarm's keys: the state message and the diagnostics."""

from __future__ import annotations

import math
from typing import Any

from agent.records.tick import LawDiagnostics, TickRecord
from agent.runtime.types import DiagMsg, StateMsg

NAN6 = (math.nan,) * 6


def state_message(rec: TickRecord, epoch: int = 0) -> StateMsg:
    """The drone's own state for its neighbours and the leader (<swarm>/drone/<id>/state); `epoch`:
    the agent process's (agent/io/messages.py new_epoch)."""
    p, q = rec.report
    return StateMsg(drone_id=rec.drone_id, seq=rec.seq, t=rec.wall, position=p, velocity=q, flight_state=rec.phase,
                    hops_to_leader=rec.hops_to_leader, controller_ok=rec.controller_ok, saturated=rec.saturated,
                    epoch=epoch, path_t=rec.path_t)


def diag_message(rec: TickRecord, seq: int, version: str = "", vehicle: Any = None) -> DiagMsg:
    """Controller diagnostics for the ground station (<swarm>/drone/<id>/diag): the law's internals of
    this tick (NaN on a tick without a controller step), the setpoint, the loop's lateness, link ages,
    the failsafe layer and its cause, and `vehicle` (agent/io/vehicle_watch.py VehicleInfo, duck-typed: the
    autopilot's mode, battery, GPS, EKF, clock offset)."""
    v = vehicle
    d = rec.control.output.diagnostics if rec.control is not None else LawDiagnostics()
    late_ms = 1e3 * rec.late_s
    return DiagMsg(rec.drone_id, seq, rec.wall, int(rec.phase), late_ms if math.isfinite(late_ms) else math.nan,
                   d.phi or NAN6, d.d_hat or NAN6, d.s or NAN6, d.u_sw or NAN6,
                   rec.setpoint if rec.setpoint is not None else (0.0, 0.0, 0.0),
                   tuple((j, 1e3 * h.age_s) for j, h in sorted(rec.neighbours.items())), version,
                   v.clock_offset_ms if v is not None else math.nan, v.mode if v is not None else "",
                   bool(v.armed) if v is not None else False, v.battery_v if v is not None else math.nan,
                   v.battery_pct if v is not None else math.nan, v.gps_fix if v is not None else 0,
                   v.satellites if v is not None else 0, bool(v.ekf_ok) if v is not None else False,
                   int(rec.failsafe.level), rec.failsafe.cause, "; ".join(rec.failsafe.warnings))
