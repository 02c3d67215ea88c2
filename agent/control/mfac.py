"""The standard-MFAC comparator: DDSMC's controller with the paper's estimator replaced by the
standard compact-form (CFDL) MFAC projection estimator ("existing data-driven methods": the paper
compares estimation laws "while keeping the sliding-mode controller unchanged").

Specified for what u is here. In CFDL-MFAC the input is an increment Δu of an actuator level and
the output increment answers it; here the input is a velocity *level* (A3) and the position's
increment answers the level, so the standard law regresses the raw output increment on the level:

    Φ̂_ll(k) = Φ̂_ll(k-1) + η u_l(k-1) [Δξ_l(k) - Φ̂_ll(k-1) u_l(k-1)] / (μ + ||u_p(k-1)||²),
    Φ̂_ll = Φ̂(t1) if |Φ̂_ll| <= ε or its sign flips (the usual reset), then projected onto the bounds,

on the position row (the velocity row's one-step model is not identifiable, A10, for either law),
normalised by Φ0 like the paper's estimator, u the setpoint sent. What it lacks, by definition, is
the paper's construction of the data model: the output is the formation error's own increment
Δ(ξ_p + ξ_d), without the neighbours' displacement Ts·ε the paper's Y adds, and no input lag,
dead zone or low-pass. So on a moving formation it reads the neighbours' motion as a drone that
moves less than commanded. Everything around the estimator (controller, observer, learning gate,
saturation freeze) is DDSMC's, and its gains are tuned by the same procedure (sitl/tuning.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agent.control.ddsmc import DDSMC, DDSMCGains
from agent.control.law import BoolArray, CommandLimits, FloatArray

# The comparator's own tuned gains (on configs/experiments/tuning.yaml by `python -m sitl.tuning ...
# mfac`, same objective, search and budget as DDSMC; bench/tuning.json), on top of DDSMC's defaults.
MFAC_DEFAULTS: dict[str, Any] = {"k1p": 1.8047, "k1q": 2.8758, "h_p": 0.02, "eta": 0.1414, "lam": 0.1,
                                 "learn_gate_m": 2.0, "k2p": 0.0141, "k2q": 0.05}


class StandardMFACEstimator:
    """The CFDL projection estimator for a velocity-level input, m drones (the law's estimator seam)."""

    uses_raw_output = True

    def __init__(self, eta: float, mu: float, reset_threshold: float, bounds: tuple[float, float], m: int,
                 initial: float = 1.0) -> None:
        self.eta, self.mu, self.reset_threshold, self.initial = eta, mu, reset_threshold, initial
        self.bounds = bounds
        self.m = m
        self.reset()

    def reset(self) -> None:
        self.phi = np.full((self.m, 6), self.initial)

    def update(self, y_norm: FloatArray, u_prev: FloatArray, y_raw: FloatArray, mask: BoolArray | None
               ) -> FloatArray:
        """One projection step of the position row from Δξ/Φ0 (`y_raw`) and u(k-1), where `mask` is
        true (None: every drone); y_norm, the paper's output, is what it does not use."""
        if self.eta == 0.0:
            return self.phi
        u = u_prev[:, :3]
        n2 = np.einsum("ij,ij->i", u, u)[:, None] + self.mu
        old = self.phi[:, :3]
        new = old + self.eta * u * (y_raw[:, :3] - old * u) / n2
        reset = (np.abs(new) <= self.reset_threshold) | (np.sign(new) != np.sign(self.initial))
        new = np.clip(np.where(reset, self.initial, new), self.bounds[0], self.bounds[1])
        phi = self.phi.copy()
        phi[:, :3] = new if mask is None else np.where(mask[:, :3], new, old)
        self.phi = phi
        return self.phi

    def clamped(self) -> FloatArray:
        """Per drone, 1.0 where a position-row Φ̂ sits at a bound of the projection."""
        p = self.phi[:, :3]
        out: FloatArray = ((p <= self.bounds[0]) | (p >= self.bounds[1])).any(axis=1).astype(float)
        return out

    def snapshot(self) -> dict[str, FloatArray]:
        return {"phi": self.phi.copy()}

    def restore(self, snap: dict[str, FloatArray]) -> None:
        self.phi = np.array(snap["phi"], float)


def standard_mfac(gains: dict[str, Any] | None, m: int, dt: float, limits: CommandLimits | None = None) -> DDSMC:
    """The comparator law: DDSMC (its defaults, then MFAC_DEFAULTS, then `gains`) with the standard
    estimator (its η, μ, ε and projection bounds from those gains)."""
    g = DDSMCGains.from_mapping({**MFAC_DEFAULTS, **(gains or {})})
    law = DDSMC(g, m, dt, limits,
                estimator=StandardMFACEstimator(g.eta, g.mu, g.reset_threshold, g.phi_bounds, m))
    law.name = "mfac"
    return law
