"""Distributed formation errors ξ_p, ξ_q and the neighbour velocity sum ε (paper Eqs. 3-5).

    ξ_p,i = Σ_j a_ij ((p_i - d_i) - (p_j - d_j)) + b_i (p_i - p_0 - d_i)
    ξ_q,i = Σ_j a_ij (q_i - q_j) + b_i (q_i - q_0)
    ε_i   = Σ_j a_ij q_j + b_i q_0

Two paths compute the same numbers: `swarm_errors` over whole arrays (the batch simulator, any
leading batch shape), `drone_errors` from one drone's view of its neighbours (what an agent has).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NeighbourView:
    """What drone i knows of one source it listens to."""

    position: FloatArray
    velocity: FloatArray
    offset: FloatArray
    weight: float = 1.0


def swarm_errors(p: FloatArray, q: FloatArray, p0: FloatArray, q0: FloatArray, d: FloatArray,
                 A: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ξ_p, ξ_q, ε for all drones.

    p, q: (..., n, 3); p0, q0: (..., 3); d: (n, 3) or (..., n, 3); A: (n, n); b: (n,).
    Returns three arrays of shape (..., n, 3).
    """
    x = p - d
    deg = (A.sum(axis=1) + b)[:, None]
    bb = b[:, None]
    # p0[..., None, :] is np.expand_dims(p0, -2) without its Python-level axis normalisation.
    p0e = p0[..., None, :]
    q0e = q0[..., None, :]
    xi_p = deg * x - A @ x - bb * p0e
    eps = A @ q + bb * q0e
    xi_q = deg * q - eps
    return xi_p, xi_q, eps


class SwarmErrors:
    """`swarm_errors` for one fixed graph, with what does not change per step computed once.

    Bit for bit the numbers of `swarm_errors(p, q, p0, q0, d, A, b)` (A and b are copied here, so
    later edits of the caller's arrays do not apply). When every row of A has at most two nonzero
    weights and they are all 1.0 (every graph `FormationGraph.from_neighbours` builds with at most
    two neighbours per drone), `A @ x` is computed by gathering the neighbours' rows instead of a
    dense matmul: at n = 1000 the matmul reads 8 MB of mostly zeros per product.

    Why the gather gives the matmul's bits: a matmul sums a_ij x_j over j into an accumulator that
    starts at +0.0. With unit weights each product is x_j exactly (a fused multiply-add with a = 1
    rounds once, like an add), the zero weights add ±0.0 (which leaves a nonzero sum unchanged and
    keeps a zero sum +0.0), and two terms give one rounding in either order. So the result is
    (x_j1 + x_j2) + 0.0, the trailing + 0.0 turning the one possible -0.0 into the matmul's +0.0.
    Missing neighbours gather a row of +0.0. That holds for finite x only: 0 * inf is NaN, so a
    non-finite x_j poisons every row of the matmul but only j's neighbours here; any non-finite
    input shows in the outputs (ξ_p,j = l̄_j x_j - ..., ε through b·q0), so when an output is not
    finite the dense formula is evaluated instead and its result returned.
    Rows with three or more neighbours, or other weights, use the dense formula always (their sum
    order inside the matmul is the BLAS kernel's, not something to reproduce).
    """

    def __init__(self, A: FloatArray, b: FloatArray) -> None:
        self.A = np.array(A, dtype=float)
        self.b = np.array(b, dtype=float)
        n = self.A.shape[0]
        self.n = n
        self.deg = (self.A.sum(axis=1) + self.b)[:, None]
        self.bb = self.b[:, None]
        nz = self.A != 0
        counts = nz.sum(axis=1)
        self.sparse = bool(np.all(self.A[nz] == 1.0)) and int(counts.max(initial=0)) <= 2
        # Neighbour columns per row, padded with index n (a row of +0.0 appended to x and q).
        cols = np.full((n, 2), n, dtype=np.intp)
        for i in range(n):
            js = np.flatnonzero(nz[i])[:2]
            cols[i, :len(js)] = js
        self._j0, self._j1 = cols[:, 0].copy(), cols[:, 1].copy()

    def __call__(self, p: FloatArray, q: FloatArray, p0: FloatArray, q0: FloatArray,
                 d: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """ξ_p, ξ_q, ε for all drones; shapes as `swarm_errors`."""
        if not self.sparse:
            return self._dense(p, q, p0, q0, d)
        n = self.n
        lead = p.shape[:-2]
        # x and q with a zero row appended, so a missing neighbour gathers +0.0.
        xq = np.empty((2, *lead, n + 1, 3))
        xq[..., n, :] = 0.0
        x = xq[0, ..., :n, :]
        np.subtract(p, d, out=x)
        xq[1, ..., :n, :] = q
        # Both products at once: rows j0 and j1 of [x; q], summed, then + 0.0 (see the class docstring).
        ax = xq[..., self._j0, :]
        ax += xq[..., self._j1, :]
        ax += 0.0
        out = np.empty((3, *lead, n, 3))
        xi_p, xi_q, eps = out[0], out[1], out[2]
        np.multiply(self.deg, x, out=xi_p)
        xi_p -= ax[0]
        xi_p -= self.bb * p0[..., None, :]
        np.multiply(self.bb, q0[..., None, :], out=eps)
        np.add(ax[1], eps, out=eps)
        np.multiply(self.deg, q, out=xi_q)
        xi_q -= eps
        if not math.isfinite(float(np.add.reduce(out, None))):
            return self._dense(p, q, p0, q0, d)
        return xi_p, xi_q, eps

    def _dense(self, p: FloatArray, q: FloatArray, p0: FloatArray, q0: FloatArray,
               d: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """`swarm_errors`' own operations, with its degree vector computed once."""
        A, bb = self.A, self.bb
        x = p - d
        xi_p = self.deg * x - A @ x - bb * p0[..., None, :]
        eps = A @ q + bb * q0[..., None, :]
        xi_q = self.deg * q - eps
        return xi_p, xi_q, eps


def drone_errors(p: FloatArray, q: FloatArray, d: FloatArray, neighbours: Sequence[NeighbourView],
                 leader: tuple[FloatArray, FloatArray] | None,
                 leader_weight: float = 1.0) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """ξ_p, ξ_q, ε (each (3,)) and l̄ = Σ a_ij + b_i for one drone from what it hears.

    `leader` is (p0, q0) if this drone hears the leader, else None.
    """
    x = p - d
    xi_p = np.zeros(3)
    eps = np.zeros(3)
    deg = 0.0
    for nb in neighbours:
        xi_p += nb.weight * (x - (nb.position - nb.offset))
        eps += nb.weight * nb.velocity
        deg += nb.weight
    if leader is not None:
        p0, q0 = leader
        xi_p += leader_weight * (x - p0)
        eps += leader_weight * q0
        deg += leader_weight
    xi_q = deg * q - eps
    return xi_p, xi_q, eps, deg
