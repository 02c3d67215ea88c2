"""Extended state observer for the lumped disturbance d̃ of the data model (paper Eq. 20).

    ŷ(k)   = (Φ̂(k-1) + δ_o) u(k-1) + d̂(k-1)
    d̂(k)   = d̂(k-1) + H (y(k) - ŷ(k))

Arrays are (m, 6) and, like the estimator, in units normalised by the nominal Jacobian Φ0
(so d̂ reads directly as "velocity the drone did not get", m/s, in every channel).

The paper predicts with (Φ̂ + δ) u. With that predictor d̂ converges to -δ·u and cancels the
δ the paper added on purpose; `include_delta=False` (the default, measured in
docs/controller.md) predicts with Φ̂ u, and the observer then acts as integral action on the
model mismatch, which is what rejects a steady wind that the inner loop does not.
`limit` bounds |d̂| (anti-windup while the command saturates or the drone sits on the ground).

`lag_mask` (beyond the paper; DDSMC's `eso_lag_ungated`): u_lag is a model of the drone's
velocity response, not a learned quantity, so it can advance on samples where the dead zone
(learning gate, saturation freeze) stops d̂ and w from learning. Frozen with them (the default),
u_lag is stale when the drone re-enters the gate — at the start of a flight still 0 while the
drone approaches at metres per second — and the first innovations read that whole velocity as a
disturbance (d̂ of 2-4 m/s in the last metre of the approach, measured in docs/controller.md).

`lag_s` (beyond the paper): the prediction uses the input passed through a first-order lag of
that time constant, u_lag, instead of u(k-1). The drone's velocity loop follows a setpoint
only after τ + latency (about 13 samples at 50 Hz); read through the one-step model, that lag
looks like a disturbance during every transient, and an integrating observer winds up on it
(measured: a 5x longer settling). With the lag in the predictor, d̂ learns only what the lag
does not explain: wind, drag and gain errors. The lag needs no model accuracy to help: at 2x
the true value it still removes most of the transient innovation (docs/controller.md).

`order` (beyond the paper): 1 is Eq. 20, a first-order filter of the innovation ν = y - ŷ. The
position row's y is a position *difference* over one sample, so 1 cm of sensor noise reads as
~0.7 m/s of innovation, and a first-order observer passes h/Ts of it (flat, up to Nyquist) into
d̂ and so into the setpoint. `order = 2` is the standard linear ESO on the accumulated output
(output and disturbance as states, both poles at 1 - h): with w the observer's output residual,

    w(k) = (1 - β1) w(k-1) + ν(k),    d̂(k) = d̂(k-1) + β2 w(k),    β1 = 2h - h², β2 = h²,

which is Eq. 20 again for β1 = 1, β2 = h. The same bandwidth, but sensor noise reaches d̂
through a second integration (roll-off instead of a flat h/Ts), so the observer can be fast
without injecting noise. Measured in docs/controller.md (ablation "first-order ESO").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ObserverGains:
    h_p: float = 0.02
    h_q: float = 0.0
    include_delta: bool = False
    limit: float = 5.0
    enabled: bool = True
    lag_s: float = 0.0
    order: int = 1


class ExtendedStateObserver:
    """Eq. 20 for m drones: d̂ (m, 6) from the one-step prediction's innovation."""

    def __init__(self, gains: ObserverGains, m: int, delta: FloatArray, dt: float) -> None:
        self.gains = gains
        self.m = m
        self._alpha = 1.0 if gains.lag_s <= 0 else dt / (gains.lag_s + dt)
        if gains.order not in (1, 2):
            raise ValueError("observer order must be 1 or 2")
        self.H = np.array([gains.h_p] * 3 + [gains.h_q] * 3)
        # Order 2: both poles at 1 - h (see the module docstring).
        self.beta1 = 2.0 * self.H - self.H * self.H
        self.beta2 = self.H * self.H
        self.delta = delta if gains.include_delta else np.zeros(6)
        # update_fast's constants at full (m, 6) shape (the same values as the (6,) rows above).
        full = (m, 6)
        self._delta_full = np.ascontiguousarray(np.broadcast_to(self.delta, full))
        self._omb1_full = np.ascontiguousarray(np.broadcast_to(1.0 - self.beta1, full))
        self._beta2_full = np.ascontiguousarray(np.broadcast_to(self.beta2, full))
        self._h_full = np.ascontiguousarray(np.broadcast_to(self.H, full))
        self.reset()

    def reset(self) -> None:
        self.d_hat = np.zeros((self.m, 6))
        self.u_lag = np.zeros((self.m, 6))
        self.w = np.zeros((self.m, 6))

    def update(self, y_norm: FloatArray, u_prev: FloatArray, phi_prev: FloatArray, mask: FloatArray,
               lag_mask: FloatArray | None = None) -> FloatArray:
        """Correct d̂ with the innovation of the one-step prediction made at k-1 (where mask is true).

        `lag_mask` (default: `mask`) selects the drones whose lagged-input state advances."""
        if not self.gains.enabled:
            return self.d_hat
        if self._alpha < 1.0:
            lm = mask if lag_mask is None else lag_mask
            self.u_lag = np.where(lm, self.u_lag + self._alpha * (u_prev - self.u_lag), self.u_lag)
            u_prev = self.u_lag
        y_pred = (phi_prev + self.delta) * u_prev + self.d_hat
        lim = self.gains.limit
        if self.gains.order == 2:
            w = (1.0 - self.beta1) * self.w + (y_norm - y_pred)
            d_new = np.minimum(np.maximum(self.d_hat + self.beta2 * w, -lim), lim)
            self.w = np.where(mask, w, self.w)
        else:
            d_new = np.minimum(np.maximum(self.d_hat + self.H * (y_norm - y_pred), -lim), lim)
        self.d_hat = np.where(mask, d_new, self.d_hat)
        return self.d_hat

    def update_fast(self, y_norm: FloatArray, u_prev: FloatArray, phi_prev: FloatArray,
                    mask: FloatArray | None, lag_all: bool = False) -> FloatArray:
        """`update` with mask (m, 6) at full width, or None for every drone: the same numbers.

        `lag_all`: u_lag advances for every drone whatever `mask` says (`update`'s `lag_mask`
        with every drone selected).

        The expressions of `update`, operand for operand (commuted only), into `out=` temporaries;
        states that only this object holds (u_lag, w) are updated in place; d̂ is a fresh array
        each call, because the law hands it out in its diagnostics.
        """
        if not self.gains.enabled:
            return self.d_hat
        if self._alpha < 1.0:
            new = u_prev - self.u_lag
            new *= self._alpha
            new += self.u_lag
            if mask is None or lag_all:
                self.u_lag = new
            else:
                np.copyto(self.u_lag, new, where=mask)
            u_prev = self.u_lag
        # y_pred = (phi_prev + delta) * u_prev + d_hat
        y_pred = phi_prev + self._delta_full
        y_pred *= u_prev
        y_pred += self.d_hat
        lim = self.gains.limit
        if self.gains.order == 2:
            # w = (1 - β1) w + (y - y_pred);  d_new = clip(d̂ + β2 w)
            w = self._omb1_full * self.w
            np.subtract(y_norm, y_pred, out=y_pred)
            w += y_pred
            d_new = self._beta2_full * w
            d_new += self.d_hat
            if mask is None:
                self.w = w
            else:
                np.copyto(self.w, w, where=mask)
        else:
            np.subtract(y_norm, y_pred, out=y_pred)
            y_pred *= self._h_full
            d_new = y_pred
            d_new += self.d_hat
        np.maximum(d_new, -lim, out=d_new)
        np.minimum(d_new, lim, out=d_new)
        if mask is not None:
            np.copyto(d_new, self.d_hat, where=~mask)
        self.d_hat = d_new
        return self.d_hat

    def snapshot(self) -> dict[str, FloatArray]:
        return {"d_hat": self.d_hat.copy(), "u_lag": self.u_lag.copy(), "w": self.w.copy()}

    def restore(self, snap: dict[str, FloatArray]) -> None:
        self.d_hat = snap["d_hat"].copy()
        self.u_lag = snap["u_lag"].copy()
        self.w = snap["w"].copy() if "w" in snap else np.zeros_like(self.d_hat)
