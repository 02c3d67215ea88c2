"""Pseudo-Jacobian estimation: the paper's diagonal PJM law (Eq. 17) and the standard MFAC law.

Both work on m drones at once; arrays are (m, 6), channels [p_x, p_y, p_z, q_x, q_y, q_z].
Estimates are kept *normalised* by the nominal Jacobian Φ0 (Ts·l̄ for position channels, l̄ for
velocity channels), so φ̃ = Φ̂ / Φ0 = 1 means "the drone moves exactly as commanded" whatever the
sample period or the number of neighbours, and the paper's μ, ε and initial value keep one meaning
for all channels.

Paper, Eq. 17, element-wise on the diagonal:
    Φ̂(k) = Φ̂(k-1) + η [y(k) - Φ̂(k-1) u(k-1)] u(k-1) / (μ + u(k-1)^2)
    Φ̂_ll(k) = Φ̂_ll(t_1)  if |Φ̂_ll(k)| <= ε          (reset rule)

Additions beyond the paper, each optional and measured in docs/controller.md:
  - `bounds`: projection of φ̃ onto [lo, hi] (Lemma 1 assumes a bounded PJM; this enforces it);
  - `dead_zone`: no update while |u(k-1)| is below it: without excitation the ratio y/u is noise;
  - `lag_s`: regress y on the input passed through a first-order lag (τ + latency of the
    velocity loop, about a dozen samples at 50 Hz), so the lag does not read as a small gain
    during every acceleration (the same lag model as the observer's);
  - `filter_time_s`: then low-pass both signals, so sensor noise in y does not drive Φ̂.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EstimatorGains:
    eta: float = 0.5
    mu: float = 0.1
    reset_threshold: float = 0.05
    initial: float = 1.0
    adapt: bool = True
    bounds: tuple[float, float] | None = (0.3, 3.0)
    dead_zone: float = 0.0
    filter_time_s: float = 0.0
    lag_s: float = 0.0
    rows: tuple[bool, bool] = (True, True)
    """Which rows (position, velocity) adapt; a frozen row keeps its initial value."""


class PseudoJacobianEstimator:
    """Diagonal PJM estimator on the paper's data model y(k) = Φ u(k-1) + d (Eq. 17)."""

    def __init__(self, gains: EstimatorGains, m: int, dt: float) -> None:
        self.gains = gains
        self.m = m
        self.dt = dt
        self._alpha = 1.0 if gains.filter_time_s <= 0 else dt / (gains.filter_time_s + dt)
        self._beta = 1.0 if gains.lag_s <= 0 else dt / (gains.lag_s + dt)
        self._rows = np.array([gains.rows[0]] * 3 + [gains.rows[1]] * 3)
        # For update_fast: the row selection at full (m, 6) shape (a (6,) operand broadcast down m
        # rows costs several times a same-shape one) and whether it selects everything.
        self._rows_full = np.ascontiguousarray(np.broadcast_to(self._rows, (m, 6)))
        self._all_rows = bool(self._rows.all())
        self.reset()

    def reset(self) -> None:
        self.phi = np.full((self.m, 6), self.gains.initial)
        self._y_f = np.zeros((self.m, 6))
        self._u_f = np.zeros((self.m, 6))
        self._u_lag = np.zeros((self.m, 6))

    def update(self, y_norm: FloatArray, u_prev: FloatArray, dxi_norm: FloatArray, du_prev: FloatArray,
               mask: FloatArray) -> FloatArray:
        """One update from the normalised output increment y/Φ0 and the previous input u(k-1).

        Only drones where `mask` (m, 1) is true change. dxi_norm and du_prev are unused here (the
        standard MFAC law needs them); the signature is shared.
        """
        g = self.gains
        if not g.adapt:
            return self.phi
        if self._beta < 1.0:
            self._u_lag = np.where(mask, self._u_lag + self._beta * (u_prev - self._u_lag), self._u_lag)
            u_prev = self._u_lag
        if self._alpha < 1.0:
            self._y_f = np.where(mask, self._y_f + self._alpha * (y_norm - self._y_f), self._y_f)
            self._u_f = np.where(mask, self._u_f + self._alpha * (u_prev - self._u_f), self._u_f)
            y, u = self._y_f, self._u_f
        else:
            y, u = y_norm, u_prev
        step = g.eta * (y - self.phi * u) * u / (g.mu + u * u)
        if g.dead_zone > 0:
            step = np.where(np.abs(u) > g.dead_zone, step, 0.0)
        phi = self.phi + step
        phi = np.where(np.abs(phi) <= g.reset_threshold, g.initial, phi)
        if g.bounds is not None:
            phi = np.minimum(np.maximum(phi, g.bounds[0]), g.bounds[1])
        self.phi = np.where(mask & self._rows, phi, self.phi)
        return self.phi

    def update_fast(self, y_norm: FloatArray, u_prev: FloatArray, dxi_norm: FloatArray, du_prev: FloatArray,
                    mask: FloatArray | None) -> FloatArray:
        """`update` with mask (m, 6) at full width, or None for every drone: the same numbers.

        Each expression of `update` is kept, operand for operand (only commuted, which IEEE
        addition and multiplication allow bit for bit), but written into a few temporaries
        with `out=`, and np.where(mask, new, old) becomes a masked copy (or a plain assignment
        when every drone is selected). Filter states are updated in place: nothing outside this
        object holds them (snapshot copies). Φ̂ itself is always a fresh array, because the law
        keeps the previous one and hands it out in its diagnostics.
        """
        g = self.gains
        if not g.adapt:
            return self.phi
        if self._beta < 1.0:
            new = u_prev - self._u_lag
            new *= self._beta
            new += self._u_lag
            if mask is None:
                self._u_lag = new
            else:
                np.copyto(self._u_lag, new, where=mask)
            u_prev = self._u_lag
        if self._alpha < 1.0:
            a = self._alpha
            ny = y_norm - self._y_f
            ny *= a
            ny += self._y_f
            nu = u_prev - self._u_f
            nu *= a
            nu += self._u_f
            if mask is None:
                self._y_f, self._u_f = ny, nu
            else:
                np.copyto(self._y_f, ny, where=mask)
                np.copyto(self._u_f, nu, where=mask)
            y, u = self._y_f, self._u_f
        else:
            y, u = y_norm, u_prev
        # g.eta * (y - self.phi * u) * u / (g.mu + u * u)
        step = self.phi * u
        np.subtract(y, step, out=step)
        step *= g.eta
        step *= u
        den = u * u
        den += g.mu
        step /= den
        if g.dead_zone > 0:
            step = np.where(np.abs(u) > g.dead_zone, step, 0.0)
        phi = self.phi + step
        np.copyto(phi, g.initial, where=np.abs(phi) <= g.reset_threshold)
        if g.bounds is not None:
            np.maximum(phi, g.bounds[0], out=phi)
            np.minimum(phi, g.bounds[1], out=phi)
        if mask is None:
            if not self._all_rows:
                np.copyto(phi, self.phi, where=~self._rows_full)
        else:
            np.copyto(phi, self.phi, where=~(mask & self._rows_full))
        self.phi = phi
        return self.phi

    def snapshot(self) -> dict[str, FloatArray]:
        return {"phi": self.phi.copy(), "y_f": self._y_f.copy(), "u_f": self._u_f.copy(),
                "u_lag": self._u_lag.copy()}

    def restore(self, snap: dict[str, FloatArray]) -> None:
        self.phi = snap["phi"].copy()
        self._y_f = snap["y_f"].copy()
        self._u_f = snap["u_f"].copy()
        self._u_lag = snap["u_lag"].copy()


