"""The own velocity a formation law should use: the autopilot's, made consistent with its position.

PX4's EKF2 reports a velocity whose error is mostly a slow wandering bias (0.1-0.3 m/s, slower than
0.1 Hz on PX4 SITL) that its reported position does not share: the position stays anchored to GNSS,
the velocity does not (docs/sitl.md, "The estimate"). A law that regulates the reported positions
with a strong velocity term turns that bias into a position offset (k_v / k_p times the bias). So
before any law sees them, own velocities pass through a complementary filter:

    b(k) = b(k-1) + α (v̂(k) - Δp̂(k)/Δt - b(k-1)),   α = Δt / (τ + Δt)
    v(k) = v̂(k) - b(k)

Below 1/τ the velocity is the derivative of the reported position; above it, the autopilot's
(smoother than differentiated positions). τ = 0 passes v̂ through. Pure and vectorised: the agent runs
it for one drone per position sample, the batch simulator for every drone per control step.
Decision record: docs/decisions/0040-velocity-consistent-with-position.md.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MAX_GAP_S = 0.5
"""A gap between position samples longer than this restarts the derivative (no bias update across it)."""


class VelocityConsistency:
    """The complementary filter for m drones; `bias` is what it currently removes from v̂."""

    def __init__(self, tau_s: float, m: int = 1) -> None:
        if not (np.isfinite(tau_s) and tau_s >= 0):
            raise ValueError("tau_s must be finite and >= 0")
        self.tau_s = float(tau_s)
        self.m = m
        self.reset()

    def reset(self) -> None:
        self.bias = np.zeros((self.m, 3))
        self._p_prev: FloatArray | None = None

    def update(self, p: FloatArray, v: FloatArray, dt: float | FloatArray) -> FloatArray:
        """One position sample p (m, 3) with the velocity v̂ (m, 3) reported with it, dt after the
        previous sample; returns the consistent velocity (m, 3). Non-finite samples pass through
        and leave the state alone."""
        p = np.asarray(p, float).reshape(self.m, 3)
        v = np.asarray(v, float).reshape(self.m, 3)
        if self.tau_s <= 0:
            return v
        dt_arr = np.broadcast_to(np.asarray(dt, float), (self.m,))
        ok = np.isfinite(p).all(axis=1) & np.isfinite(v).all(axis=1) & (dt_arr > 1e-3) & (dt_arr < MAX_GAP_S)
        if self._p_prev is not None:
            ok &= np.isfinite(self._p_prev).all(axis=1)
            rate = (p - self._p_prev) / np.where(ok, dt_arr, 1.0)[:, None]
            alpha = (dt_arr / (self.tau_s + dt_arr))[:, None]
            self.bias = np.where(ok[:, None], self.bias + alpha * (v - rate - self.bias), self.bias)
        self._p_prev = np.where(np.isfinite(p), p, np.nan)
        return v - self.bias
