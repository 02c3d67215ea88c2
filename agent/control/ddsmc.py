"""DDSMC: the data-driven sliding-mode disturbance-rejection formation law, vectorised over m drones.

This is the batch simulator's path: one masked step for any inputs. The per-drone reference, what
an agent runs at 50 Hz, is agent/control/scalar.py; it carries the paper's equations line by line,
and tests/control/test_scalar.py holds the two equal for every gain variant of the flying law.
docs/controller.md maps each equation to code and justifies every reading with a measurement.

Composes PseudoJacobianEstimator (Eq. 17), ExtendedStateObserver (Eq. 20) and
IntegralSlidingSurface with its switching law (Eqs. 21-24). In short:

* Channels: the 6-vector is [position row (x, y, z), velocity row (x, y, z)]; e = Y^d - Y = -ξ.
* Position row: the output increment is y_p(k) = Δ(ξ_p + ξ_d)(k) + Ts ε(k-1) ≈ Ts l̄ q_i, so
  y_p = Φ_p u_p + d holds with Φ_p = Ts·l̄ when u is a velocity (ξ_d, the offsets' share of ξ_p,
  is taken out of the increment so a formation change is an error step, not a fake motion).
* Velocity row: Y_q = ξ_q + (λ/l̄) ε_f(k-1), Φ_q = l̄, with ε_f a low-pass of ε.
* Equivalent control Φ̂^-1 [ΔY^d(k+1) + K1 e(k) + K2 sig(e)^γ1 - d̂] (the printed Eq. 22 rewritten
  with Y^d(k) - Y(k) = e(k)); switching control (Φ̂ + δ)^-1 (λ_s sat(s/φ_b) + B1 s + B2 sig(s)^γ2),
  off by default (λ_s = B1 = B2 = 0: docs/controller.md, "What the law is").
* The 3-D setpoint is v = u_p + u_q, clamped to the limits.
* Position-row gains are rates (per second; per-step K1p = k1p·Ts), velocity-row gains per step.

Research variants (the paper's literal forms, decided ablations) are not gains: sitl/ablation.py
builds them through the seams below, which the flying law uses with their defaults:
the `estimator` and `observer` arguments (any object with the components' methods), and the
methods `learning_masks`, `model_input`, `position_feedforward` and `equivalent_denominator`.

Long on purpose: the gains (one documented field each, with its default's provenance), the masked
step and the seams are one law written once; the equations' components already live in their own
modules, and splitting what is left would scatter one step's data flow over files.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Protocol

import numpy as np

from agent.control.delay import InputDelay
from agent.control.estimator import EstimatorGains, PseudoJacobianEstimator
from agent.control.law import BoolArray, CommandLimits, FloatArray, LawInputs, LawOutput, all_finite, finite_rows
from agent.control.observer import ExtendedStateObserver, ObserverGains
from agent.control.sliding import IntegralSlidingSurface, SlidingGains


@dataclass(frozen=True)
class DDSMCGains:
    """User-facing gains (scenario `controller.gains`). Units in each comment."""

    # Defaults: tuned on configs/experiments/tuning.yaml (PX4's plant and estimate) by `python -m sitl.tuning`
    # (bench/tuning.json);
    # the paper's printed values are k1p = 2.5, k1q = 1.5, h = 2e-4.
    k1p: float = 4.2406       # 1/s, position-row proportional rate (paper k1,p)
    k1q: float = 3.7487       # velocity-row gain (paper k1,q), per step in name (docs/controller.md)
    k2p: float = 0.025        # 1/s, position-row fractional-power gain (paper k2,p)
    k2q: float = 0.05         # per step (paper k2,q)
    gamma1: float = 7.0 / 9.0
    lam: float = 0.1          # paper λ: velocity-row feed-forward of the neighbours' velocity change
    lam_filter_s: float = 0.2  # s, low-pass on ε inside the λ term (raw Δε is mostly sensor noise)
    delta: float = 1.15       # paper δ, in units of the nominal Jacobian (δ/Φ̂0 as printed)
    # estimator (Eq. 17); eta = 0 freezes Φ̂
    eta: float = 0.2
    mu: float = 0.1
    reset_threshold: float = 0.05
    phi_bounds: tuple[float, float] = (0.5, 2.0)
    dead_zone: float = 0.2
    filter_time_s: float = 1.0
    # observer (Eq. 20); h = 0 switches a row's observer off
    h_p: float = 0.0566
    h_q: float = 0.0
    eso_limit: float = 5.0
    eso_lag_s: float = 0.55   # s, velocity-loop lag used by the observer's and estimator's data model (0: one-step)
    model_delay_s: float = 0.16  # s, the velocity loop's dead time in that data model (rounded to samples)
    learn_gate_m: float | None = 0.5  # m: Φ̂ and d̂ learn only while |ξ_p|/l̄ is below this (None: always)
    # switching law (Eq. 24); position-row values are rates (scaled by Ts), velocity-row per step;
    # all zero switches it off
    lambda_sp: float = 0.0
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
        """Build from a scenario's `gains:` mapping; an unknown name raises with the valid ones.

        A retired mode switch (RETIRED_GAINS) is accepted at the value the law flies, so older
        configs and flight logs still load; any other value of it raises."""
        values = dict(values or {})
        for name, flying in RETIRED_GAINS.items():
            if name in values:
                if values[name] != flying:
                    raise ValueError(f"DDSMC gain {name}: {values[name]!r} is a research variant now, not a flight "
                                     f"option (sitl/ablation.py); the law flies {name}: {flying!r}")
                del values[name]
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown DDSMC gains {unknown}; valid: {sorted(names)}")
        if "phi_bounds" in values:
            lo, hi = values["phi_bounds"]
            values["phi_bounds"] = (float(lo), float(hi))
        return replace(cls(), **values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def estimator_gains(self) -> EstimatorGains:
        """The flying estimator's settings (position row adapted; the lag shared with the observer)."""
        return EstimatorGains(eta=self.eta, mu=self.mu, reset_threshold=self.reset_threshold, initial=1.0,
                              bounds=self.phi_bounds, dead_zone=self.dead_zone, filter_time_s=self.filter_time_s,
                              lag_s=self.eso_lag_s, rows=(True, False))

    def observer_gains(self) -> ObserverGains:
        return ObserverGains(h_p=self.h_p, h_q=self.h_q, limit=self.eso_limit, lag_s=self.eso_lag_s)

    def sliding_gains(self, dt: float) -> SlidingGains:
        """Per-step gains: position-row rates times Ts, velocity-row values as they are."""
        return SlidingGains(k1=(self.k1p * dt, self.k1q), k2=(self.k2p * dt, self.k2q), gamma1=self.gamma1,
                            lambda_s=(self.lambda_sp * dt, self.lambda_sq), boundary=self.boundary,
                            b1=(self.b1p * dt, self.b1q), b2=(self.b2p * dt, self.b2q), gamma2=self.gamma2,
                            s_limit=self.s_limit)


