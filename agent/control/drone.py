"""The per-drone path: what one agent runs each tick, from what that drone hears.

`DroneController` turns own state, the neighbours currently heard (fresh ones only: the runtime
drops stale ones), the leader (if heard) and the formation offsets into one velocity setpoint.
DDSMC runs on `ScalarDDSMC` (agent/control/scalar.py: the law's per-drone reference in plain
floats, ~10x cheaper for one drone); the comparison laws (baseline, mfac) run their vectorised law
with m = 1. Tests prove both paths give the simulator's commands (tests/control/test_ddsmc.py,
test_scalar.py).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.control.ddsmc import DDSMCGains
from agent.control.errors import NeighbourView, drone_errors
from agent.control.factory import make_law
from agent.control.law import CommandLimits, FloatArray, FormationLaw, LawInputs
from agent.control.scalar import ScalarDDSMC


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
        self.scalar: ScalarDDSMC | None = None
        self.vector: FormationLaw | None = None
        self.law: ScalarDDSMC | FormationLaw  # the lifecycle (reset, reset_history, snapshot, restore)
        if kind == "ddsmc":
            self.law = self.scalar = ScalarDDSMC(DDSMCGains.from_mapping(dict(gains or {})), dt, limits)
        else:
            self.law = self.vector = make_law(kind, dict(gains or {}), 1, dt, limits)
        self._last_sources: frozenset[int | str] = frozenset()

    def reset(self) -> None:
        self.law.reset()
        self._last_sources = frozenset()

    def step(self, own: tuple[FloatArray, FloatArray], neighbours: Mapping[int, tuple[FloatArray, FloatArray]],
             leader: tuple[FloatArray, FloatArray] | None, offsets: Mapping[int, FloatArray]) -> DroneCommand:
        """One control sample. `neighbours` maps id -> (p, q) of the neighbours heard this tick."""
        if self.vector is None:
            return self._step_scalar(own, neighbours, leader, offsets)
        p, q = (np.asarray(x, float) for x in own)
        d_i = np.asarray(offsets[self.drone_id], float)
        views = [NeighbourView(np.asarray(pj, float), np.asarray(qj, float), np.asarray(offsets[j], float))
                 for j, (pj, qj) in sorted(neighbours.items())]
        lead = None if leader is None else (np.asarray(leader[0], float), np.asarray(leader[1], float))
        xi_p, xi_q, eps, deg = drone_errors(p, q, d_i, views, lead)
        xi_d = deg * d_i - sum((v.offset for v in views), np.zeros(3))
        sources = _sources(neighbours, leader)
        if sources != self._last_sources:
            # Topology changed (a neighbour dropped or came back): ξ jumps, so no increment spans it.
            self.vector.reset_history()
        self._last_sources = sources
        out = self.vector.step(LawInputs(xi_p=xi_p[None], xi_q=xi_q[None], eps=eps[None],
                                      deg=np.array([deg if deg > 0 else np.nan]), xi_d=xi_d[None]))
        diag = {k: v[0] for k, v in out.diagnostics.items()}
        return DroneCommand(velocity=out.command[0], valid=bool(out.valid[0]), saturated=bool(out.saturated[0]),
                            xi=np.concatenate([xi_p, xi_q]), diagnostics=diag)

    def _step_scalar(self, own: tuple[FloatArray, FloatArray], neighbours: Mapping[int, tuple[FloatArray, FloatArray]],
                     leader: tuple[FloatArray, FloatArray] | None, offsets: Mapping[int, FloatArray]) -> DroneCommand:
        """drone_errors in floats, then ScalarDDSMC: the same numbers without NumPy's per-call cost."""
        assert self.scalar is not None
        # Channels unrolled and sums kept in the order drone_errors uses (sorted ids, then the
        # leader), so the result is the vectorised path's to the last bit of each sum.
        px, py, pz = _floats(own[0])
        qx, qy, qz = _floats(own[1])
        di0, di1, di2 = _floats(offsets[self.drone_id])
        x0, x1, x2 = px - di0, py - di1, pz - di2
        xp0 = xp1 = xp2 = e0 = e1 = e2 = sd0 = sd1 = sd2 = 0.0
        deg = 0.0
        for j, (pj_, qj_) in sorted(neighbours.items()):
            d0, d1, d2 = _floats(offsets[j])
            pj0, pj1, pj2 = _floats(pj_)
            qj0, qj1, qj2 = _floats(qj_)
            xp0 += x0 - (pj0 - d0)
            xp1 += x1 - (pj1 - d1)
            xp2 += x2 - (pj2 - d2)
            e0 += qj0
            e1 += qj1
            e2 += qj2
            sd0 += d0
            sd1 += d1
            sd2 += d2
            deg += 1.0
        if leader is not None:
            l0, l1, l2 = _floats(leader[0])
            v0, v1, v2 = _floats(leader[1])
            xp0 += x0 - l0
            xp1 += x1 - l1
            xp2 += x2 - l2
            e0 += v0
            e1 += v1
            e2 += v2
            deg += 1.0
        xi_p = [xp0, xp1, xp2]
        eps = [e0, e1, e2]
        xi_q = [deg * qx - e0, deg * qy - e1, deg * qz - e2]
        xi_d = [deg * di0 - sd0, deg * di1 - sd1, deg * di2 - sd2]
        sources = _sources(neighbours, leader)
        if sources != self._last_sources:
            self.scalar.reset_history()
        self._last_sources = sources
        cmd, valid, sat, diag = self.scalar.step(xi_p, xi_q, eps, deg if deg > 0 else math.nan, xi_d)
        return DroneCommand(velocity=np.array(cmd), valid=valid, saturated=sat, xi=np.array([*xi_p, *xi_q]),
                            diagnostics=diag)  # type: ignore[arg-type]

    def snapshot(self) -> dict[str, Any]:
        return {"law": self.law.snapshot(), "sources": sorted(map(str, self._last_sources))}

    def restore(self, snap: dict[str, Any]) -> None:
        self.law.restore(snap["law"])
        self._last_sources = frozenset(int(s) if s.isdigit() else s for s in snap["sources"])


def _sources(neighbours: Mapping[int, object], leader: object | None) -> frozenset[int | str]:
    """Who this drone hears: its neighbours' ids and "leader"."""
    heard: list[int | str] = [*neighbours.keys()]
    if leader is not None:
        heard.append("leader")
    return frozenset(heard)


def _floats(v: FloatArray | list[float] | tuple[float, ...]) -> list[float]:
    """Python floats from an array or a sequence (ndarray.tolist is the fast path)."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]
