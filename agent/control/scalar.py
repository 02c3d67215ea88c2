"""The per-drone DDSMC in plain floats: the same law as agent/control/ddsmc.py for one drone.

Why a second implementation: the vectorised law costs ~90 NumPy calls per step whatever m is,
and for m = 1 (what an agent runs) each call's fixed overhead (≈ 0.5–1 µs) is the whole cost.
Here every channel is a few float operations. The two are kept equal by
`tests/control/test_scalar.py`, which drives both with random inputs for every gain option the
law has (PJM and standard MFAC estimators, gates, lags, switching, the paper's literal forms) and
requires the same commands, diagnostics and state to 1e-9 — so any change to the law must be made
in both or that test fails. Equation references are in ddsmc.py; this file mirrors it line by line.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from agent.control.ddsmc import DDSMCGains
from agent.control.law import CommandLimits

Vec = list[float]


def _sig(x: float, gamma: float) -> float:
    """sign(x)·|x|^γ."""
    return 0.0 if x == 0.0 else math.copysign(abs(x) ** gamma, x)


def _finite(values: Sequence[float]) -> bool:
    """All finite. One sum instead of a loop: NaN and ±inf propagate through it; a sum that
    overflows (|values| near 1e308) also reads as not finite, which errs on the safe side."""
    return math.isfinite(math.fsum(values)) if len(values) != 3 else math.isfinite(values[0] + values[1] + values[2])


class ScalarDDSMC:
    """One drone's DDSMC (or its standard-MFAC variant) with the DDSMC class's lifecycle."""

    def __init__(self, gains: DDSMCGains, dt: float, limits: CommandLimits | None = None) -> None:
        g = self.gains = gains
        self.dt = dt
        self.limits = limits or CommandLimits()
        self.mfac = g.estimator == "mfac"
        if g.estimator not in ("pjm", "mfac"):
            raise ValueError(f"unknown estimator {g.estimator!r}")
        # Estimator options as DDSMC builds them (the MFAC law ignores bounds, dead zone, filters).
        self._bounds = None if self.mfac else g.phi_bounds
        self._dead_zone = 0.0 if self.mfac else g.dead_zone
        f = 0.0 if self.mfac else g.filter_time_s
        lag = 0.0 if self.mfac else g.eso_lag_s
        self._alpha_f = 1.0 if f <= 0 else dt / (f + dt)
        self._beta = 1.0 if lag <= 0 else dt / (lag + dt)
        self._rows = [True] * 3 + [True if self.mfac else g.adapt_velocity_row] * 3
        self._alpha_o = 1.0 if g.eso_lag_s <= 0 else dt / (g.eso_lag_s + dt)
        self._lam_alpha = 1.0 if g.lam_filter_s <= 0 else dt / (g.lam_filter_s + dt)
        self._H = [g.h_p] * 3 + [g.h_q] * 3
        self._delta_o = g.delta if g.eso_include_delta else 0.0
        self._K1 = [g.k1p * dt] * 3 + [g.k1q] * 3
        self._K2 = [g.k2p * dt] * 3 + [g.k2q] * 3
        self._use_k2 = any(self._K2)
        self._lam_s = [g.lambda_sp * dt] * 3 + [g.lambda_sq] * 3
        self._B1 = [g.b1p * dt] * 3 + [g.b1q] * 3
        self._B2 = [g.b2p * dt] * 3 + [g.b2q] * 3
        self._use_b1 = any(self._B1)
        self._use_b2 = any(self._B2)
        self.reset()

    # -- lifecycle ----------------------------------------------------------------------------
    def reset(self) -> None:
        z6 = [0.0] * 6
        self.phi = [1.0] * 6
        self._y_f, self._u_f, self._u_lag = z6[:], z6[:], z6[:]
        self.d_hat, self._u_lag_o = z6[:], z6[:]
        self._acc, self._e0 = z6[:], z6[:]
        self._active = False
        self.reset_history()

    def reset_history(self) -> None:
        self._have_prev = False
        self._prev_motion = [0.0] * 6
        self._prev_eps = [0.0] * 3
        self._eps_f = [0.0] * 3
        self._prev_deg = 0.0
        self._u_prev = [0.0] * 6
        self._u_prev2 = [0.0] * 6
        self._xi_prev = [0.0] * 6
        self._phi_prev = [1.0] * 6
        self._sat_prev = False

    # -- one sample -----------------------------------------------------------------------------
    def step(self, xi_p: Vec, xi_q: Vec, eps: Vec, deg: float, xi_d: Vec
             ) -> tuple[Vec, bool, bool, dict[str, Vec]]:
        """(command, valid, saturated, diagnostics) for one drone; inputs are 3-sequences and l̄."""
        g, dt = self.gains, self.dt
        ok = _finite(xi_p) and _finite(xi_q) and _finite(eps) and math.isfinite(deg) and _finite(xi_d) and deg > 0
        if not ok:
            xi_p = xi_q = eps = xi_d = [0.0, 0.0, 0.0]
            deg = 1.0
        phi0 = [dt * deg] * 3 + [deg] * 3
        xi = [*xi_p, *xi_q]
        lam_l = g.lam / deg
        ef_old = self._eps_f
        a = self._lam_alpha
        eps_f = [ef_old[c] + a * (eps[c] - ef_old[c]) for c in range(3)] if self._have_prev else list(eps)
        motion = [xi_p[c] + xi_d[c] for c in range(3)] + [xi_q[c] + lam_l * ef_old[c] for c in range(3)]
        hist = self._have_prev and ok and deg == self._prev_deg
        pm, pe = self._prev_motion, self._prev_eps
        y_n = [((motion[c] - pm[c]) + dt * pe[c]) / phi0[c] if c < 3 else (motion[c] - pm[c]) / phi0[c]
               for c in range(6)]
        if g.learn_gate_m is not None:
            gate = xi_p[0] * xi_p[0] + xi_p[1] * xi_p[1] + xi_p[2] * xi_p[2] < (g.learn_gate_m * deg) ** 2
            eso_mask = hist and gate
        else:
            eso_mask = hist
        if g.eso_freeze_saturated:
            eso_mask = eso_mask and not self._sat_prev
        est_mask = eso_mask if g.gate_estimator else hist
        if hist:
            self._estimate(y_n, xi, phi0, est_mask)
            self._observe(y_n, eso_mask)
        phi, d_hat = self.phi, self.d_hat

        e = [-x for x in xi]
        K1, K2 = self._K1, self._K2
        if self._use_k2:
            reaching = [K1[c] * e[c] + K2[c] * _sig(e[c], g.gamma1) for c in range(6)]
        else:
            reaching = [K1[c] * e[c] for c in range(6)]
        if not self._active:
            self._e0 = e[:]
            self._active = True
        lim = g.s_limit
        s = [min(max(e[c] - self._e0[c] + self._acc[c], -lim), lim) for c in range(6)]
        dyd = [dt * eps[c] for c in range(3)] + [lam_l * (eps_f[c] - ef_old[c]) for c in range(3)]
        delta = g.delta
        u_eq = [0.0] * 6
        u_sw = [0.0] * 6
        for c in range(6):
            denom = phi0[c] * (phi[c] + delta) if g.delta_in_equivalent else phi0[c] * phi[c]
            u_eq[c] = (dyd[c] + reaching[c]) / denom - d_hat[c] / phi[c]
            if g.switching:
                sw = self._lam_s[c] * min(max(s[c] / g.boundary, -1.0), 1.0)
                if self._use_b1:
                    sw = sw + self._B1[c] * s[c]
                if self._use_b2:
                    sw = sw + self._B2[c] * _sig(s[c], g.gamma2)
                u_sw[c] = sw / (phi0[c] * (phi[c] + delta))
        u = [u_eq[c] + u_sw[c] for c in range(6)]
        vx, vy, vz = u[0] + u[3], u[1] + u[4], u[2] + u[5]
        h = math.sqrt(vx * vx + vy * vy)
        scale = min(1.0, self.limits.max_speed_mps / max(h, 1e-12))
        vmax_z = self.limits.max_vertical_speed_mps
        command = [vx * scale, vy * scale, min(max(vz, -vmax_z), vmax_z)]
        saturated = scale < 1.0 or abs(vz) > vmax_z
        ok = ok and _finite(command)
        u_model = [*command, *u[3:]] if g.model_input == "command" else u
        if ok:
            acc = self._acc
            self._acc = acc[:] if saturated else [acc[c] + reaching[c] for c in range(6)]
            self._prev_motion = motion
            self._prev_eps = list(eps)
            self._eps_f = eps_f
            self._prev_deg = deg
            self._u_prev2 = self._u_prev
            self._u_prev = u_model
            self._xi_prev = xi
            self._phi_prev = phi[:]
        else:
            command = [0.0, 0.0, 0.0]
        self._sat_prev = saturated
        self._have_prev = ok
        return command, ok, saturated, {"xi": xi, "phi": phi[:], "d_hat": d_hat[:], "s": s, "u_sw": u_sw,
                                        "u_eq": u_eq}

    def _estimate(self, y: Vec, xi: Vec, phi0: Vec, mask: bool) -> None:
        g = self.gains
        if not g.adapt or not mask:
            return
        phi = self.phi
        if self.mfac:
            du = [self._u_prev[c] - self._u_prev2[c] for c in range(6)]
            dxi = [(xi[c] - self._xi_prev[c]) / phi0[c] for c in range(6)]
            norm2 = sum(d * d for d in du)
            new = [phi[c] + g.eta * du[c] * (dxi[c] - phi[c] * du[c]) / (g.mu + norm2) for c in range(6)]
            self.phi = [1.0 if (abs(p) <= g.reset_threshold or p <= 0.0) else p for p in new]
            return
        u = self._u_prev
        if self._beta < 1.0:
            self._u_lag = [self._u_lag[c] + self._beta * (u[c] - self._u_lag[c]) for c in range(6)]
            u = self._u_lag
        if self._alpha_f < 1.0:
            a = self._alpha_f
            self._y_f = [self._y_f[c] + a * (y[c] - self._y_f[c]) for c in range(6)]
            self._u_f = [self._u_f[c] + a * (u[c] - self._u_f[c]) for c in range(6)]
            y, u = self._y_f, self._u_f
        out = phi[:]
        for c in range(6):
            if not self._rows[c]:
                continue
            step = g.eta * (y[c] - phi[c] * u[c]) * u[c] / (g.mu + u[c] * u[c])
            if self._dead_zone > 0 and not abs(u[c]) > self._dead_zone:
                step = 0.0
            p = phi[c] + step
            if abs(p) <= g.reset_threshold:
                p = 1.0
            if self._bounds is not None:
                p = min(max(p, self._bounds[0]), self._bounds[1])
            out[c] = p
        self.phi = out

    def _observe(self, y: Vec, mask: bool) -> None:
        g = self.gains
        if not g.eso or not mask:
            return
        u = self._u_prev
        if self._alpha_o < 1.0:
            self._u_lag_o = [self._u_lag_o[c] + self._alpha_o * (u[c] - self._u_lag_o[c]) for c in range(6)]
            u = self._u_lag_o
        lim = g.eso_limit
        d = self.d_hat
        self.d_hat = [min(max(d[c] + self._H[c] * (y[c] - ((self._phi_prev[c] + self._delta_o) * u[c] + d[c])),
                              -lim), lim) for c in range(6)]

    # -- state for replay ----------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        return {k: (v[:] if isinstance(v, list) else v) for k, v in vars(self).items()
                if k in _STATE}

    def restore(self, snap: dict[str, Any]) -> None:
        for k in _STATE:
            v = snap[k]
            setattr(self, k, list(v) if isinstance(v, list | tuple | np.ndarray) else v)


_STATE = ("phi", "_y_f", "_u_f", "_u_lag", "d_hat", "_u_lag_o", "_acc", "_e0", "_active", "_have_prev",
          "_prev_motion", "_prev_eps", "_eps_f", "_prev_deg", "_u_prev", "_u_prev2", "_xi_prev", "_phi_prev",
          "_sat_prev")