RETIRED_GAINS: dict[str, Any] = {
    "adapt": True, "eso": True, "switching": True, "estimator": "pjm", "delta_in_equivalent": False,
    "eso_include_delta": False, "eso_order": 2, "eso_lag_ungated": True, "eso_freeze_saturated": True,
    "gate_estimator": True, "adapt_velocity_row": False, "model_input": "command",
}
"""Mode switches that were gains until the research variants moved to sitl/ablation.py, and the
value of each that the flying law has."""


class JacobianEstimator(Protocol):
    """The estimator seam: PseudoJacobianEstimator or a comparator (agent/control/mfac.py).

    `update` gets the output increment y with the data model's feed-forward (Eq. 7 as read here) and,
    if `uses_raw_output`, y_raw, the formation error's own increment Δ(ξ + ξ_d) (else y again), both
    over Φ0, and the data model's input at k-1."""

    phi: FloatArray
    uses_raw_output: bool

    def reset(self) -> None: ...

    def update(self, y_norm: FloatArray, u_prev: FloatArray, y_raw: FloatArray, mask: BoolArray | None
               ) -> FloatArray: ...

    def clamped(self) -> FloatArray:
        """Per drone, 1.0 where an adapted channel's Φ̂ sits at a bound of its projection, else 0.0."""
        ...

    def snapshot(self) -> dict[str, FloatArray]: ...

    def restore(self, snap: dict[str, FloatArray]) -> None: ...


class DisturbanceObserver(Protocol):
    """The observer seam: ExtendedStateObserver or a printed form (sitl/ablation.py)."""

    d_hat: FloatArray

    def reset(self) -> None: ...

    def update(self, y_norm: FloatArray, u_prev: FloatArray, phi_prev: FloatArray, learn: BoolArray | None,
               advance: BoolArray | None) -> FloatArray: ...

    def clamped(self) -> FloatArray:
        """Per drone, 1.0 where a channel's d̂ sits at its bound, else 0.0."""
        ...

    def snapshot(self) -> dict[str, FloatArray]: ...

    def restore(self, snap: dict[str, FloatArray]) -> None: ...


