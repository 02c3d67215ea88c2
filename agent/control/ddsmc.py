"""DDSMC: the data-driven sliding-mode disturbance-rejection formation law, vectorised over m drones.

Composes PseudoJacobianEstimator (Eq. 17), ExtendedStateObserver (Eq. 20) and
IntegralSlidingSurface with its switching law (Eqs. 21-24). docs/controller.md maps each
equation to the lines below and justifies every reading with a measurement. In short:

* Channels: the 6-vector is [position row (x, y, z), velocity row (x, y, z)]; e = Y^d - Y = -ξ.
* Position row: Y_p's feed-forward is the neighbours' displacement over a step, Ts·ε, so the
  output increment is y_p(k) = Δ(ξ_p + ξ_d)(k) + Ts ε(k-1) ≈ Ts l̄ q_i: the data model
  y_p = Φ_p u_p + d holds with Φ_p = Ts·l̄ when u_p is a velocity. (ξ_d, the offsets' share of ξ_p,
  is taken out of the increment so a formation change is an error step, not a fake motion.)
* Velocity row: Y_q = ξ_q + (λ/l̄) ε(k-1), Φ_q = l̄ (a unit of u_q is a unit of commanded velocity).
* Equivalent control. Since Y^d(k) - Y(k) = e(k), the paper's
  Φ̂^-1 [Y^d(k+1) - Y(k) + (K1 - I) e(k) + K2 sig(e)^γ1 - d̂] equals
  Φ̂^-1 [ΔY^d(k+1) + K1 e(k) + K2 sig(e)^γ1 - d̂].
* The 3-D setpoint is v = u_p + u_q (both halves are velocity contributions), clamped to limits.
* Position-row gains are rates (per second; per-step K1p = k1p·Ts), velocity-row gains are per
  step, which is how the paper's printed numbers (k1p = 2.5, k1q = 1.5) behave; read as per-step
  values the position row diverges (|1 - 2.5| > 1).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from agent.control.estimator import EstimatorGains, PseudoJacobianEstimator, StandardMFACEstimator
from agent.control.law import CommandLimits, FloatArray, LawInputs, LawOutput, all_finite, finite_rows
from agent.control.observer import ExtendedStateObserver, ObserverGains
from agent.control.sliding import IntegralSlidingSurface, SlidingGains


@dataclass(frozen=True)
class DDSMCGains:
    """User-facing gains (scenario `controller.gains`). Units in each comment."""

    # Defaults: tuned on configs/experiments/tuning.yaml by `python -m sitl.tuning` (bench/tuning.json, settle
    # weight 0.02, 96 evaluations, eso_order 2; retuned with eso_lag_ungated: the defaults candidate won);
    # the paper's printed values are k1p = 2.5, k1q = 1.5, h = 2e-4.
    k1p: float = 15.3675         # 1/s, position-row proportional rate (paper k1,p)
    k1q: float = 6.1616          # per step, velocity-row gain (paper k1,q)
    k2p: float = 0.1          # 1/s, position-row fractional-power gain (paper k2,p)
    k2q: float = 0.05         # per step (paper k2,q)
    gamma1: float = 7.0 / 9.0
    lam: float = 4.0          # paper λ: velocity-row feed-forward of the neighbours' velocity change
    lam_filter_s: float = 0.2  # s, low-pass on ε inside the λ term (raw Δε is mostly sensor noise)
    delta: float = 1.15       # paper δ, in units of the nominal Jacobian (δ/Φ̂0 as printed)
    delta_in_equivalent: bool = False
    # estimator (Eq. 17)
    estimator: str = "pjm"    # pjm | mfac
    eta: float = 0.1
    mu: float = 0.1
    reset_threshold: float = 0.05
    adapt: bool = True
    phi_bounds: tuple[float, float] | None = (0.5, 2.0)
    dead_zone: float = 0.2
    filter_time_s: float = 1.0
    adapt_velocity_row: bool = False  # the velocity row's one-step model is not identifiable (docs/controller.md)
    model_input: str = "command"      # command: position row regressed on the setpoint sent; row: on u_p (paper)
    # observer (Eq. 20)
    h_p: float = 0.32
    h_q: float = 0.0
    eso: bool = True
    eso_include_delta: bool = False
    eso_limit: float = 5.0
    eso_lag_s: float = 0.3    # s, velocity-loop lag used by the observer's and estimator's data model (0: one-step)
    eso_freeze_saturated: bool = True
    eso_order: int = 2        # 1: Eq. 20 (first-order on the increment); 2: linear ESO on the output (observer.py)
    learn_gate_m: float | None = 1.0  # m: the ESO learns only while |ξ_p|/l̄ is below this (None: always)
    gate_estimator: bool = True       # the same gate (and saturation freeze) for the PJM estimator
    # The observer's lagged-input model state (u_lag) advances on every sample with history, also
    # where the gate or the saturation freeze stops d̂ from learning (False: it freezes with d̂,
    # and re-enters the gate stale; docs/controller.md A16).
    eso_lag_ungated: bool = True
    # switching law (Eq. 24); position-row values are rates (scaled by Ts), velocity-row per step
    switching: bool = True
    lambda_sp: float = 0.001
    lambda_sq: float = 0.0
    boundary: float = 0.05
    b1p: float = 0.0
    b1q: float = 0.0
    b2p: float = 0.0
    b2q: float = 0.0
    gamma2: float = 0.5
    s_limit: float = 2.0

    @classmethod
    def from_mapping(cls, values: dict[str, Any] | None) -> DDSMCGains:
        """Build from a scenario's `gains:` mapping; an unknown name raises with the valid ones."""
        values = dict(values or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown DDSMC gains {unknown}; valid: {sorted(names)}")
        if "phi_bounds" in values and values["phi_bounds"] is not None:
            values["phi_bounds"] = tuple(values["phi_bounds"])
        return replace(cls(), **values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class DDSMC:
    """The composed law for m drones. Lifecycle: reset() -> step(inputs) ... ; snapshot()/restore()."""

    name = "ddsmc"

    def __init__(self, gains: DDSMCGains, m: int, dt: float, limits: CommandLimits | None = None) -> None:
        self.gains = gains
        self.m = m
        self.dt = dt
        self.limits = limits or CommandLimits()
        g = gains
        est_gains = EstimatorGains(eta=g.eta, mu=g.mu, reset_threshold=g.reset_threshold, initial=1.0,
                                   adapt=g.adapt, bounds=g.phi_bounds if g.estimator == "pjm" else None,
                                   dead_zone=g.dead_zone if g.estimator == "pjm" else 0.0,
                                   filter_time_s=g.filter_time_s if g.estimator == "pjm" else 0.0,
                                   lag_s=g.eso_lag_s if g.estimator == "pjm" else 0.0,
                                   rows=(True, g.adapt_velocity_row) if g.estimator == "pjm" else (True, True))
        est_cls = {"pjm": PseudoJacobianEstimator, "mfac": StandardMFACEstimator}[g.estimator]
        self.estimator = est_cls(est_gains, m, dt)
        self._needs_increments = g.estimator == "mfac"
        self._lam_alpha = 1.0 if g.lam_filter_s <= 0 else dt / (g.lam_filter_s + dt)
        self.delta = np.full(6, g.delta)
        self.observer_delta_full = np.full((m, 6), g.delta)  # δ at full shape for _step_fast
        self.observer = ExtendedStateObserver(
            ObserverGains(h_p=g.h_p, h_q=g.h_q, include_delta=g.eso_include_delta, limit=g.eso_limit,
                          enabled=g.eso, lag_s=g.eso_lag_s, order=g.eso_order), m, self.delta, dt)
        self.surface = IntegralSlidingSurface(
            SlidingGains(k1=(g.k1p * dt, g.k1q), k2=(g.k2p * dt, g.k2q), gamma1=g.gamma1,
                         lambda_s=(g.lambda_sp * dt, g.lambda_sq), boundary=g.boundary,
                         b1=(g.b1p * dt, g.b1q), b2=(g.b2p * dt, g.b2q), gamma2=g.gamma2,
                         s_limit=g.s_limit, switching=g.switching), m)
        self.reset()

    # -- lifecycle ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: estimates back to their initial values, no history."""
        self.estimator.reset()
        self.observer.reset()
        self.surface.reset()
        self.reset_history()

    def reset_history(self) -> None:
        """Forget the previous sample (after a gap or topology change) but keep Φ̂, d̂ and s."""
        m = self.m
        self._have_prev = np.zeros((m, 1), dtype=bool)
        self._prev_motion = np.zeros((m, 6))
        self._prev_eps = np.zeros((m, 3))
        self._eps_f = np.zeros((m, 3))
        self._prev_deg = np.zeros(m)
        self._u_prev = np.zeros((m, 6))
        self._u_prev2 = np.zeros((m, 6))
        self._xi_prev = np.zeros((m, 6))
        self._phi_prev = np.ones((m, 6))
        self._sat_prev = np.zeros((m, 1), dtype=bool)
        self._phi0_deg: FloatArray | None = None
        self._phi0_cache = np.ones((m, 6))
        self._deg_key: bytes | None = None
        self._sync_flags()

    def _sync_flags(self) -> None:
        """Summaries of the history arrays that step()'s fast path branches on (recomputed after
        every general step, reset and restore, so they never disagree with the arrays)."""
        hp = self._have_prev
        # True: every drone has a previous sample; False: none has; None: some have.
        self._have_all: bool | None = True if hp.all() else (False if not hp.any() else None)
        self._sat_any = bool(self._sat_prev.any())
        self._prev_deg_key = np.asarray(self._prev_deg, float).tobytes()

    # -- one sample -----------------------------------------------------------------------------
    def step(self, inputs: LawInputs) -> LawOutput:
        """One sample for m drones.

        The common case (every input finite, l̄ > 0, and every drone with or every drone without a
        previous sample under the same degrees) runs `_step_fast`; anything else runs
        `_step_general`, the masked form. Both give the same numbers bit for bit
        (tests/control/test_law_identical.py, tests/sim/test_batch_identical.py).
        """
        deg = inputs.deg
        key = deg.tobytes()
        if key != self._deg_key:
            self._set_degrees(deg, key)
        if (self._deg_ok and self._have_all is not None and (not self._have_all or key == self._prev_deg_key)
                and inputs.xi_p.dtype == inputs.xi_q.dtype == inputs.eps.dtype == inputs.xi_d.dtype == np.float64
                and all_finite(inputs.xi_p, inputs.xi_q, inputs.eps, inputs.xi_d)):
            return self._step_fast(inputs)
        return self._step_general(inputs)

    def _set_degrees(self, deg: FloatArray, key: bytes) -> None:
        """What depends only on l̄, computed when the degree vector changes (as bytes)."""
        self._deg_key = key
        self._deg_ok = bool(deg.dtype == np.float64 and deg.shape == (self.m,)
                            and np.all(np.isfinite(deg) & (deg > 0)))
        if not self._deg_ok:
            return
        g = self.gains
        self._phi0_fast = self._phi0(deg)
        # λ / l̄ as a full (m, 3) array: the same quotients as g.lam / deg[:, None], without an
        # (m, 1) x (m, 3) broadcast in each of the two products that use it.
        self._lam3 = np.ascontiguousarray(np.broadcast_to(g.lam / deg[:, None], (self.m, 3)))
        self._gate_thr = None if g.learn_gate_m is None else (g.learn_gate_m * deg) ** 2

    def _step_fast(self, inputs: LawInputs) -> LawOutput:
        """`_step_general` for all-valid inputs, without its masks.

        Every value is computed by the operations `_step_general` uses, in the same order, with
        operands commuted at most (IEEE + and * are commutative bit for bit); what changes is
        where results go (`out=` temporaries, no np.concatenate of halves), constants broadcast to
        full (m, 6) shape once, np.where with an all-true mask skipped, and a partial mask widened
        once to (m, 6) for the estimator's and observer's masked copies. Arrays handed out in
        LawOutput, or kept as the previous sample, are fresh each step.
        """
        g, dt, m = self.gains, self.dt, self.m
        xi_p, xi_q, eps, xi_d, deg = inputs.xi_p, inputs.xi_q, inputs.eps, inputs.xi_d, inputs.deg
        have = self._have_all
        phi0, lam3 = self._phi0_fast, self._lam3
        xi = np.concatenate([xi_p, xi_q], axis=1)
        old_eps_f = self._eps_f
        if have:
            # eps_f + α (ε - eps_f)
            eps_f = eps - old_eps_f
            eps_f *= self._lam_alpha
            eps_f += old_eps_f
        else:
            eps_f = eps.copy()
        # motion = [ξ_p + ξ_d, ξ_q + λ/l̄ eps_f(k-1)]
        motion = np.empty((m, 6))
        np.add(xi_p, xi_d, out=motion[:, :3])
        mq = motion[:, 3:]
        np.multiply(lam3, old_eps_f, out=mq)
        np.add(xi_q, mq, out=mq)

        if have:
            # y(k) = (motion - motion(k-1)) + [Ts ε(k-1), 0], over Φ0
            y_n = motion - self._prev_motion
            y_n[:, :3] += dt * self._prev_eps
            y_n /= phi0
            gate = None
            if g.learn_gate_m is not None:
                gate = np.einsum("ij,ij->i", xi_p, xi_p) < self._gate_thr
            if g.eso_freeze_saturated and self._sat_any:
                free = ~self._sat_prev[:, 0]
                gate = free if gate is None else gate & free
            eso_mask = None
            if gate is not None and not gate.all():
                eso_mask = np.empty((m, 6), dtype=bool)
                eso_mask[...] = gate[:, None]
            est_mask = eso_mask if g.gate_estimator else None
            if self._needs_increments:
                dxi_n = (xi - self._xi_prev) / phi0
                du = self._u_prev - self._u_prev2
            else:
                dxi_n = du = y_n
            self.estimator.update_fast(y_n, self._u_prev, dxi_n, du, est_mask)
            self.observer.update_fast(y_n, self._u_prev, self._phi_prev, eso_mask, g.eso_lag_ungated)
        phi = self.estimator.phi
        d_hat = self.observer.d_hat

        surface = self.surface
        e = -xi
        reaching = surface.reaching_term_fast(e)
        s = surface.surface_fast(e)
        # ΔY^d(k+1) = [Ts ε(k), λ/l̄ (eps_f(k) - eps_f(k-1))]
        dyd = np.empty((m, 6))
        np.multiply(eps, dt, out=dyd[:, :3])
        dq = dyd[:, 3:]
        np.subtract(eps_f, old_eps_f, out=dq)
        np.multiply(lam3, dq, out=dq)
        # u_eq = (ΔY^d + reaching) / denom_eq - d̂ / Φ̂
        dyd += reaching
        if g.delta_in_equivalent:
            den = phi + self.observer_delta_full
            np.multiply(phi0, den, out=den)
        else:
            den = phi0 * phi
        dyd /= den
        u_eq = d_hat / phi
        np.subtract(dyd, u_eq, out=u_eq)
        if g.switching:
            u_sw = surface.switching_fast(s)
            den = phi + self.observer_delta_full
            np.multiply(phi0, den, out=den)
            u_sw /= den
        else:
            u_sw = np.zeros_like(u_eq)
        u = u_eq + u_sw
        v_raw = u[:, :3] + u[:, 3:]
        command, saturated = self.limits.apply(v_raw)
        if all_finite(command):
            ok = None
        else:
            # Non-finite output cannot happen with finite inputs and bounded Φ̂, but is never sent.
            ok = np.isfinite(command).all(axis=1)
            if ok.all():
                ok = None
        sat_c = saturated[:, None]
        u_model = np.concatenate([command, u[:, 3:]], axis=1) if g.model_input == "command" else u
        if ok is None:
            if saturated.any():
                surface.accumulate(reaching, frozen=sat_c)
            else:
                surface.acc += reaching
            self._prev_motion = motion
            self._prev_eps = eps.copy()
            self._eps_f = eps_f
            self._prev_deg = deg.copy()
            self._u_prev2 = self._u_prev
            self._u_prev = u_model
            self._xi_prev = xi
            self._phi_prev = phi
            valid = np.ones(m, dtype=bool)
            self._sat_prev = sat_c
            self._have_prev = valid[:, None].copy()
            self._have_all = True
            self._sat_any = bool(saturated.any())
            self._prev_deg_key = self._deg_key
        else:
            # As _step_general's masked branch.
            okc = ok[:, None]
            command = np.where(okc, command, 0.0)
            surface.accumulate(np.where(okc, reaching, 0.0), frozen=sat_c)
            self._prev_motion = np.where(okc, motion, self._prev_motion)
            self._prev_eps = np.where(okc, eps, self._prev_eps)
            self._eps_f = np.where(okc, eps_f, self._eps_f)
            self._prev_deg = np.where(ok, deg, self._prev_deg)
            self._u_prev2 = np.where(okc, self._u_prev, self._u_prev2)
            self._u_prev = np.where(okc, u_model, self._u_prev)
            self._xi_prev = np.where(okc, xi, self._xi_prev)
            self._phi_prev = np.where(okc, phi, self._phi_prev)
            valid = ok
            self._sat_prev = sat_c
            self._have_prev = okc
            self._sync_flags()
        return LawOutput(command=command, valid=valid, saturated=saturated,
                         diagnostics={"xi": xi, "phi": phi, "d_hat": d_hat, "s": s, "u_sw": u_sw,
                                      "u_eq": u_eq})

    def _step_general(self, inputs: LawInputs) -> LawOutput:
        """One sample for any inputs: drones with bad inputs or a changed topology are masked."""
        g, dt = self.gains, self.dt
        ok = finite_rows(inputs.xi_p, inputs.xi_q, inputs.eps, inputs.deg, inputs.xi_d) & (inputs.deg > 0)
        all_ok = bool(ok.all())
        okc = ok[:, None]
        if all_ok:
            # The common case costs no masking; a drone with bad inputs is computed on zeros and
            # its outputs and state are masked below.
            xi_p, xi_q, eps, xi_d, deg = inputs.xi_p, inputs.xi_q, inputs.eps, inputs.xi_d, inputs.deg
        else:
            xi_p = np.where(okc, inputs.xi_p, 0.0)
            xi_q = np.where(okc, inputs.xi_q, 0.0)
            eps = np.where(okc, inputs.eps, 0.0)
            xi_d = np.where(okc, inputs.xi_d, 0.0)
            deg = np.where(ok, inputs.deg, 1.0)
        phi0 = self._phi0(deg)
        xi = np.concatenate([xi_p, xi_q], axis=1)
        lam_l = g.lam / deg[:, None]
        # Y without its accumulated position feed-forward: motion part (ξ_p + ξ_d) and ξ_q + λ/l̄ ε(k-1)
        # The λ term uses a low-passed ε: its increment is the neighbours' acceleration, which raw is
        # velocity-sensor noise / Ts (the same filter the baseline's acceleration feed-forward needs).
        eps_f = np.where(self._have_prev, self._eps_f + self._lam_alpha * (eps - self._eps_f), eps)
        motion = np.concatenate([xi_p + xi_d, xi_q + lam_l * self._eps_f], axis=1)
        # Samples valid for estimation: have a previous one and the same topology.
        hist_c = self._have_prev & okc & (deg == self._prev_deg)[:, None]

        # Measured output increment y(k), normalised by Φ0.
        y_raw = motion - self._prev_motion
        y_raw[:, :3] += dt * self._prev_eps
        y_n = y_raw / phi0

        if g.learn_gate_m is not None:
            # Dead zone on the tracking error (robust adaptive control's dead-zone modification):
            # a drone metres out of formation is limited by its acceleration and lag, and what
            # the one-step model misses there is not a disturbance; learning it winds up d̂.
            gate = np.einsum("ij,ij->i", xi_p, xi_p) < (g.learn_gate_m * deg) ** 2
            eso_mask = hist_c & gate[:, None]
        else:
            eso_mask = hist_c
        if g.eso_freeze_saturated:
            # Anti-windup: while the last command saturated, the drone could not do what the model
            # was told; that shortfall is not a disturbance to learn.
            eso_mask = eso_mask & ~self._sat_prev
        est_mask = eso_mask if g.gate_estimator else hist_c
        if hist_c.any():
            if self._needs_increments:
                dxi_n = (xi - self._xi_prev) / phi0
                du = self._u_prev - self._u_prev2
            else:
                dxi_n = du = y_n
            self.estimator.update(y_n, self._u_prev, dxi_n, du, est_mask)
            self.observer.update(y_n, self._u_prev, self._phi_prev, eso_mask,
                                 lag_mask=hist_c if g.eso_lag_ungated else None)
        phi = self.estimator.phi
        d_hat = self.observer.d_hat

        # Error, sliding surface, equivalent and switching control.
        e = -xi
        reaching = self.surface.reaching_term(e)
        s = self.surface.surface(e)
        # ΔY^d(k+1): Ts ε(k) for the position row, λ/l̄ (ε(k) - ε(k-1)) for the velocity row.
        dyd = np.concatenate([dt * eps, lam_l * (eps_f - self._eps_f)], axis=1)
        denom_eq = phi0 * (phi + self.delta) if g.delta_in_equivalent else phi0 * phi
        u_eq = (dyd + reaching) / denom_eq - d_hat / phi
        u_sw = self.surface.switching(s) / (phi0 * (phi + self.delta)) if g.switching else np.zeros_like(u_eq)
        u = u_eq + u_sw
        v_raw = u[:, :3] + u[:, 3:]
        command, saturated = self.limits.apply(v_raw)
        # Non-finite output cannot happen with finite inputs and bounded Φ̂, but is never sent.
        ok = ok & np.isfinite(command).all(axis=1)
        all_ok = bool(ok.all())
        okc = ok[:, None]
        sat_c = saturated[:, None]
        # What the data model's input was: for the position row, the setpoint the drone actually got
        # (v = u_p + u_q after limits: the drone moves with all of it), or u_p as the paper writes.
        u_model = np.concatenate([command, u[:, 3:]], axis=1) if g.model_input == "command" else u
        if all_ok:
            self.surface.accumulate(reaching, frozen=sat_c)
            self._prev_motion = motion
            self._prev_eps = eps.copy()
            self._eps_f = eps_f
            self._prev_deg = deg.copy()
            self._u_prev2 = self._u_prev
            self._u_prev = u_model
            self._xi_prev = xi
            self._phi_prev = phi
        else:
            command = np.where(okc, command, 0.0)
            self.surface.accumulate(np.where(okc, reaching, 0.0), frozen=sat_c)
            # Only drones with good inputs advance their history.
            self._prev_motion = np.where(okc, motion, self._prev_motion)
            self._prev_eps = np.where(okc, eps, self._prev_eps)
            self._eps_f = np.where(okc, eps_f, self._eps_f)
            self._prev_deg = np.where(ok, deg, self._prev_deg)
            self._u_prev2 = np.where(okc, self._u_prev, self._u_prev2)
            self._u_prev = np.where(okc, u_model, self._u_prev)
            self._xi_prev = np.where(okc, xi, self._xi_prev)
            self._phi_prev = np.where(okc, phi, self._phi_prev)
        self._sat_prev = sat_c
        # A drone with bad inputs loses its history: its next good sample starts a fresh increment.
        self._have_prev = okc
        self._sync_flags()

        return LawOutput(command=command, valid=ok, saturated=saturated,
                         diagnostics={"xi": xi, "phi": phi, "d_hat": d_hat, "s": s, "u_sw": u_sw,
                                      "u_eq": u_eq})

    def _phi0(self, deg: FloatArray) -> FloatArray:
        """Nominal Jacobian Φ0 = [Ts·l̄ (x3), l̄ (x3)], cached while the degrees do not change."""
        if self._phi0_deg is None or not np.array_equal(deg, self._phi0_deg):
            dcol = np.asarray(deg, float)[:, None]
            self._phi0_cache = np.concatenate([np.repeat(self.dt * dcol, 3, axis=1), np.repeat(dcol, 3, axis=1)],
                                              axis=1)
            self._phi0_deg = np.array(deg, float)
        return self._phi0_cache

    # -- state for replay --------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        return {
            "estimator": self.estimator.snapshot(),
            "observer": self.observer.snapshot(),
            "surface": self.surface.snapshot(),
            "history": {k: getattr(self, k).copy() for k in _HISTORY},
        }

    def restore(self, snap: dict[str, Any]) -> None:
        self.estimator.restore(snap["estimator"])
        self.observer.restore(snap["observer"])
        self.surface.restore(snap["surface"])
        for k in _HISTORY:
            setattr(self, k, np.array(snap["history"][k]).copy())
        self._sync_flags()


_HISTORY = ("_have_prev", "_prev_motion", "_prev_eps", "_eps_f", "_prev_deg", "_u_prev", "_u_prev2",
            "_xi_prev", "_phi_prev", "_sat_prev")
