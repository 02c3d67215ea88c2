"""What every formation law takes and returns, vectorised over m drones.

A law sees only the distributed quantities of the paper, never the graph or the sockets:
ξ_p, ξ_q (m, 3), ε (m, 3), l̄ (m,), the offset part ξ_d = l̄ d_i - Σ a_ij d_j (m, 3) and the
sample period. It returns a velocity setpoint (m, 3) in the swarm's NED frame, a validity flag per
drone and its internals for logs and replay. A drone whose inputs are not all finite gets a zero
(hold) command, valid=False, and its estimator state is left untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class LawInputs:
    xi_p: FloatArray
    xi_q: FloatArray
    eps: FloatArray
    deg: FloatArray
    xi_d: FloatArray


@dataclass(frozen=True)
class CommandLimits:
    max_speed_mps: float = 8.0
    max_vertical_speed_mps: float = 3.0

    def apply(self, v: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Clamp the horizontal norm and the vertical speed; also report which drones saturated."""
        h = np.hypot(v[:, 0], v[:, 1])
        scale = np.minimum(1.0, self.max_speed_mps / np.maximum(h, 1e-12))
        # The same products as v * [scale, scale, 1] without building that (m, 3) array each step:
        # x, y scaled column by column, and z clamped straight from v (z * 1.0 is z, bit for bit).
        out = np.empty_like(v)
        np.multiply(v[:, 0], scale, out=out[:, 0])
        np.multiply(v[:, 1], scale, out=out[:, 1])
        vz = self.max_vertical_speed_mps
        np.minimum(np.maximum(v[:, 2], -vz), vz, out=out[:, 2])
        saturated = (scale < 1.0) | (np.abs(v[:, 2]) > vz)
        return out, saturated


@dataclass
class LawOutput:
    command: FloatArray
    valid: BoolArray
    saturated: BoolArray
    diagnostics: dict[str, FloatArray] = field(default_factory=dict)


class FormationLaw(Protocol):
    """The small lifecycle every controller follows (as MRS's controller contract)."""

    m: int
    dt: float

    def reset(self) -> None: ...

    def reset_history(self) -> None: ...

    def step(self, inputs: LawInputs) -> LawOutput: ...

    def snapshot(self) -> dict[str, object]: ...

    def restore(self, snap: dict[str, object]) -> None: ...


def finite_rows(*arrays: FloatArray) -> BoolArray:
    """True for each drone whose every input is finite."""
    if all_finite(*arrays):
        return np.ones(arrays[0].shape[0], dtype=bool)
    ok = np.ones(arrays[0].shape[0], dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1)
    return ok


def all_finite(*arrays: FloatArray) -> bool:
    """True if every element of every array is finite: one reduction per array, no temporaries.

    NaN and ±inf propagate through a sum (inf - inf is NaN), so a finite total proves every term
    finite. The converse can fail only by overflow (|values| near 1e308): then this says False and
    callers take their exact per-row path, which errs on the safe side.
    """
    total = 0.0
    for a in arrays:
        total += float(_add_reduce(a, None))
    return math.isfinite(total)


_add_reduce = np.add.reduce