class DDSMC:
    """The composed law for m drones. Lifecycle: reset() -> step(inputs) ... ; snapshot()/restore()."""

    name = "ddsmc"

    def __init__(self, gains: DDSMCGains, m: int, dt: float, limits: CommandLimits | None = None, *,
                 estimator: JacobianEstimator | None = None, observer: DisturbanceObserver | None = None) -> None:
        self.gains = gains
        self.m = m
        self.dt = dt
        self.limits = limits or CommandLimits()
        g = gains
        self.estimator: JacobianEstimator = estimator or PseudoJacobianEstimator(g.estimator_gains(), m, dt)
        self.observer: DisturbanceObserver = observer or ExtendedStateObserver(g.observer_gains(), m, dt)
        self.surface = IntegralSlidingSurface(g.sliding_gains(dt), m)
        self._lam_alpha = 1.0 if g.lam_filter_s <= 0 else dt / (g.lam_filter_s + dt)
        self._delta_full = np.full((m, 6), g.delta)
        self._delay = InputDelay(round(g.model_delay_s / dt), m)
        self._deg_key: bytes | None = None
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
        self._prev_ff = np.zeros((m, 3))
        self._eps_f = np.zeros((m, 3))
        self._prev_deg = np.zeros(m)
        self._u_prev = np.zeros((m, 6))
        self._delay.reset()
        self._phi_prev = np.ones((m, 6))
        self._sat_prev = np.zeros((m, 1), dtype=bool)
        self._sync_flags()

    def _sync_flags(self) -> None:
        """Summaries of the history that step() branches on, kept equal to the arrays."""
        hp = self._have_prev
        # True: every drone has a previous sample; False: none has; None: some have.
        self._have_all: bool | None = True if hp.all() else (False if not hp.any() else None)
        self._sat_any = bool(self._sat_prev.any())
        self._prev_deg_key = np.asarray(self._prev_deg, float).tobytes()

    # -- the seams (sitl/ablation.py overrides them; the flying law uses these) ------------------
    def learning_masks(self, hist: BoolArray | None, gate: BoolArray | None, saturated_prev: BoolArray | None
                       ) -> tuple[BoolArray | None, BoolArray | None, BoolArray | None]:
        """(estimator, observer learning, observer lag-state) masks, (m, 6) or None for every drone.

        `hist`: drones with a usable previous sample; `gate`: inside the learning gate (A8);
        `saturated_prev`: the last command saturated. Φ̂ and d̂ learn with history, inside the gate and
        not after a saturated command (anti-windup: the drone could not do what the model was told);
        the observer's lag state advances with history alone (A16).
        """
        learn = hist
        for extra in (gate, None if saturated_prev is None else ~saturated_prev):
            if extra is not None:
                learn = extra if learn is None else learn & extra
        return learn, learn, hist

    def model_input(self, command: FloatArray, u: FloatArray) -> FloatArray:
        """The data model's input for the next sample: the setpoint actually sent as the position
        row's (the drone moves with all of v = u_p + u_q, after limits: A11), u_q as the velocity row's."""
        return np.concatenate([command, u[:, 3:]], axis=1)

    def position_feedforward(self, eps: FloatArray, dyd_q: FloatArray) -> FloatArray:
        """The position row's feed-forward, a fresh (m, 3) array in metres per step: the neighbours'
        displacement over a step, Ts ε(k). It is both ΔY^d_p(k+1) and, one step later, the term the
        output increment y_p(k+1) adds to Δξ_p. (The paper adds (λ/l̄) ε to Y_p instead, whose
        increment is the velocity row's `dyd_q`; that reading is an ablation, docs/controller.md.)"""
        ff: FloatArray = eps * self.dt
        return ff

    def equivalent_denominator(self, phi0: FloatArray, phi: FloatArray) -> FloatArray:
        """Φ0 Φ̂: the equivalent control divides by Φ̂, not Φ̂ + δ (A5)."""
        den: FloatArray = phi0 * phi
        return den

    # -- one sample -----------------------------------------------------------------------------
    def step(self, inputs: LawInputs) -> LawOutput:
        """One sample for m drones; drones with bad inputs or a changed topology are masked.

        A drone whose inputs are not all finite (or l̄ <= 0) is computed on zeros (l̄ = 1), gets a
        zero command and valid = False, and keeps its estimator state and history as they were.
        Masks are None where they would select every drone (the common case costs no masking).
        """
        g, m = self.gains, self.m
        xi_p, xi_q, eps, xi_d, deg = inputs.xi_p, inputs.xi_q, inputs.eps, inputs.xi_d, inputs.deg
        # -- validity: good rows as given, bad rows replaced by zeros (l̄ = 1) ---------------------
        ok: BoolArray | None = None      # None: every drone's inputs are good
        if not (deg.dtype == xi_p.dtype == xi_q.dtype == eps.dtype == xi_d.dtype == np.float64
                and all_finite(xi_p, xi_q, eps, xi_d, deg) and bool((deg > 0).all())):
            ok = finite_rows(xi_p, xi_q, eps, deg, xi_d) & (deg > 0)
            if ok.all():
                ok = None
            else:
                okc0 = ok[:, None]
                xi_p = np.where(okc0, xi_p, 0.0)
                xi_q = np.where(okc0, xi_q, 0.0)
                eps = np.where(okc0, eps, 0.0)
                xi_d = np.where(okc0, xi_d, 0.0)
                deg = np.where(ok, deg, 1.0)
        key = deg.tobytes()
        if key != self._deg_key:
            self._set_degrees(deg, key)
        phi0, lam3 = self._phi0, self._lam3
        xi = np.concatenate([xi_p, xi_q], axis=1)
        have = self._have_all
        # ε_f(k) = ε_f(k-1) + α (ε(k) - ε_f(k-1)), restarted at ε where there is no history (and
        # ε_f(k-1) taken as ε there too: no increment of the feed-forward may span a gap)
        if have is False:
            old_eps_f = eps
            eps_f = eps.copy()
        else:
            old_eps_f = self._eps_f
            eps_f = eps - old_eps_f
            eps_f *= self._lam_alpha
            eps_f += old_eps_f
            if have is None:
                eps_f = np.where(self._have_prev, eps_f, eps)
                old_eps_f = np.where(self._have_prev, old_eps_f, eps)
        # Y without its accumulated position feed-forward: [ξ_p + ξ_d, ξ_q + λ/l̄ ε_f(k-1)]
        motion = np.empty((m, 6))
        np.add(xi_p, xi_d, out=motion[:, :3])
        mq = motion[:, 3:]
        np.multiply(lam3, old_eps_f, out=mq)
        np.add(xi_q, mq, out=mq)

        # -- learning: Eq. 17 and Eq. 20 on the measured output increment ---------------------------
        # Samples usable for estimation: a previous one under the same topology.
        hist: BoolArray | None
        if have is False:
            hist_any, hist = False, None
        elif have and ok is None and key == self._prev_deg_key:
            hist_any, hist = True, None
        else:
            h1 = self._have_prev[:, 0] & (deg == self._prev_deg)
            if ok is not None:
                h1 &= ok
            hist_any = bool(h1.any())
            hist = self._widen(h1) if hist_any and not h1.all() else None
        if hist_any:
            # y(k) = (motion(k) - motion(k-1)) + [Ts ε(k-1), 0], over Φ0
            y_n = motion - self._prev_motion
            y_n[:, :3] += self._prev_ff
            y_n /= phi0
            gate = None
            if g.learn_gate_m is not None:
                inside = np.einsum("ij,ij->i", xi_p, xi_p) < self._gate_thr
                gate = None if inside.all() else self._widen(inside)
            sat = self._widen(self._sat_prev[:, 0]) if self._sat_any else None
            est_mask, obs_mask, lag_mask = self.learning_masks(hist, gate, sat)
            y_raw = (motion - self._prev_motion) / phi0 if self.estimator.uses_raw_output else y_n
            self.estimator.update(y_n, self._u_prev, y_raw, est_mask)
            self.observer.update(y_n, self._u_prev, self._phi_prev, obs_mask, lag_mask)
        phi = self.estimator.phi
        d_hat = self.observer.d_hat

        # -- control: Eqs. 21-24 ---------------------------------------------------------------------
        surface = self.surface
        e = -xi
        reaching = surface.reaching_term(e)
        s = surface.surface(e)
        # ΔY^d(k+1) = [Ts ε(k), λ/l̄ (ε_f(k) - ε_f(k-1))]
        dyd = np.empty((m, 6))
        dq = dyd[:, 3:]
        np.subtract(eps_f, old_eps_f, out=dq)
        np.multiply(lam3, dq, out=dq)
        ff = self.position_feedforward(eps, dq)
        dyd[:, :3] = ff
        # u_eq = (ΔY^d + K1 e + K2 sig(e)^γ1) / (Φ0 Φ̂) - d̂ / Φ̂
        dyd += reaching
        dyd /= self.equivalent_denominator(phi0, phi)
        u_eq = d_hat / phi
        np.subtract(dyd, u_eq, out=u_eq)
        if surface.switching_on:
            # u_sw = (λ_s sat(s/φ_b) + B1 s + B2 sig(s)^γ2) / (Φ0 (Φ̂ + δ))
            u_sw = surface.switching(s)
            den = phi + self._delta_full
            np.multiply(phi0, den, out=den)
            u_sw /= den
        else:
            u_sw = np.zeros_like(u_eq)
        u = u_eq + u_sw
        command, saturated = self.limits.apply(u[:, :3] + u[:, 3:])
        if not all_finite(command):
            # Cannot happen with finite inputs and bounded Φ̂, but a non-finite setpoint is never sent.
            fin = np.asarray(np.isfinite(command).all(axis=1), dtype=bool)
            if ok is not None:
                fin &= ok
            ok = None if fin.all() else fin
        sat_c = saturated[:, None]
        u_model = self.model_input(command, u)

        # -- history: only drones with good inputs advance ------------------------------------------
        if ok is None:
            if saturated.any():
                surface.accumulate(reaching, frozen=sat_c)
            else:
                surface.acc += reaching
            self._prev_motion = motion
            self._prev_ff = ff
            self._eps_f = eps_f
            self._prev_deg = deg.copy()
            self._u_prev = self._delay.push(u_model, None if have else (True if have is False else ~self._have_prev))
            self._phi_prev = phi
            valid = np.ones(m, dtype=bool)
            self._sat_prev = sat_c
            self._have_prev = valid[:, None].copy()
            self._have_all = True
            self._sat_any = bool(saturated.any())
            self._prev_deg_key = key
        else:
            okc = ok[:, None]
            command = np.where(okc, command, 0.0)
            surface.accumulate(np.where(okc, reaching, 0.0), frozen=sat_c)
            self._prev_motion = np.where(okc, motion, self._prev_motion)
            self._prev_ff = np.where(okc, ff, self._prev_ff)
            self._eps_f = np.where(okc, eps_f, self._eps_f)
            self._prev_deg = np.where(ok, deg, self._prev_deg)
            self._u_prev = np.where(okc, self._delay.push(u_model, okc & ~self._have_prev), self._u_prev)
            self._phi_prev = np.where(okc, phi, self._phi_prev)
            valid = ok
            self._sat_prev = sat_c
            # A drone with bad inputs loses its history: its next good sample starts a fresh increment.
            self._have_prev = okc
            self._sync_flags()
        return LawOutput(command=command, valid=valid, saturated=saturated,
                         diagnostics={"xi": xi, "phi": phi, "d_hat": d_hat, "s": s, "u_sw": u_sw,
                                      "u_eq": u_eq, "phi_clamped": self.estimator.clamped(),
                                      "d_hat_clamped": self.observer.clamped()})

    def _widen(self, rows: BoolArray) -> BoolArray:
        """A per-drone mask (m,) at the components' (m, 6) width."""
        out = np.empty((self.m, 6), dtype=bool)
        out[...] = rows[:, None]
        return out

    def _set_degrees(self, deg: FloatArray, key: bytes) -> None:
        """What depends only on l̄ (all > 0 here), computed when the degree vector changes (as bytes)."""
        self._deg_key = key
        dcol = np.asarray(deg, float)[:, None]
        # Nominal Jacobian Φ0 = [Ts·l̄ (x3), l̄ (x3)]
        self._phi0 = np.concatenate([np.repeat(self.dt * dcol, 3, axis=1), np.repeat(dcol, 3, axis=1)], axis=1)
        # λ / l̄ as a full (m, 3) array: the same quotients as lam / deg[:, None], without an
        # (m, 1) x (m, 3) broadcast in each of the two products that use it.
        self._lam3 = np.ascontiguousarray(np.broadcast_to(self.gains.lam / dcol, (self.m, 3)))
        gm = self.gains.learn_gate_m
        self._gate_thr = None if gm is None else (gm * np.asarray(deg, float)) ** 2

    # -- state for replay --------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        return {
            "estimator": self.estimator.snapshot(),
            "observer": self.observer.snapshot(),
            "surface": self.surface.snapshot(),
            "history": {k: getattr(self, k).copy() for k in _HISTORY},
            "delay": self._delay.snapshot(),
        }

    def restore(self, snap: dict[str, Any]) -> None:
        self.estimator.restore(snap["estimator"])
        self.observer.restore(snap["observer"])
        self.surface.restore(snap["surface"])
        for k in _HISTORY:
            setattr(self, k, np.array(snap["history"][k]).copy())
        self._delay.restore(snap["delay"])
        self._sync_flags()


_HISTORY = ("_have_prev", "_prev_motion", "_prev_ff", "_eps_f", "_prev_deg", "_u_prev", "_phi_prev", "_sat_prev")