class StandardMFACEstimator(PseudoJacobianEstimator):
    """The standard compact-form (CFDL) MFAC projection estimator, for the paper's comparison.

    Standard form: regress the raw output increment Δξ(k) on the input increment Δu(k-1), with
    the projection normalised by the whole input-increment vector,
        Φ̂(k) = Φ̂(k-1) + η Δu(k-1) [Δξ(k) - Φ̂(k-1) Δu(k-1)] / (μ + ||Δu(k-1)||^2),
    and the usual reset (|Φ̂| <= ε, or sign flip) to the initial value. No feed-forward term in
    the output and no bounds: this is the formulation the paper says its model improves on.
    """

    def update(self, y_norm: FloatArray, u_prev: FloatArray, dxi_norm: FloatArray, du_prev: FloatArray,
               mask: FloatArray) -> FloatArray:
        g = self.gains
        if not g.adapt:
            return self.phi
        norm2 = np.sum(du_prev * du_prev, axis=1, keepdims=True)
        phi = self.phi + g.eta * du_prev * (dxi_norm - self.phi * du_prev) / (g.mu + norm2)
        reset = (np.abs(phi) <= g.reset_threshold) | (np.sign(phi) != np.sign(g.initial))
        self.phi = np.where(mask, np.where(reset, g.initial, phi), self.phi)
        return self.phi

    def update_fast(self, y_norm: FloatArray, u_prev: FloatArray, dxi_norm: FloatArray, du_prev: FloatArray,
                    mask: FloatArray | None) -> FloatArray:
        """`update` with a full-width mask or None (every drone); np.where(True, a, b) is a's values."""
        return self.update(y_norm, u_prev, dxi_norm, du_prev, np.True_ if mask is None else mask)
