"""Discrete integral sliding surface and the switching law (paper Eqs. 21 and 24), vectorised.

    s(k)   = e(k) - e(k_0) + Σ_{j<k} (K1 e(j) + K2 sig(e(j))^γ1)
    u_s(k) = (Φ̂ + δ)^-1 (λ_s sat(s / φ_b) + B1 s + B2 sig(s)^γ2)

with sig(x)^γ = sign(x)·|x|^γ. If the data model were exact, the equivalent control would give
e(k+1) = (I - K1) e(k) - K2 sig(e(k))^γ1, along which s stays at zero: s measures how far the real
drone has departed from what the data model promised, and the switching law pushes back. (For
the velocity row the one-step model is not exact and K1 is not a contraction rate:
docs/controller.md, "What the law is".) The per-drone twin is agent/control/scalar.py.

Departures from the paper, measured in docs/controller.md:
  - the surface subtracts e(k_0), the error at activation, so a drone that starts 3 m out of
    formation is already on the surface (no reaching phase, no wind-up of Σ from the start);
  - sgn(s) is replaced by a boundary layer sat(s / φ_b): sgn at 50 Hz chatters the setpoint;
  - the sum is frozen while the command saturates and |s| is bounded (anti-windup).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.control.law import BoolArray, FloatArray


def sig(x: FloatArray, gamma: float) -> FloatArray:
    """sign(x)·|x|^γ, the paper's sig(x)^γ."""
    out: FloatArray = np.sign(x) * np.abs(x) ** gamma
    return out


@dataclass(frozen=True)
class SlidingGains:
    """Per-step gains of the position and velocity rows (the law scales its rates by Ts)."""

    k1: tuple[float, float] = (0.2, 0.0)
    k2: tuple[float, float] = (0.0, 0.0)
    gamma1: float = 7.0 / 9.0
    lambda_s: tuple[float, float] = (0.0, 0.0)
    boundary: float = 0.05
    b1: tuple[float, float] = (0.0, 0.0)
    b2: tuple[float, float] = (0.0, 0.0)
    gamma2: float = 0.5
    s_limit: float = 2.0


def _row_pair(pair: tuple[float, float], m: int) -> FloatArray:
    """A (p, q) gain pair at full (m, 6) shape (same-shape operands are cheaper than broadcasts)."""
    return np.ascontiguousarray(np.broadcast_to(np.array([pair[0]] * 3 + [pair[1]] * 3), (m, 6)))


class IntegralSlidingSurface:
    """Eq. 21 state (Σ and e(k0)) for m drones, and the switching law of Eq. 24."""

    def __init__(self, gains: SlidingGains, m: int) -> None:
        self.gains = gains
        self.m = m
        self.K1 = _row_pair(gains.k1, m)
        self.K2 = _row_pair(gains.k2, m)
        self.lambda_s = _row_pair(gains.lambda_s, m)
        self.B1 = _row_pair(gains.b1, m)
        self.B2 = _row_pair(gains.b2, m)
        self._use_k2 = any(gains.k2)
        self._use_b1 = any(gains.b1)
        self._use_b2 = any(gains.b2)
        self.switching_on = any(gains.lambda_s) or self._use_b1 or self._use_b2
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
            t = sig(e, self.gains.gamma1)
            t *= self.K2
            out += t
        return out

    def surface(self, e: FloatArray) -> FloatArray:
        """s(k) for the current error; on the first call after reset, latches e(k_0)."""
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

    def accumulate(self, reaching: FloatArray, frozen: BoolArray | None = None) -> None:
        """Add this step's K1 e + K2 sig(e) to Σ, except on drones where `frozen` (m, 1) is true."""
        if frozen is None:
            self.acc = self.acc + reaching
        else:
            self.acc = self.acc + np.where(frozen, 0.0, reaching)

    def switching(self, s: FloatArray) -> FloatArray:
        """λ_s sat(s/φ_b) + B1 s + B2 sig(s)^γ2 (before division by Φ̂ + δ)."""
        g = self.gains
        out = s / g.boundary
        np.maximum(out, -1.0, out=out)
        np.minimum(out, 1.0, out=out)
        out *= self.lambda_s
        if self._use_b1:
            out += self.B1 * s
        if self._use_b2:
            t = sig(s, g.gamma2)
            t *= self.B2
            out += t
        return out

    def snapshot(self) -> dict[str, FloatArray]:
        return {"acc": self.acc.copy(), "e0": self.e0.copy(), "active": self.active.copy()}

    def restore(self, snap: dict[str, FloatArray]) -> None:
        self.acc = np.array(snap["acc"], float)
        self.e0 = np.array(snap["e0"], float)
        self.active = np.array(snap["active"], bool)
        self._all_active = bool(self.active.all())
