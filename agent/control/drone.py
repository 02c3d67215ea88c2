"""The per-drone path: what one agent runs each tick, from what that drone hears.

`DroneController` turns own state, the neighbours currently heard (fresh ones only: the runtime
drops stale ones), the leader (if heard) and the formation offsets into one velocity setpoint,
through the same vectorised law the batch simulator uses (with m = 1). A test proves the two
paths give the same commands.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.control.errors import NeighbourView, drone_errors
from agent.control.factory import make_law
from agent.control.law import CommandLimits, FloatArray, LawInputs


@dataclass(frozen=True)
class DroneCommand:
    velocity: FloatArray
    """NED velocity setpoint (3,); zeros when not valid."""
    valid: bool
    saturated: bool
    xi: FloatArray
    diagnostics: dict[str, FloatArray]


class DroneController:
    """One drone's controller: its neighbours' states in, one velocity setpoint out."""

    def __init__(self, drone_id: int, kind: str, gains: Mapping[str, Any] | None, dt: float,
                 limits: CommandLimits | None = None) -> None:
        self.drone_id = drone_id
        self.kind = kind
        self.dt = dt
        self.law = make_law(kind, dict(gains or {}), 1, dt, limits)
        self._last_sources: frozenset[int | str] = frozenset()

    def reset(self) -> None:
        self.law.reset()
        self._last_sources = frozenset()

    def step(self, own: tuple[FloatArray, FloatArray], neighbours: Mapping[int, tuple[FloatArray, FloatArray]],
             leader: tuple[FloatArray, FloatArray] | None, offsets: Mapping[int, FloatArray]) -> DroneCommand:
        """One control sample. `neighbours` maps id -> (p, q) of the neighbours heard this tick."""
        p, q = (np.asarray(x, float) for x in own)
        d_i = np.asarray(offsets[self.drone_id], float)
        views = [NeighbourView(np.asarray(pj, float), np.asarray(qj, float), np.asarray(offsets[j], float))
                 for j, (pj, qj) in sorted(neighbours.items())]
        lead = None if leader is None else (np.asarray(leader[0], float), np.asarray(leader[1], float))
        xi_p, xi_q, eps, deg = drone_errors(p, q, d_i, views, lead)
        xi_d = deg * d_i - sum((v.offset for v in views), np.zeros(3))
        sources = frozenset([*neighbours.keys(), *(["leader"] if leader is not None else [])])
        if sources != self._last_sources and hasattr(self.law, "reset_history"):
            # Topology changed (a neighbour dropped or came back): ξ jumps, so no increment spans it.
            self.law.reset_history()
        self._last_sources = sources
        out = self.law.step(LawInputs(xi_p=xi_p[None], xi_q=xi_q[None], eps=eps[None],
                                      deg=np.array([deg if deg > 0 else np.nan]), xi_d=xi_d[None]))
        diag = {k: v[0] for k, v in out.diagnostics.items()}
        return DroneCommand(velocity=out.command[0], valid=bool(out.valid[0]), saturated=bool(out.saturated[0]),
                            xi=np.concatenate([xi_p, xi_q]), diagnostics=diag)

    def snapshot(self) -> dict[str, Any]:
        return {"law": self.law.snapshot(), "sources": sorted(map(str, self._last_sources))}

    def restore(self, snap: dict[str, Any]) -> None:
        self.law.restore(snap["law"])
        self._last_sources = frozenset(int(s) if s.isdigit() else s for s in snap["sources"])
