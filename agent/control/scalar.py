"""The per-drone DDSMC in plain floats: the reference form of the law, and what an agent runs at 50 Hz.

Every equation of the paper that the law uses is here, next to the lines that compute it, in the
order they run; docs/controller.md gives the reading of each and the measurement behind it. The
batch simulator runs the same law vectorised over all drones (agent/control/ddsmc.py), and
tests/control/test_scalar.py holds the two equal to 1e-9 on random and edge-case inputs for every
gain variant of tests/control/law_variants.py: a change to the law is made in both or that test fails.

Why plain floats: the vectorised law costs ~90 NumPy calls per step whatever m is, and for m = 1
each call's fixed overhead (≈ 0.5-1 µs) is the whole cost. Here each of the six channels is a few
float operations, spelled out (a list comprehension over range(6) costs about twice as much).

Notation: channels [p_x, p_y, p_z, q_x, q_y, q_z]; Ts the sample period; l̄ = l_ii + b_i;
Φ0 = [Ts·l̄ (x3), l̄ (x3)] the nominal Jacobian; Φ̂ and d̂ are kept normalised by Φ0 (φ̃ = 1: the
drone moves as commanded; d̂ in m/s of velocity the drone did not get).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agent.control.ddsmc import DDSMCGains
from agent.control.law import CommandLimits

Vec = list[float]


def _sig(x: float, gamma: float) -> float:
    """sig(x)^γ = sign(x)·|x|^γ."""
    return 0.0 if x == 0.0 else math.copysign(abs(x) ** gamma, x)


class ScalarDDSMC:
    """One drone's DDSMC, with the vectorised law's lifecycle (reset, reset_history, snapshot, restore)."""

    def __init__(self, gains: DDSMCGains, dt: float, limits: CommandLimits | None = None) -> None:
        g = self.gains = gains
        self.dt = dt
        self.limits = limits or CommandLimits()
        # Everything step() reads per sample, hoisted out of the frozen gains (attribute lookups on
        # a dataclass are a measurable share of a 20 µs step). Position-row rates become per-step.
        self._k1p, self._k1q = g.k1p * dt, g.k1q
        self._k2p, self._k2q, self._gamma1 = g.k2p * dt, g.k2q, g.gamma1
        self._use_k2 = bool(g.k2p or g.k2q)
        self._lam_s = [g.lambda_sp * dt] * 3 + [g.lambda_sq] * 3
        self._B1 = [g.b1p * dt] * 3 + [g.b1q] * 3
        self._B2 = [g.b2p * dt] * 3 + [g.b2q] * 3
        self._use_b1 = any(self._B1)
        self._use_b2 = any(self._B2)
        self._switching = any(self._lam_s) or self._use_b1 or self._use_b2
        self._lam = g.lam
        self._lam_alpha = 1.0 if g.lam_filter_s <= 0 else dt / (g.lam_filter_s + dt)
        self._gate_m = g.learn_gate_m
        # estimator (Eq. 17): first-order lag β, low-pass α, position row only (A10)
        self._adapt = g.eta != 0.0
        self._alpha_f = 1.0 if g.filter_time_s <= 0 else dt / (g.filter_time_s + dt)
        self._beta = 1.0 if g.eso_lag_s <= 0 else dt / (g.eso_lag_s + dt)
        # observer (Eq. 20, second order): both poles at 1 - h; channels with h = 0 do not observe
        self._alpha_o = self._beta
        self._n_delay = max(0, round(g.model_delay_s / dt))
        H = [g.h_p] * 3 + [g.h_q] * 3
        self._omb1 = [1.0 - (2.0 * h - h * h) for h in H]
        self._beta2 = [h * h for h in H]
        self._observed = tuple(c for c in range(6) if H[c] != 0.0)
        self._vmax = self.limits.max_speed_mps
        self._vmax_z = self.limits.max_vertical_speed_mps
        self.reset()

    # -- lifecycle ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: Φ̂ = Φ̂(t1) = Φ0, d̂ = 0, s restarts, no history."""
        z6 = [0.0] * 6
        self.phi = [1.0] * 6
        self._y_f, self._u_f, self._u_lag = z6[:], z6[:], z6[:]
        self.d_hat, self._u_lag_o, self._w = z6[:], z6[:], z6[:]
        self._acc, self._e0 = z6[:], z6[:]
        self._active = False
        self.reset_history()

    def reset_history(self) -> None:
        """Forget the previous sample (a gap, a topology change): no increment may span it."""
        self._have_prev = False
        self._prev_motion = [0.0] * 6
        self._prev_eps = [0.0] * 3
        self._eps_f = [0.0] * 3
        self._prev_deg = 0.0
        self._u_prev = [0.0] * 6
        self._u_line: list[Vec] = [[0.0] * 6 for _ in range(self._n_delay)]
        self._phi_prev = [1.0] * 6
        self._sat_prev = False

    # -- one sample -----------------------------------------------------------------------------
    def step(self, xi_p: Vec, xi_q: Vec, eps: Vec, deg: float, xi_d: Vec
             ) -> tuple[Vec, bool, bool, dict[str, Vec | float]]:
        """(command, valid, saturated, diagnostics) for one drone; inputs are 3-sequences and l̄.

        ξ_p, ξ_q: the distributed formation errors (Eqs. 3-4); ε = Σ a_ij q_j + b_i q_0; ξ_d =
        l̄ d_i - Σ a_ij d_j, the offsets' share of ξ_p. Bad inputs (not finite, l̄ <= 0) give a zero
        command, valid = False, and the state unchanged but for the lost history.
        """
        dt = self.dt
        px, py, pz = xi_p
        qx, qy, qz = xi_q
        ex, ey, ez = eps
        dx, dy, dz = xi_d
        isfinite = math.isfinite
        # Row-wise finiteness (a sum propagates NaN and ±inf).
        ok = (isfinite(px + py + pz) and isfinite(qx + qy + qz) and isfinite(ex + ey + ez) and isfinite(deg)
              and isfinite(dx + dy + dz) and deg > 0)
        if not ok:
            px = py = pz = qx = qy = qz = ex = ey = ez = dx = dy = dz = 0.0
            deg = 1.0
        f0 = dt * deg  # Φ0 of the position row; the velocity row's is l̄ itself
        xi = [px, py, pz, qx, qy, qz]
        lam_l = self._lam / deg
        have_prev = self._have_prev
        # The λ term's ε, low-passed (its increment is the neighbours' acceleration, which raw is
        # velocity-sensor noise / Ts): ε_f(k) = ε_f(k-1) + α (ε(k) - ε_f(k-1)); restarted at ε
        # without history, ε_f(k-1) taken as ε too (no increment of the feed-forward spans a gap).
        if have_prev:
            ef0, ef1, ef2 = self._eps_f
            a = self._lam_alpha
            eps_f = [(ex - ef0) * a + ef0, (ey - ef1) * a + ef1, (ez - ef2) * a + ef2]
        else:
            ef0, ef1, ef2 = ex, ey, ez
            eps_f = [ex, ey, ez]
        # Eq. 5, Y without its accumulated position feed-forward ("motion"):
        #   position row ξ_p + ξ_d;  velocity row Y_q = ξ_q + (λ/l̄) ε_f(k-1).
        motion = [px + dx, py + dy, pz + dz, qx + lam_l * ef0, qy + lam_l * ef1, qz + lam_l * ef2]
        if have_prev and ok and deg == self._prev_deg:
            # Eq. 7's output increment, normalised by Φ0: y(k) = ΔY(k) with the position row's
            # feed-forward the neighbours' displacement over a step, Ts ε(k-1), so that
            # y_p ≈ Ts l̄ q_i / (Ts l̄) = q_i: the data model y = Φ u + d is true for a velocity input.
            pm, pe = self._prev_motion, self._prev_eps
            y_n = [((motion[0] - pm[0]) + dt * pe[0]) / f0, ((motion[1] - pm[1]) + dt * pe[1]) / f0,
                   ((motion[2] - pm[2]) + dt * pe[2]) / f0, (motion[3] - pm[3]) / deg,
                   (motion[4] - pm[4]) / deg, (motion[5] - pm[5]) / deg]
            # Dead zone on the tracking error (A8) and anti-windup: Φ̂ and d̂ learn only while
            # |ξ_p|/l̄ < learn_gate_m and the last command did not saturate.
            gate_m = self._gate_m
            learn = (gate_m is None or px * px + py * py + pz * pz < (gate_m * deg) ** 2) and not self._sat_prev
            if learn and self._adapt:
                self._estimate(y_n)
            if self._observed:
                self._observe(y_n, learn)
        phi, d_hat = self.phi, self.d_hat
        f0q = deg

        # Eq. 21's summand, K1 e + K2 sig(e)^γ1, with e = Y^d - Y = -ξ.
        k1p, k1q = self._k1p, self._k1q
        if self._use_k2:
            k2p, k2q, g1 = self._k2p, self._k2q, self._gamma1
            reaching = [k1p * -px + k2p * _sig(-px, g1), k1p * -py + k2p * _sig(-py, g1),
                        k1p * -pz + k2p * _sig(-pz, g1), k1q * -qx + k2q * _sig(-qx, g1),
                        k1q * -qy + k2q * _sig(-qy, g1), k1q * -qz + k2q * _sig(-qz, g1)]
        else:
            reaching = [k1p * -px, k1p * -py, k1p * -pz, k1q * -qx, k1q * -qy, k1q * -qz]
        # Eq. 21: s(k) = e(k) - e(k0) + Σ_{j<k} (K1 e(j) + K2 sig(e(j))^γ1), |s| <= s_limit; e(k0)
        # latched at the first sample (no reaching phase, A13).
        if not self._active:
            self._e0 = [-px, -py, -pz, -qx, -qy, -qz]
            self._active = True
        e0, acc, lim = self._e0, self._acc, self.gains.s_limit
        s = [min(max(-px - e0[0] + acc[0], -lim), lim), min(max(-py - e0[1] + acc[1], -lim), lim),
             min(max(-pz - e0[2] + acc[2], -lim), lim), min(max(-qx - e0[3] + acc[3], -lim), lim),
             min(max(-qy - e0[4] + acc[4], -lim), lim), min(max(-qz - e0[5] + acc[5], -lim), lim)]
        # Eq. 22 rewritten with Y^d(k) - Y(k) = e(k):
        #   u_eq = Φ̂^-1 [ΔY^d(k+1) + K1 e(k) + K2 sig(e(k))^γ1 - d̂(k)],
        #   ΔY^d(k+1) = [Ts ε(k), (λ/l̄)(ε_f(k) - ε_f(k-1))]; Φ̂ without δ (A5).
        dyd = [dt * ex, dt * ey, dt * ez, lam_l * (eps_f[0] - ef0), lam_l * (eps_f[1] - ef1),
               lam_l * (eps_f[2] - ef2)]
        p0, p1, p2, p3, p4, p5 = phi
        u_eq = [(dyd[0] + reaching[0]) / (f0 * p0) - d_hat[0] / p0,
                (dyd[1] + reaching[1]) / (f0 * p1) - d_hat[1] / p1,
                (dyd[2] + reaching[2]) / (f0 * p2) - d_hat[2] / p2,
                (dyd[3] + reaching[3]) / (f0q * p3) - d_hat[3] / p3,
                (dyd[4] + reaching[4]) / (f0q * p4) - d_hat[4] / p4,
                (dyd[5] + reaching[5]) / (f0q * p5) - d_hat[5] / p5]
        # Eq. 23-24: u = u_eq + u_sw.
        u_sw = self._switch(s, phi, f0, f0q) if self._switching else [0.0] * 6
        u = [u_eq[0] + u_sw[0], u_eq[1] + u_sw[1], u_eq[2] + u_sw[2],
             u_eq[3] + u_sw[3], u_eq[4] + u_sw[4], u_eq[5] + u_sw[5]]
        # 6-D u -> 3-D velocity setpoint (A4): v = u_p + u_q, then PX4-style limits (horizontal norm,
        # vertical speed).
        vx, vy, vz = u[0] + u[3], u[1] + u[4], u[2] + u[5]
        h = math.sqrt(vx * vx + vy * vy)
        scale = min(1.0, self._vmax / max(h, 1e-12))
        vmax_z = self._vmax_z
        command = [vx * scale, vy * scale, min(max(vz, -vmax_z), vmax_z)]
        saturated = scale < 1.0 or abs(vz) > vmax_z
        ok = ok and isfinite(command[0] + command[1] + command[2])
        if ok:
            if not saturated:  # Σ frozen while the command saturates (anti-windup)
                self._acc = [acc[0] + reaching[0], acc[1] + reaching[1], acc[2] + reaching[2],
                             acc[3] + reaching[3], acc[4] + reaching[4], acc[5] + reaching[5]]
            self._prev_motion = motion
            self._prev_eps = [ex, ey, ez]
            self._eps_f = eps_f
            self._prev_deg = deg
            # The data model's input for the next sample: the setpoint actually sent as the position
            # row's (the drone moves with all of it, A11), u_q as the velocity row's; with a dead time
            # (model_delay_s) the one n samples older, from a line a restarting history fills.
            u_model = [*command, u[3], u[4], u[5]]
            if self._n_delay:
                line = self._u_line if have_prev else [u_model] * self._n_delay
                line = [*line, u_model]
                u_model = line.pop(0)
                self._u_line = line
            self._u_prev = u_model
            self._phi_prev = phi
        else:
            command = [0.0, 0.0, 0.0]
        self._sat_prev = saturated
        self._have_prev = ok
        # Whether Φ̂ (position row) or d̂ sits at its bound now (the fraction of time they do is the
        # test of "bounded" that can fail).
        lo, hi = self.gains.phi_bounds
        lim = self.gains.eso_limit
        d0, d1, d2, d3, d4, d5 = d_hat
        phi_c = 1.0 if (p0 <= lo or p0 >= hi or p1 <= lo or p1 >= hi or p2 <= lo or p2 >= hi) else 0.0
        d_c = 1.0 if (abs(d0) >= lim or abs(d1) >= lim or abs(d2) >= lim or abs(d3) >= lim or abs(d4) >= lim
                      or abs(d5) >= lim) else 0.0
        return command, ok, saturated, {"xi": xi, "phi": phi[:], "d_hat": d_hat[:], "s": s, "u_sw": u_sw,
                                        "u_eq": u_eq, "phi_clamped": phi_c, "d_hat_clamped": d_c}

    def _switch(self, s: Vec, phi: Vec, f0: float, f0q: float) -> Vec:
        """Eq. 24: (λ_s sat(s/φ_b) + B1 s + B2 sig(s)^γ2) / (Φ0 (Φ̂ + δ)); sat is the boundary layer
        that replaces sgn (a 50 Hz setpoint would chatter, A12)."""
        g = self.gains
        out = [0.0] * 6
        delta, b = g.delta, g.boundary
        for c in range(6):
            sw = min(max(s[c] / b, -1.0), 1.0) * self._lam_s[c]
            if self._use_b1:
                sw = sw + self._B1[c] * s[c]
            if self._use_b2:
                sw = sw + _sig(s[c], g.gamma2) * self._B2[c]
            out[c] = sw / ((f0 if c < 3 else f0q) * (phi[c] + delta))
        return out

    def _estimate(self, y: Vec) -> None:
        """Eq. 17 on the position row (the velocity row is not identifiable, A10), element l:

            φ̃_l(k) = φ̃_l(k-1) + η [y_l(k) - φ̃_l(k-1) u_l(k-1)] u_l(k-1) / (μ + ||u_p(k-1)||²),
            φ̃ = φ̃(t1) if |φ̃| <= ε (reset rule), then projected onto the bounds (A9),

        with u(k-1) through the velocity loop's first-order lag and y, u low-passed (A7, A9), and no
        update while |u| is inside the dead zone (no excitation)."""
        g = self.gains
        u = self._u_prev
        if self._beta < 1.0:
            b, ul = self._beta, self._u_lag
            u = self._u_lag = [(u[c] - ul[c]) * b + ul[c] for c in range(6)]
        if self._alpha_f < 1.0:
            a, yf, uf = self._alpha_f, self._y_f, self._u_f
            y = self._y_f = [(y[c] - yf[c]) * a + yf[c] for c in range(6)]
            u = self._u_f = [(u[c] - uf[c]) * a + uf[c] for c in range(6)]
        phi = self.phi
        out = phi[:]
        eta, mu, dz, rt = g.eta, g.mu, g.dead_zone, g.reset_threshold
        lo, hi = g.phi_bounds
        # μ + ||u||² over the adapted channels (the position row)
        n2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2] + mu
        for c in range(3):
            uc = u[c]
            step = (y[c] - phi[c] * uc) * eta * uc / n2
            if dz > 0 and not abs(uc) > dz:
                step = 0.0
            p = phi[c] + step
            if abs(p) <= rt:
                p = 1.0
            out[c] = min(max(p, lo), hi)
        self.phi = out

    def _observe(self, y: Vec, learn: bool) -> None:
        """Eq. 20 as the second-order ESO on the accumulated output (A6, A7, A15):

            u_lag(k) = u_lag(k-1) + α (u(k-1) - u_lag(k-1))          (every sample with history, A16)
            ν(k) = y(k) - (Φ̂(k-1) u_lag(k) + d̂(k-1))
            w(k) = (1 - β1) w(k-1) + ν(k);  d̂(k) = clip(d̂(k-1) + β2 w(k), ±limit)   (when learning)
        """
        u = self._u_prev
        if self._alpha_o < 1.0:
            a, ul = self._alpha_o, self._u_lag_o
            u = self._u_lag_o = [(u[c] - ul[c]) * a + ul[c] for c in range(6)]
        if not learn:
            return
        lim, d, pp, w = self.gains.eso_limit, self.d_hat[:], self._phi_prev, self._w[:]
        omb1, b2 = self._omb1, self._beta2
        for c in self._observed:
            wc = omb1[c] * w[c] + (y[c] - (pp[c] * u[c] + d[c]))
            w[c] = wc
            d[c] = min(max(b2[c] * wc + d[c], -lim), lim)
        self._w = w
        self.d_hat = d

    # -- state for replay ----------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """The whole state as JSON-friendly lists and scalars (the flight log stores it)."""
        return {k: (v[:] if isinstance(v, list) else v) for k, v in vars(self).items() if k in _STATE}

    def restore(self, snap: dict[str, Any]) -> None:
        for k in _STATE:
            v = snap[k]
            setattr(self, k, list(v) if isinstance(v, list | tuple | np.ndarray) else v)


_STATE = ("phi", "_y_f", "_u_f", "_u_lag", "d_hat", "_u_lag_o", "_w", "_acc", "_e0", "_active", "_have_prev",
          "_prev_motion", "_prev_eps", "_eps_f", "_prev_deg", "_u_prev", "_u_line", "_phi_prev", "_sat_prev")
