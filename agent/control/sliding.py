"""Discrete integral sliding surface and the switching law (paper Eqs. 21 and 24).

    s(k)   = e(k) - e(k_0) + Σ_{j<k} (K1 e(j) + K2 sig(e(j))^γ1)
    u_s(k) = (Φ̂ + δ)^-1 (λ_s sat(s / φ_b) + B1 s + B2 sig(s)^γ2)

with sig(x)^γ = sign(x)·|x|^γ. Under the equivalent control the nominal closed loop is
e(k+1) = (I - K1) e(k) - K2 sig(e(k))^γ1, along which s stays at zero: s measures how far the
real drone has departed from what the data model promised, and the switching law pushes back.

Departures from the paper, measured in docs/controller.md:
  - the surface subtracts e(k_0), the error at activation, so a drone that starts 3 m out of
    formation is already on the surface (no reaching phase, no wind-up of Σ from the start);
  - sgn(s) is replaced by a boundary layer sat(s / φ_b): sgn at 50 Hz chatters the setpoint;
  - the sum is frozen while the command saturates and |s| is bounded (anti-windup).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def sig(x: FloatArray, gamma: float) -> FloatArray:
    """sign(x)·|x|^γ, the paper's sig(x)^γ."""
    return np.sign(x) * np.abs(x) ** gamma


@dataclass(frozen=True)
class SlidingGains:
    k1: tuple[float, float] = (0.2, 0.0)
    """Per-step K1 for the position and velocity rows."""
    k2: tuple[float, float] = (0.0, 0.0)
    gamma1: float = 7.0 / 9.0
    lambda_s: tuple[float, float] = (0.0, 0.0)
    """Per-step λ_s for the position and velocity rows (likewise B1, B2)."""
    boundary: float = 0.05
    b1: tuple[float, float] = (0.0, 0.0)
    b2: tuple[float, float] = (0.0, 0.0)
    gamma2: float = 0.5
    s_limit: float = 2.0
    switching: bool = True


class IntegralSlidingSurface:
    """Eq. 21 state (Σ and e(k0)) for m drones, and the switching law of Eq. 24."""

    def __init__(self, gains: SlidingGains, m: int) -> None:
        self.gains = gains
        self.m = m
        self.K1 = np.array([gains.k1[0]] * 3 + [gains.k1[1]] * 3)
        self.K2 = np.array([gains.k2[0]] * 3 + [gains.k2[1]] * 3)
        self.lambda_s = np.array([gains.lambda_s[0]] * 3 + [gains.lambda_s[1]] * 3)
        self.B1 = np.array([gains.b1[0]] * 3 + [gains.b1[1]] * 3)
        self.B2 = np.array([gains.b2[0]] * 3 + [gains.b2[1]] * 3)
        self._use_k2 = bool(np.any(self.K2))
        self._use_b1 = bool(np.any(self.B1))
        self._use_b2 = bool(np.any(self.B2))
        # The *_fast methods' gains at full (m, 6) shape: a (6,) operand broadcast down m rows costs
        # several times a same-shape one; the values are the same.
        full = (m, 6)
        self._k1_full = np.ascontiguousarray(np.broadcast_to(self.K1, full))
        self._k2_full = np.ascontiguousarray(np.broadcast_to(self.K2, full))
        self._lambda_s_full = np.ascontiguousarray(np.broadcast_to(self.lambda_s, full))
        self._b1_full = np.ascontiguousarray(np.broadcast_to(self.B1, full))
        self._b2_full = np.ascontiguousarray(np.broadcast_to(self.B2, full))
        self.reset()

    def reset(self) -> None:
        self.acc = np.zeros((self.m, 6))
        self.e0 = np.zeros((self.m, 6))
        self.active = np.zeros((self.m, 1), dtype=bool)
        self._all_active = False

    def reaching_term(self, e: FloatArray) -> FloatArray:
        """K1 e + K2 sig(e)^γ1: the per-step decrement the equivalent control asks of e."""
        out = self.K1 * e
        if self._use_k2:
            out = out + self.K2 * sig(e, self.gains.gamma1)
        return out

    def surface(self, e: FloatArray) -> FloatArray:
        """s(k) for the current error; on first call after reset, latches e(k_0)."""
        self.e0 = np.where(self.active, self.e0, e)
        self.active[:] = True
        s = e - self.e0 + self.acc
        lim = self.gains.s_limit
        return np.minimum(np.maximum(s, -lim), lim)

    def accumulate(self, reaching: FloatArray, frozen: FloatArray | None = None) -> None:
        """Add this step's K1 e + K2 sig(e) to Σ, except on drones whose command saturated."""
        if frozen is None:
            self.acc = self.acc + reaching
        else:
            self.acc = self.acc + np.where(frozen, 0.0, reaching)

    def switching(self, s: FloatArray) -> FloatArray:
        """λ_s sat(s/φ_b) + B1 s + B2 sig(s)^γ2 (before division by Φ̂ + δ)."""
        g = self.gains
        if not g.switching:
            return np.zeros_like(s)
        out = self.lambda_s * np.minimum(np.maximum(s / g.boundary, -1.0), 1.0)
        if self._use_b1:
            out = out + self.B1 * s
        if self._use_b2:
            out = out + self.B2 * sig(s, g.gamma2)
        return out

    # -- the same three steps for (m, 6) arrays, with full-shape gains and in-place temporaries ----
    def reaching_term_fast(self, e: FloatArray) -> FloatArray:
        """`reaching_term`, bit for bit (K1 e + K2 sig(e)^γ1, products commuted only)."""
        out = self._k1_full * e
        if self._use_k2:
            t = sig(e, self.gains.gamma1)
            t *= self._k2_full
            out += t
        return out

    def surface_fast(self, e: FloatArray) -> FloatArray:
        """`surface`, bit for bit; once every drone has latched e(k0), the latch is skipped."""
        if not self._all_active:
            self.e0 = np.where(self.active, self.e0, e)
            self.active[:] = True
            self._all_active = True
        s = e - self.e0
        s += self.acc
        lim = self.gains.s_limit
        np.maximum(s, -lim, out=s)
        np.minimum(s, lim, out=s)
        return s

    def switching_fast(self, s: FloatArray) -> FloatArray:
        """`switching`, bit for bit."""
        g = self.gains
        if not g.switching:
            return np.zeros_like(s)
        out = s / g.boundary
        np.maximum(out, -1.0, out=out)
        np.minimum(out, 1.0, out=out)
        out *= self._lambda_s_full
        if self._use_b1:
            out += self._b1_full * s
        if self._use_b2:
            t = sig(s, g.gamma2)
            t *= self._b2_full
            out += t
        return out

    def snapshot(self) -> dict[str, FloatArray]:
        return {"acc": self.acc.copy(), "e0": self.e0.copy(), "active": self.active.copy()}

    def restore(self, snap: dict[str, FloatArray]) -> None:
        self.acc = snap["acc"].copy()
        self.e0 = snap["e0"].copy()
        self.active = snap["active"].copy()
        self._all_active = bool(self.active.all())
