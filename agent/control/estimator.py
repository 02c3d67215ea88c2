"""Pseudo-Jacobian estimation (paper Eq. 17), vectorised over m drones.

Arrays are (m, 6), channels [p_x, p_y, p_z, q_x, q_y, q_z]. Estimates are kept *normalised* by the
nominal Jacobian Φ0 (Ts·l̄ for position channels, l̄ for velocity channels), so φ̃ = Φ̂ / Φ0 = 1
means "the drone moves exactly as commanded" whatever the sample period or the number of
neighbours, and the paper's μ, ε and initial value keep one meaning for all channels.
The per-drone twin of this code is agent/control/scalar.py (`ScalarDDSMC._estimate`).

Paper, Eq. 17:
    Φ̂(k) = Φ̂(k-1) + η [y(k) - Φ̂(k-1) u(k-1)] u(k-1)^T / (μ + ||u(k-1)||^2)
    Φ̂_ll(k) = Φ̂_ll(t_1)  if |Φ̂_ll(k)| <= ε          (reset rule)
With Φ̂ diagonal (Eq. 9) the update of each diagonal element l is
    Φ̂_ll += η [y_l - Φ̂_ll u_l] u_l / (μ + ||u||^2),
and here ||u||^2 is taken over the channels that adapt (the position row, see `rows`): the velocity
row's input u_q is not an input of the position row's model (docs/controller.md, D2).

Additions beyond the paper, each measured in docs/controller.md:
  - `bounds`: projection of φ̃ onto [lo, hi] (Lemma 1 assumes a bounded PJM; this enforces it);
  - `dead_zone`: no update while |u(k-1)| is below it: without excitation the ratio y/u is noise;
  - `lag_s`: regress y on the input passed through a first-order lag (τ + latency of the
    velocity loop, about a dozen samples at 50 Hz), so the lag does not read as a small gain
    during every acceleration (the same lag model as the observer's);
  - `filter_time_s`: then low-pass both signals, so sensor noise in y does not drive Φ̂;
  - `rows`: only the position row adapts; the velocity row's one-step model is not identifiable
    (docs/controller.md A10), so it keeps its initial value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.control.law import BoolArray, FloatArray


@dataclass(frozen=True)
class EstimatorGains:
    """Eq. 17's η, μ, ε, Φ̂(t1) and the guards listed in the module docstring."""

    eta: float = 0.5
    mu: float = 0.1
    reset_threshold: float = 0.05
    initial: float = 1.0
    bounds: tuple[float, float] = (0.3, 3.0)
    dead_zone: float = 0.0
    filter_time_s: float = 0.0
    lag_s: float = 0.0
    rows: tuple[bool, bool] = (True, False)
    """Which rows (position, velocity) adapt; a frozen row keeps its initial value."""


class PseudoJacobianEstimator:
    """Diagonal PJM estimator on the data model y(k) = Φ u(k-1) + d (Eq. 17), for m drones.

    `uses_raw_output` is False: it regresses the model output y, feed-forward included, on the input
    level u (the standard-MFAC comparator regresses the raw increment instead, agent/control/mfac.py)."""

    uses_raw_output = False

    def __init__(self, gains: EstimatorGains, m: int, dt: float) -> None:
        self.gains = gains
        self.m = m
        self.dt = dt
        self._alpha = 1.0 if gains.filter_time_s <= 0 else dt / (gains.filter_time_s + dt)
        self._beta = 1.0 if gains.lag_s <= 0 else dt / (gains.lag_s + dt)
        rows = np.array([gains.rows[0]] * 3 + [gains.rows[1]] * 3)
        # The row selection at full (m, 6) shape: a (6,) operand broadcast down m rows costs several
        # times a same-shape one.
        self._frozen_full = np.ascontiguousarray(np.broadcast_to(~rows, (m, 6)))
        self._all_rows = bool(rows.all())
        self._adapted = np.flatnonzero(rows)
        self.reset()

    def reset(self) -> None:
        self.phi = np.full((self.m, 6), self.gains.initial)
        self._y_f = np.zeros((self.m, 6))
        self._u_f = np.zeros((self.m, 6))
        self._u_lag = np.zeros((self.m, 6))

    def update(self, y_norm: FloatArray, u_prev: FloatArray, y_raw: FloatArray, mask: BoolArray | None
               ) -> FloatArray:
        """One update from the normalised output increment y/Φ0 and the previous input u(k-1).

        Only drones where `mask` (m, 6, every column of a row alike) is true change; None: every
        drone. y_raw is unused here (the signature is the law's estimator seam).
        Φ̂ is a fresh array each call (the law keeps the previous one and hands it out); the filter
        states, which only this object holds, are updated in place.
        """
        g = self.gains
        if g.eta == 0.0:
            return self.phi  # nothing adapts (the "Φ̂ frozen" ablation)
        if self._beta < 1.0:
            # u_lag + β (u - u_lag)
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
        # Eq. 17: η (y - Φ̂ u) u / (μ + u²)
        step = self.phi * u
        np.subtract(y, step, out=step)
        step *= g.eta
        step *= u
        step /= self.projection_denominator(u)
        if g.dead_zone > 0:
            step = np.where(np.abs(u) > g.dead_zone, step, 0.0)
        phi = self.phi + step
        np.copyto(phi, g.initial, where=np.abs(phi) <= g.reset_threshold)  # the reset rule
        np.maximum(phi, g.bounds[0], out=phi)
        np.minimum(phi, g.bounds[1], out=phi)
        if mask is None:
            if not self._all_rows:
                np.copyto(phi, self.phi, where=self._frozen_full)
        else:
            np.copyto(phi, self.phi, where=~mask | self._frozen_full)
        self.phi = phi
        return self.phi

    def projection_denominator(self, u: FloatArray) -> FloatArray:
        """μ + ||u||² over the adapted channels, (m, 1) (Eq. 17's normalisation)."""
        ua = u[:, self._adapted]
        den: FloatArray = np.einsum("ij,ij->i", ua, ua)[:, None]
        den += self.gains.mu
        return den

    def clamped(self) -> FloatArray:
        """Per drone, 1.0 where an adapted channel of φ̃ sits at a bound of the projection."""
        lo, hi = self.gains.bounds
        at = (self.phi <= lo) | (self.phi >= hi)
        at &= ~self._frozen_full
        out: FloatArray = at.any(axis=1).astype(float)
        return out

    def snapshot(self) -> dict[str, FloatArray]:
        return {"phi": self.phi.copy(), "y_f": self._y_f.copy(), "u_f": self._u_f.copy(),
                "u_lag": self._u_lag.copy()}

    def restore(self, snap: dict[str, FloatArray]) -> None:
        self.phi = np.array(snap["phi"], float)
        self._y_f = np.array(snap["y_f"], float)
        self._u_f = np.array(snap["u_f"], float)
        self._u_lag = np.array(snap["u_lag"], float)
