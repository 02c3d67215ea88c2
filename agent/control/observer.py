"""Extended state observer for the lumped disturbance d̃ of the data model (paper Eq. 20), vectorised.

Paper, Eq. 20:
    ŷ(k)   = (Φ̂(k-1) + δ) u(k-1) + d̂(k-1)
    d̂(k)   = d̂(k-1) + H (y(k) - ŷ(k))

Arrays are (m, 6) and, like the estimator, in units normalised by the nominal Jacobian Φ0 (so d̂
reads directly as "velocity the drone did not get", m/s, in every channel). The per-drone twin of
this code is agent/control/scalar.py (`ScalarDDSMC._observe`). What the flying observer does
differently from the printed one, each measured in docs/controller.md (the printed forms are
ablations in sitl/ablation.py):

* predictor Φ̂ u, not (Φ̂ + δ) u (A6): with δ in it d̂ converges to -δ·u and cancels the δ the
  paper added on purpose; without it the observer acts as integral action on the model mismatch,
  which is what rejects a steady wind that the inner loop does not;
* the input through a first-order lag of `lag_s` (A7): the velocity loop follows a setpoint only
  after τ + latency (about 13 samples at 50 Hz); read through the one-step model that lag looks
  like a disturbance during every transient and an integrating observer winds up on it. With the
  lag in the predictor d̂ learns only what the lag does not explain: wind, drag and gain errors;
* second order (A15): Eq. 20 is a first-order filter of the innovation ν = y - ŷ, and the position
  row's y is a position *difference* over one sample, so 1 cm of sensor noise reads as ~0.7 m/s of
  innovation, passed flat up to Nyquist (h/Ts of it) into d̂. Here the standard linear ESO on the
  accumulated output, output and disturbance as states, both poles at 1 - h: with w the
  observer's output residual,

      w(k) = (1 - β1) w(k-1) + ν(k),    d̂(k) = d̂(k-1) + β2 w(k),    β1 = 2h - h², β2 = h²

  (Eq. 20 again for β1 = 1, β2 = h): the same bandwidth, but noise reaches d̂ through a second
  integration;
* `limit` bounds |d̂| (anti-windup while the command saturates or the drone sits on the ground);
* two masks (A8, A16): `learn` selects the drones whose d̂ and w learn (the law's dead zone on the
  tracking error and its saturation freeze); `advance` selects those whose lagged-input state u_lag
  steps. u_lag is a model of the drone's velocity response, not a learned quantity, so it advances
  on every sample with history: frozen with d̂, it is stale when the drone re-enters the gate (at
  the start of a flight still 0 while the drone approaches at metres per second) and the first
  innovations read that whole velocity as a disturbance.

A channel whose gain h is 0 does not observe at all (d̂ stays 0, w is not kept).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.control.law import BoolArray, FloatArray


@dataclass(frozen=True)
class ObserverGains:
    """Per-step observer gains of the position and velocity rows, |d̂| bound and input lag (s)."""

    h_p: float = 0.02
    h_q: float = 0.0
    limit: float = 5.0
    lag_s: float = 0.0


class ExtendedStateObserver:
    """The flying observer for m drones: d̂ (m, 6) from the lagged one-step prediction's innovation."""

    def __init__(self, gains: ObserverGains, m: int, dt: float) -> None:
        self.gains = gains
        self.m = m
        self.dt = dt
        self._alpha = 1.0 if gains.lag_s <= 0 else dt / (gains.lag_s + dt)
        H = np.array([gains.h_p] * 3 + [gains.h_q] * 3)
        self.H = H
        # Gains at full (m, 6) shape (a (6,) operand broadcast down m rows costs several times a
        # same-shape one; the values are the same). Channels with h = 0 are masked out.
        full = (m, 6)
        self._omb1_full = np.ascontiguousarray(np.broadcast_to(1.0 - (2.0 * H - H * H), full))
        self.one_minus_beta1 = self._omb1_full
        """1 - β1 per channel: ν(k) = w(k) - (1 - β1) w(k-1) where w moved (the observer's one-step
        error Δd, which Theorem 1's λ_s must exceed; sitl/ablation.py measures it)."""
        self._beta2_full = np.ascontiguousarray(np.broadcast_to(H * H, full))
        self._off_full = np.ascontiguousarray(np.broadcast_to(H == 0.0, full))
        self._any_off = bool((H == 0.0).any())
        self.enabled = bool((H != 0.0).any())
        self.reset()

    def reset(self) -> None:
        self.d_hat = np.zeros((self.m, 6))
        self.u_lag = np.zeros((self.m, 6))
        self.w = np.zeros((self.m, 6))

    def lagged_input(self, u_prev: FloatArray, advance: BoolArray | None) -> FloatArray:
        """Step u_lag towards u(k-1) where `advance` is true (None: every drone); the input the
        prediction uses."""
        if self._alpha < 1.0:
            # u_lag + α (u - u_lag)
            new = u_prev - self.u_lag
            new *= self._alpha
            new += self.u_lag
            if advance is None:
                self.u_lag = new
            else:
                np.copyto(self.u_lag, new, where=advance)
            return self.u_lag
        return u_prev

    def update(self, y_norm: FloatArray, u_prev: FloatArray, phi_prev: FloatArray, learn: BoolArray | None,
               advance: BoolArray | None) -> FloatArray:
        """Correct d̂ with the innovation of the prediction made at k-1, where `learn` is true.

        Masks are (m, 6), every column of a row alike, or None for every drone. d̂ is a fresh array
        each call (the law hands it out in its diagnostics); u_lag and w are updated in place.
        """
        if not self.enabled:
            return self.d_hat
        u = self.lagged_input(u_prev, advance)
        # ν = y - (Φ̂ u + d̂)
        nu = phi_prev * u
        nu += self.d_hat
        np.subtract(y_norm, nu, out=nu)
        # w = (1 - β1) w + ν;  d̂ = clip(d̂ + β2 w)
        w = self._omb1_full * self.w
        w += nu
        d_new = self._beta2_full * w
        d_new += self.d_hat
        lim = self.gains.limit
        np.maximum(d_new, -lim, out=d_new)
        np.minimum(d_new, lim, out=d_new)
        keep = None if learn is None else ~learn
        if self._any_off:
            keep = self._off_full if keep is None else keep | self._off_full
        if keep is None:
            self.w = w
        else:
            np.copyto(self.w, w, where=~keep)
            np.copyto(d_new, self.d_hat, where=keep)
        self.d_hat = d_new
        return self.d_hat

    def clamped(self) -> FloatArray:
        """Per drone, 1.0 where a channel of d̂ sits at ±limit."""
        out: FloatArray = (np.abs(self.d_hat) >= self.gains.limit).any(axis=1).astype(float)
        return out

    def snapshot(self) -> dict[str, FloatArray]:
        return {"d_hat": self.d_hat.copy(), "u_lag": self.u_lag.copy(), "w": self.w.copy()}

    def restore(self, snap: dict[str, FloatArray]) -> None:
        self.d_hat = np.array(snap["d_hat"], float)
        self.u_lag = np.array(snap["u_lag"], float)
        self.w = np.array(snap["w"], float)
