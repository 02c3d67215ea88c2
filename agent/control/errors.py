"""Distributed formation errors ξ_p, ξ_q and the neighbour velocity sum ε (paper Eqs. 3-5).

    ξ_p,i = Σ_j a_ij ((p_i - d_i) - (p_j - d_j)) + b_i (p_i - p_0 - d_i)
    ξ_q,i = Σ_j a_ij (q_i - q_j) + b_i (q_i - q_0)
    ε_i   = Σ_j a_ij q_j + b_i q_0

Two paths compute the same numbers: `swarm_errors` over whole arrays (the batch simulator, any
leading batch shape), `drone_errors` from one drone's view of its neighbours (what an agent has).
"""

from __future__ import annotations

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
    p0e = np.expand_dims(p0, -2)
    q0e = np.expand_dims(q0, -2)
    xi_p = deg * x - A @ x - bb * p0e
    eps = A @ q + bb * q0e
    xi_q = deg * q - eps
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
