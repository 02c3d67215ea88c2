"""The standard-MFAC comparator: DDSMC's controller with the paper's estimator replaced by the
standard compact-form (CFDL) MFAC projection estimator ("existing data-driven methods", the paper's
comparison of estimation laws).

Standard form: regress the raw output increment Δξ(k) on the input increment Δu(k-1), with the
projection normalised by the whole input-increment vector,
    Φ̂(k) = Φ̂(k-1) + η Δu(k-1) [Δξ(k) - Φ̂(k-1) Δu(k-1)] / (μ + ||Δu(k-1)||^2),
and the usual reset (|Φ̂| <= ε, or a sign flip) to the initial value. No feed-forward term in the
output and no bounds: this is the formulation the paper says its model improves on.
"""

from __future__ import annotations

import numpy as np

from agent.control.ddsmc import DDSMC, DDSMCGains
from agent.control.law import BoolArray, CommandLimits, FloatArray


class StandardMFACEstimator:
    """The CFDL projection estimator for m drones (the law's estimator seam)."""

    needs_increments = True

    def __init__(self, eta: float, mu: float, reset_threshold: float, m: int, initial: float = 1.0) -> None:
        self.eta, self.mu, self.reset_threshold, self.initial = eta, mu, reset_threshold, initial
        self.m = m
        self.reset()

    def reset(self) -> None:
        self.phi = np.full((self.m, 6), self.initial)

    def update(self, y_norm: FloatArray, u_prev: FloatArray, dxi_norm: FloatArray, du_prev: FloatArray,
               mask: BoolArray | None) -> FloatArray:
        """One projection step from Δξ/Φ0 and Δu(k-1) where `mask` is true (None: every drone)."""
        if self.eta == 0.0:
            return self.phi
        norm2 = np.sum(du_prev * du_prev, axis=1, keepdims=True)
        phi = self.phi + self.eta * du_prev * (dxi_norm - self.phi * du_prev) / (self.mu + norm2)
        reset = (np.abs(phi) <= self.reset_threshold) | (np.sign(phi) != np.sign(self.initial))
        phi = np.where(reset, self.initial, phi)
        self.phi = phi if mask is None else np.where(mask, phi, self.phi)
        return self.phi

    def clamped(self) -> FloatArray:
        """No projection: never at a bound."""
        return np.zeros(self.m)

    def snapshot(self) -> dict[str, FloatArray]:
        return {"phi": self.phi.copy()}

    def restore(self, snap: dict[str, FloatArray]) -> None:
        self.phi = np.array(snap["phi"], float)


def standard_mfac(gains: DDSMCGains, m: int, dt: float, limits: CommandLimits | None = None) -> DDSMC:
    """The comparator law: DDSMC with the standard estimator (η, μ, ε from the gains)."""
    law = DDSMC(gains, m, dt, limits,
                estimator=StandardMFACEstimator(gains.eta, gains.mu, gains.reset_threshold, m))
    law.name = "mfac"
    return law
