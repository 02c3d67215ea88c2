"""What a tick record turns into on the swarm's keys: the state message and the diagnostics."""

from __future__ import annotations

import math

from agent.records.tick import LawDiagnostics, TickRecord
from agent.runtime.types import DiagMsg, StateMsg

NAN6 = (math.nan,) * 6


def state_message(rec: TickRecord) -> StateMsg:
    """The drone's own state for its neighbours and the leader (<swarm>/drone/<id>/state)."""
    p, q = rec.report
    return StateMsg(drone_id=rec.drone_id, seq=rec.seq, t=rec.wall, position=p, velocity=q, flight_state=rec.phase,
                    hops_to_leader=rec.hops_to_leader, controller_ok=rec.controller_ok, saturated=rec.saturated)


def diag_message(rec: TickRecord, seq: int, version: str = "", clock_offset_ms: float = math.nan) -> DiagMsg:
    """Controller diagnostics for the ground station (<swarm>/drone/<id>/diag): the law's internals of
    this tick (NaN on a tick without a controller step), the setpoint, the loop's lateness, link ages."""
    d = rec.control.output.diagnostics if rec.control is not None else LawDiagnostics()
    late_ms = 1e3 * rec.late_s
    return DiagMsg(rec.drone_id, seq, rec.wall, int(rec.phase), late_ms if math.isfinite(late_ms) else math.nan,
                   d.phi or NAN6, d.d_hat or NAN6, d.s or NAN6, d.u_sw or NAN6,
                   rec.setpoint if rec.setpoint is not None else (0.0, 0.0, 0.0),
                   tuple((j, 1e3 * h.age_s) for j, h in sorted(rec.neighbours.items())), version, clock_offset_ms)
