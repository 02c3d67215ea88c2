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
        if g.eso_order not in (1, 2):
            raise ValueError("observer order must be 1 or 2")
        self._eso2 = g.eso_order == 2
        self._beta1 = [2.0 * h - h * h for h in self._H]  # order 2: both poles at 1 - h (observer.py)
        self._beta2 = [h * h for h in self._H]
        self._delta_o = g.delta if g.eso_include_delta else 0.0
        self._K1 = [g.k1p * dt] * 3 + [g.k1q] * 3
        self._K2 = [g.k2p * dt] * 3 + [g.k2q] * 3
        self._use_k2 = any(self._K2)
        self._lam_s = [g.lambda_sp * dt] * 3 + [g.lambda_sq] * 3
        self._B1 = [g.b1p * dt] * 3 + [g.b1q] * 3
        self._B2 = [g.b2p * dt] * 3 + [g.b2q] * 3
        self._use_b1 = any(self._B1)
        self._use_b2 = any(self._B2)
        # Everything step() reads per sample, hoisted out of the frozen gains (attribute lookups
        # on a dataclass are a measurable share of a 20 µs step).
        self._k1p, self._k1q = g.k1p * dt, g.k1q
        self._k2p, self._k2q, self._gamma1 = g.k2p * dt, g.k2q, g.gamma1
        self._lam = g.lam
        self._gate_m = g.learn_gate_m
        self._freeze_sat = g.eso_freeze_saturated
        self._gate_est = g.gate_estimator
        self._lag_ungated = g.eso_lag_ungated
        self._adapt = g.adapt
        self._eso = g.eso
        self._eso_limit = g.eso_limit
        self._s_limit = g.s_limit
        self._delta = g.delta
        self._delta_eq = g.delta_in_equivalent
        self._switching = g.switching
        self._model_command = g.model_input == "command"
        self._adapt_rows = tuple(c for c in range(6) if self._rows[c])
        self._vmax = self.limits.max_speed_mps
        self._vmax_z = self.limits.max_vertical_speed_mps
        self.reset()

    # -- lifecycle ----------------------------------------------------------------------------
    def reset(self) -> None:
        z6 = [0.0] * 6
        self.phi = [1.0] * 6
        self._y_f, self._u_f, self._u_lag = z6[:], z6[:], z6[:]
        self.d_hat, self._u_lag_o, self._w = z6[:], z6[:], z6[:]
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
        """(command, valid, saturated, diagnostics) for one drone; inputs are 3-sequences and l̄.

        Written channel by channel (the six channels unrolled, each row's gains hoisted into
        locals in __init__): at one drone the cost is CPython's per-operation overhead, and list
        comprehensions over range(6) with indexing cost about twice as much as the same
        arithmetic spelled out. The operations and their order are those of ddsmc.py.
        """
        dt = self.dt
        px, py, pz = xi_p
        qx, qy, qz = xi_q
        ex, ey, ez = eps
        dx, dy, dz = xi_d
        isfinite = math.isfinite
        # Row-wise finiteness (a sum propagates NaN and ±inf), as _finite does.
        ok = (isfinite(px + py + pz) and isfinite(qx + qy + qz) and isfinite(ex + ey + ez) and isfinite(deg)
              and isfinite(dx + dy + dz) and deg > 0)
        if not ok:
            px = py = pz = qx = qy = qz = ex = ey = ez = dx = dy = dz = 0.0
            deg = 1.0
        f0 = dt * deg  # Φ0 of the position row; the velocity row's is l̄ itself
        xi = [px, py, pz, qx, qy, qz]
        lam_l = self._lam / deg
        ef0, ef1, ef2 = self._eps_f
        have_prev = self._have_prev
        if have_prev:
            a = self._lam_alpha
            eps_f = [ef0 + a * (ex - ef0), ef1 + a * (ey - ef1), ef2 + a * (ez - ef2)]
        else:
            eps_f = [ex, ey, ez]
        motion = [px + dx, py + dy, pz + dz, qx + lam_l * ef0, qy + lam_l * ef1, qz + lam_l * ef2]
        if have_prev and ok and deg == self._prev_deg:
            pm, pe = self._prev_motion, self._prev_eps
            y_n = [((motion[0] - pm[0]) + dt * pe[0]) / f0, ((motion[1] - pm[1]) + dt * pe[1]) / f0,
                   ((motion[2] - pm[2]) + dt * pe[2]) / f0, (motion[3] - pm[3]) / deg,
                   (motion[4] - pm[4]) / deg, (motion[5] - pm[5]) / deg]
            gate_m = self._gate_m
            eso_mask = gate_m is None or px * px + py * py + pz * pz < (gate_m * deg) ** 2
            if self._freeze_sat and self._sat_prev:
                eso_mask = False
            if self._adapt and (eso_mask or not self._gate_est):
                self._estimate(y_n, xi, f0, deg)
            if eso_mask and self._eso:
                self._observe(y_n)
            elif self._lag_ungated and self._eso:
                self._advance_lag()  # gated: d̂ and w hold, the lagged-input model still advances (A16)
        phi, d_hat = self.phi, self.d_hat
        f0q = deg

        # Reaching term K1 e + K2 sig(e)^γ1 with e = -ξ.
        k1p, k1q = self._k1p, self._k1q
        if self._use_k2:
            k2p, k2q, g1 = self._k2p, self._k2q, self._gamma1
            reaching = [k1p * -px + k2p * _sig(-px, g1), k1p * -py + k2p * _sig(-py, g1),
                        k1p * -pz + k2p * _sig(-pz, g1), k1q * -qx + k2q * _sig(-qx, g1),
                        k1q * -qy + k2q * _sig(-qy, g1), k1q * -qz + k2q * _sig(-qz, g1)]
        else:
            reaching = [k1p * -px, k1p * -py, k1p * -pz, k1q * -qx, k1q * -qy, k1q * -qz]
        if not self._active:
            self._e0 = [-px, -py, -pz, -qx, -qy, -qz]
            self._active = True
        e0, acc, lim = self._e0, self._acc, self._s_limit
        s = [min(max(-px - e0[0] + acc[0], -lim), lim), min(max(-py - e0[1] + acc[1], -lim), lim),
             min(max(-pz - e0[2] + acc[2], -lim), lim), min(max(-qx - e0[3] + acc[3], -lim), lim),
             min(max(-qy - e0[4] + acc[4], -lim), lim), min(max(-qz - e0[5] + acc[5], -lim), lim)]
        dyd = [dt * ex, dt * ey, dt * ez, lam_l * (eps_f[0] - ef0), lam_l * (eps_f[1] - ef1),
               lam_l * (eps_f[2] - ef2)]
        p0, p1, p2, p3, p4, p5 = phi
        delta = self._delta
        if self._delta_eq:
            dens = (f0 * (p0 + delta), f0 * (p1 + delta), f0 * (p2 + delta),
                    f0q * (p3 + delta), f0q * (p4 + delta), f0q * (p5 + delta))
        else:
            dens = (f0 * p0, f0 * p1, f0 * p2, f0q * p3, f0q * p4, f0q * p5)
        u_eq = [(dyd[0] + reaching[0]) / dens[0] - d_hat[0] / p0, (dyd[1] + reaching[1]) / dens[1] - d_hat[1] / p1,
                (dyd[2] + reaching[2]) / dens[2] - d_hat[2] / p2, (dyd[3] + reaching[3]) / dens[3] - d_hat[3] / p3,
                (dyd[4] + reaching[4]) / dens[4] - d_hat[4] / p4, (dyd[5] + reaching[5]) / dens[5] - d_hat[5] / p5]
        if self._switching:
            u_sw = self._switch(s, phi, f0, f0q)
            u = [u_eq[0] + u_sw[0], u_eq[1] + u_sw[1], u_eq[2] + u_sw[2],
                 u_eq[3] + u_sw[3], u_eq[4] + u_sw[4], u_eq[5] + u_sw[5]]
        else:
            u_sw = [0.0] * 6
            u = [u_eq[0] + 0.0, u_eq[1] + 0.0, u_eq[2] + 0.0, u_eq[3] + 0.0, u_eq[4] + 0.0, u_eq[5] + 0.0]
        vx, vy, vz = u[0] + u[3], u[1] + u[4], u[2] + u[5]
        h = math.sqrt(vx * vx + vy * vy)
        scale = min(1.0, self._vmax / max(h, 1e-12))
        vmax_z = self._vmax_z
        command = [vx * scale, vy * scale, min(max(vz, -vmax_z), vmax_z)]
        saturated = scale < 1.0 or abs(vz) > vmax_z
        ok = ok and isfinite(command[0] + command[1] + command[2])
        if ok:
            if not saturated:
                self._acc = [acc[0] + reaching[0], acc[1] + reaching[1], acc[2] + reaching[2],
                             acc[3] + reaching[3], acc[4] + reaching[4], acc[5] + reaching[5]]
            self._prev_motion = motion
            self._prev_eps = [ex, ey, ez]
            self._eps_f = eps_f
            self._prev_deg = deg
            self._u_prev2 = self._u_prev
            self._u_prev = [*command, u[3], u[4], u[5]] if self._model_command else u
            self._xi_prev = xi
            self._phi_prev = phi
        else:
            command = [0.0, 0.0, 0.0]
        self._sat_prev = saturated
        self._have_prev = ok
        return command, ok, saturated, {"xi": xi, "phi": phi[:], "d_hat": d_hat[:], "s": s, "u_sw": u_sw,
                                        "u_eq": u_eq}

    def _switch(self, s: Vec, phi: Vec, f0: float, f0q: float) -> Vec:
        """Eq. 24 before the sum: (λ_s sat(s/φ_b) + B1 s + B2 sig(s)^γ2) / (Φ0 (Φ̂ + δ))."""
        g = self.gains
        out = [0.0] * 6
        delta, b = g.delta, g.boundary
        for c in range(6):
            sw = self._lam_s[c] * min(max(s[c] / b, -1.0), 1.0)
            if self._use_b1:
                sw = sw + self._B1[c] * s[c]
            if self._use_b2:
                sw = sw + self._B2[c] * _sig(s[c], g.gamma2)
            out[c] = sw / ((f0 if c < 3 else f0q) * (phi[c] + delta))
        return out

    def _estimate(self, y: Vec, xi: Vec, f0: float, f0q: float) -> None:
        """Eq. 17 (or the standard MFAC law) for this sample; the caller checked the mask."""
        g = self.gains
        phi = self.phi
        if self.mfac:
            phi0 = (f0, f0, f0, f0q, f0q, f0q)
            du = [self._u_prev[c] - self._u_prev2[c] for c in range(6)]
            dxi = [(xi[c] - self._xi_prev[c]) / phi0[c] for c in range(6)]
            norm2 = sum(d * d for d in du)
            new = [phi[c] + g.eta * du[c] * (dxi[c] - phi[c] * du[c]) / (g.mu + norm2) for c in range(6)]
            self.phi = [1.0 if (abs(p) <= g.reset_threshold or p <= 0.0) else p for p in new]
            return
        u = self._u_prev
        if self._beta < 1.0:
            b, ul = self._beta, self._u_lag
            u = self._u_lag = [ul[c] + b * (u[c] - ul[c]) for c in range(6)]
        if self._alpha_f < 1.0:
            a, yf, uf = self._alpha_f, self._y_f, self._u_f
            y = self._y_f = [yf[c] + a * (y[c] - yf[c]) for c in range(6)]
            u = self._u_f = [uf[c] + a * (u[c] - uf[c]) for c in range(6)]
        out = phi[:]
        eta, mu, dz, rt, bounds = g.eta, g.mu, self._dead_zone, g.reset_threshold, self._bounds
        for c in self._adapt_rows:
            uc = u[c]
            step = eta * (y[c] - phi[c] * uc) * uc / (mu + uc * uc)
            if dz > 0 and not abs(uc) > dz:
                step = 0.0
            p = phi[c] + step
            if abs(p) <= rt:
                p = 1.0
            if bounds is not None:
                p = min(max(p, bounds[0]), bounds[1])
            out[c] = p
        self.phi = out

    def _advance_lag(self) -> Vec:
        """One step of the observer's first-order input lag; the input the prediction uses."""
        u = self._u_prev
        if self._alpha_o < 1.0:
            a, ul = self._alpha_o, self._u_lag_o
            u = self._u_lag_o = [ul[c] + a * (u[c] - ul[c]) for c in range(6)]
        return u

    def _observe(self, y: Vec) -> None:
        """Eq. 20 (order 1) or the output-level ESO (order 2); the caller checked the mask."""
        u = self._advance_lag()
        lim, d, pp, do = self._eso_limit, self.d_hat, self._phi_prev, self._delta_o
        nu = [y[c] - ((pp[c] + do) * u[c] + d[c]) for c in range(6)]
        if self._eso2:
            b1, b2, w = self._beta1, self._beta2, self._w
            w = self._w = [(1.0 - b1[c]) * w[c] + nu[c] for c in range(6)]
            self.d_hat = [min(max(d[c] + b2[c] * w[c], -lim), lim) for c in range(6)]
            return
        H = self._H
        self.d_hat = [min(max(d[c] + H[c] * nu[c], -lim), lim) for c in range(6)]

    # -- state for replay ----------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        return {k: (v[:] if isinstance(v, list) else v) for k, v in vars(self).items()
                if k in _STATE}

    def restore(self, snap: dict[str, Any]) -> None:
        for k in _STATE:
            v = snap[k]
            setattr(self, k, list(v) if isinstance(v, list | tuple | np.ndarray) else v)


_STATE = ("phi", "_y_f", "_u_f", "_u_lag", "d_hat", "_u_lag_o", "_w", "_acc", "_e0", "_active", "_have_prev",
          "_prev_motion", "_prev_eps", "_eps_f", "_prev_deg", "_u_prev", "_u_prev2", "_xi_prev", "_phi_prev",
          "_sat_prev")
