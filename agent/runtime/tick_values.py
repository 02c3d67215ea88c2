"""The tick record's plain-float pieces: 3-vectors as tuples, checks on them, and a controller command
as its record. Plain floats, not numpy calls: these run several times per tick (the tick's profile,
docs/decisions/0020)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from agent.control.drone import DroneCommand
from agent.records.tick import ControlOutput, LawDiagnostics, State, Vec3


def finite_tuple3(v: np.ndarray) -> Vec3:
    # The wire format rejects non-finite values: a drone without a position reports zeros, and
    # its phase/hops tell the swarm not to trust it.
    if not finite3(v):
        return (0.0, 0.0, 0.0)
    return tuple3(v)


def tuple3(v: np.ndarray | Vec3) -> Vec3:
    x, y, z = v.tolist() if isinstance(v, np.ndarray) else v
    return (float(x), float(y), float(z))


def state_of(pq: tuple[np.ndarray, np.ndarray]) -> State:
    return (tuple3(pq[0]), tuple3(pq[1]))


def floats(v: np.ndarray | list[float] | tuple[float, ...]) -> tuple[float, ...]:
    return tuple(v.tolist() if isinstance(v, np.ndarray) else (float(x) for x in v))


def series(d: Mapping[str, Any], name: str) -> tuple[float, ...] | None:
    return floats(d[name]) if name in d else None


def flag(d: Mapping[str, Any], name: str) -> bool | None:
    """A per-drone flag: a number from the per-drone law, a one-element array from the vectorised one."""
    return bool(np.asarray(d[name]).reshape(-1)[0]) if name in d else None


def control_output(cmd: DroneCommand) -> ControlOutput:
    """The command as plain tuples (the law may reuse its arrays on the next step)."""
    d = cmd.diagnostics
    diag = LawDiagnostics(phi=series(d, "phi"), d_hat=series(d, "d_hat"), s=series(d, "s"),
                          u_sw=series(d, "u_sw"), u_eq=series(d, "u_eq"),
                          phi_clamped=flag(d, "phi_clamped"), d_hat_clamped=flag(d, "d_hat_clamped"))
    return ControlOutput(tuple3(cmd.velocity), bool(cmd.valid), bool(cmd.saturated), floats(cmd.xi), diag)


# Checks on 3-vectors in plain floats: np.all/np.array_equal cost ~5-10 µs a call in numpy's
# dispatch, several times per tick (the tick's profile, docs/decisions/0020).
def finite3(v: np.ndarray) -> bool:
    if v.shape != (3,):
        return bool(np.all(np.isfinite(v)))
    x, y, z = v.tolist()
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
