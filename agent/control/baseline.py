"""The model-based comparison law: consensus PD with velocity and acceleration feed-forward, and
("baseline+I") the same integral path DDSMC has.

    v_i = ε_i / l̄_i  +  τ_nom · â_i  -  (kp ξ_p,i + kv ξ_q,i) / l̄_i  [-  d̂_i]
    â_i = Δε_i / (Ts l̄_i), low-passed over accel_filter_s

The neighbours' mean velocity is fed forward; the nominal model (a first-order velocity loop with
time constant τ_nom) adds the lead τ_nom·â that makes the drone's *actual* velocity follow the
neighbours' accelerating velocity. The acceleration is low-passed: raw, Δε/Ts is mostly
velocity-sensor noise divided by Ts, and an earlier version of this baseline that fed it through
unfiltered lost 15-30 % of its tuning objective to that noise (a straw man, now fixed).

h_i = 0 is the model-based law of the comparison. With h_i > 0 ("baseline+I") the PD gets integral
action with every protection DDSMC's integral path has, because it *is* that path: DDSMC's
disturbance observer (agent/control/observer.py: second-order ESO, |d̂| <= i_limit) on the same
data model of the position row, y = (Δ(ξ_p + ξ_d) + Ts ε(k-1)) / (Ts l̄) against the setpoint sent
through the same input lag (i_lag_s) and dead time (i_delay_s); it learns only inside the same
dead zone on the tracking error (|ξ_p|/l̄ < i_gate_m) and not after a saturated command, and its
lag state advances outside it. Its gain h_i is searched over DDSMC's h range (sitl/tuning.py). The
difference left between DDSMC and baseline+I is what DDSMC's own parts buy: Φ̂, the λ term, K2.
(The integrator on ξ_p this replaces had none of those protections: its tuned ki = 0.01 was an
integral time of ~1300 s, off in all but name.)
kp, kv (and h_i, i_gate_m) are tuned with the same procedure and budget as DDSMC (sitl/tuning.py).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from agent.control.delay import InputDelay
from agent.control.law import BoolArray, CommandLimits, FloatArray, LawInputs, LawOutput, finite_rows
from agent.control.observer import ExtendedStateObserver, ObserverGains


@dataclass(frozen=True)
class BaselineGains:
    """User-facing gains (scenario `controller.gains` for `type: baseline`)."""

    # Defaults tuned on configs/experiments/tuning.yaml by `python -m sitl.tuning`, same budget as DDSMC.
    kp: float = 4.9823      # 1/s
    kv: float = 2.8251      # dimensionless velocity-error feedback
    tau_nominal_s: float = 0.25
    accel_filter_s: float = 0.2  # s, low-pass on the neighbours' acceleration (raw Δε/Ts is mostly sensor noise)
    # integral path (0: the pure PD): DDSMC's observer, gate, freeze and input model
    h_i: float = 0.0            # per-step observer gain (DDSMC's h_p)
    i_gate_m: float | None = 1.0  # m: learns only while |ξ_p|/l̄ is below this (None: always)
    i_lag_s: float = 0.55       # s, input lag of its data model (DDSMC's eso_lag_s)
    i_delay_s: float = 0.16     # s, dead time of its data model (DDSMC's model_delay_s)
    i_limit: float = 5.0        # m/s, bound on |d̂| (DDSMC's eso_limit)

    @classmethod
    def from_mapping(cls, values: dict[str, Any] | None) -> BaselineGains:
        """Build from a scenario's `gains:` mapping; an unknown name raises with the valid ones."""
        values = dict(values or {})
        if "ki" in values:
            if values["ki"] != 0:
                raise ValueError("baseline gain ki (an unprotected integrator on ξ_p) is retired: the integral "
                                 "path is h_i, i_gate_m, i_lag_s, i_delay_s, i_limit (agent/control/baseline.py)")
            del values["ki"]
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown baseline gains {unknown}; valid: {sorted(names)}")
        return replace(cls(), **values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# "baseline+I": the same law with the integral path, tuned by the same procedure (bench/tuning.json).
BASELINE_I_GAINS: dict[str, float] = {"kp": 6.4612, "kv": 3.0808, "h_i": 0.0283, "i_gate_m": 1.2968}


class ConsensusPD:
    """The model-based comparison law for m drones; same lifecycle and outputs as DDSMC."""

    name = "baseline"

    def __init__(self, gains: BaselineGains, m: int, dt: float, limits: CommandLimits | None = None) -> None:
        self.gains = gains
        self.m = m
        self.dt = dt
        self.limits = limits or CommandLimits()
        g = gains
        self.integral = g.h_i > 0
        self.observer = ExtendedStateObserver(ObserverGains(h_p=g.h_i, h_q=0.0, limit=g.i_limit, lag_s=g.i_lag_s),
                                              m, dt)
        self._delay = InputDelay(round(g.i_delay_s / dt), m)
        self.reset()

    def reset(self) -> None:
        self._prev_eps = np.zeros((self.m, 3))
        self._have_prev = np.zeros((self.m, 1), dtype=bool)
        self._accel = np.zeros((self.m, 3))
        self.observer.reset()
        self._reset_model_history()

    def reset_history(self) -> None:
        self._have_prev[:] = False
        self._reset_model_history()

    def _reset_model_history(self) -> None:
        m = self.m
        self._prev_motion = np.zeros((m, 3))
        self._prev_deg = np.zeros(m)
        self._u_prev = np.zeros((m, 6))
        self._sat_prev = np.zeros((m, 1), dtype=bool)
        self._delay.reset()

    def step(self, inputs: LawInputs) -> LawOutput:
        g, dt = self.gains, self.dt
        ok = finite_rows(inputs.xi_p, inputs.xi_q, inputs.eps, inputs.deg, inputs.xi_d) & (inputs.deg > 0)
        okc = ok[:, None]
        deg = np.where(ok, inputs.deg, 1.0)[:, None]
        xi_p = np.where(okc, inputs.xi_p, 0.0)
        xi_q = np.where(okc, inputs.xi_q, 0.0)
        eps = np.where(okc, inputs.eps, 0.0)
        raw_accel = np.where(self._have_prev & okc, (eps - self._prev_eps) / dt, 0.0)
        alpha = 1.0 if g.accel_filter_s <= 0 else dt / (g.accel_filter_s + dt)
        self._accel = np.where(okc, self._accel + alpha * (raw_accel - self._accel), self._accel)
        v = (eps + g.tau_nominal_s * self._accel - g.kp * xi_p - g.kv * xi_q) / deg
        if self.integral:
            motion = xi_p + np.where(okc, inputs.xi_d, 0.0)
            self._learn(motion, xi_p, deg, okc)
            v = v - self.observer.d_hat[:, :3]
        v = np.where(okc, v, 0.0)
        command, saturated = self.limits.apply(v)
        diagnostics: dict[str, FloatArray] = {"xi": np.concatenate([xi_p, xi_q], axis=1)}
        if self.integral:
            restart = okc & ~self._have_prev
            u = np.zeros((self.m, 6))
            u[:, :3] = command
            self._u_prev = np.where(okc, self._delay.push(u, restart), self._u_prev)
            self._prev_motion = np.where(okc, motion, self._prev_motion)
            self._prev_deg = np.where(ok, deg[:, 0], self._prev_deg)
            self._sat_prev = saturated[:, None].copy()
            diagnostics["d_hat"] = self.observer.d_hat
            diagnostics["d_hat_clamped"] = self.observer.clamped()
        self._prev_eps = np.where(okc, eps, self._prev_eps)
        self._have_prev = okc.copy()
        return LawOutput(command=command, valid=ok, saturated=saturated, diagnostics=diagnostics)

    def _learn(self, motion: FloatArray, xi_p: FloatArray, deg: FloatArray, okc: BoolArray) -> None:
        """One observer update on DDSMC's position-row data model, masked as DDSMC masks it."""
        hist = self._have_prev & okc & (deg == self._prev_deg[:, None])
        if not hist.any():
            return
        y = np.zeros((self.m, 6))
        y[:, :3] = (motion - self._prev_motion + self.dt * self._prev_eps) / (self.dt * deg)
        learn = hist & ~self._sat_prev
        if self.gains.i_gate_m is not None:
            learn &= (np.einsum("ij,ij->i", xi_p, xi_p) < (self.gains.i_gate_m * deg[:, 0]) ** 2)[:, None]
        wide = (self.m, 6)
        self.observer.update(y, self._u_prev, np.ones(wide), np.broadcast_to(learn, wide).copy(),
                             np.broadcast_to(hist, wide).copy())

    def snapshot(self) -> dict[str, Any]:
        return {"prev_eps": self._prev_eps.copy(), "have_prev": self._have_prev.copy(),
                "accel": self._accel.copy(), "observer": self.observer.snapshot(),
                "prev_motion": self._prev_motion.copy(), "prev_deg": self._prev_deg.copy(),
                "u_prev": self._u_prev.copy(), "sat_prev": self._sat_prev.copy(), "delay": self._delay.snapshot()}

    def restore(self, snap: dict[str, Any]) -> None:
        self._prev_eps = np.array(snap["prev_eps"], float)
        self._have_prev = np.array(snap["have_prev"], bool)
        self._accel = np.array(snap["accel"], float)
        if "observer" not in snap:  # a flight log from before the integral path: the pure PD's state
            return
        self.observer.restore(snap["observer"])
        self._prev_motion = np.array(snap["prev_motion"], float)
        self._prev_deg = np.array(snap["prev_deg"], float)
        self._u_prev = np.array(snap["u_prev"], float)
        self._sat_prev = np.array(snap["sat_prev"], bool)
        self._delay.restore(snap["delay"])
