"""The model-based comparison law: consensus PD with velocity and acceleration feed-forward.

    v_i = ε_i / l̄_i  +  τ_nom · â_i  -  (kp ξ_p,i + kv ξ_q,i) / l̄_i  [-  ki Σ ξ_p,i Ts / l̄_i]
    â_i = Δε_i / (Ts l̄_i), low-passed over accel_filter_s

The neighbours' mean velocity is fed forward; the nominal model (a first-order velocity loop with
time constant τ_nom) adds the lead τ_nom·â that makes the drone's *actual* velocity follow the
neighbours' accelerating velocity. The acceleration is low-passed: raw, Δε/Ts is mostly
velocity-sensor noise divided by Ts, and an earlier version of this baseline that fed it through
unfiltered lost 15-30 % of its tuning objective to that noise (a straw man, now fixed).
kp, kv are tuned on the nominal plant with the same procedure and budget as DDSMC (sitl/tuning.py).
ki = 0 is the model-based law of the comparison; a nonzero ki (reported as "baseline+I") shows
how much of DDSMC's advantage plain integral action would give, for honesty.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from agent.control.law import CommandLimits, LawInputs, LawOutput, finite_rows


@dataclass(frozen=True)
class BaselineGains:
    # Defaults tuned on configs/experiments/tuning.yaml by `python -m sitl.tuning`, same budget as DDSMC.
    kp: float = 7.046       # 1/s
    kv: float = 3.3596      # dimensionless velocity-error feedback
    ki: float = 0.0        # 1/s^2 integral on ξ_p (0: pure PD)
    tau_nominal_s: float = 0.25
    accel_filter_s: float = 0.2  # s, low-pass on the neighbours' acceleration (raw Δε/Ts is mostly sensor noise)
    i_limit: float = 2.0   # m/s, anti-windup bound on the integral's velocity contribution

    @classmethod
    def from_mapping(cls, values: dict[str, Any] | None) -> BaselineGains:
        values = dict(values or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown baseline gains {unknown}; valid: {sorted(names)}")
        return replace(cls(), **values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# "baseline+I": the same law with integral action, tuned by the same procedure (bench/tuning.json).
BASELINE_I_GAINS: dict[str, float] = {"kp": 6.4612, "kv": 3.3596, "ki": 0.6484}


class ConsensusPD:
    """The model-based comparison law for m drones; same lifecycle and outputs as DDSMC."""

    name = "baseline"

    def __init__(self, gains: BaselineGains, m: int, dt: float, limits: CommandLimits | None = None) -> None:
        self.gains = gains
        self.m = m
        self.dt = dt
        self.limits = limits or CommandLimits()
        self.reset()

    def reset(self) -> None:
        self._prev_eps = np.zeros((self.m, 3))
        self._have_prev = np.zeros((self.m, 1), dtype=bool)
        self._integral = np.zeros((self.m, 3))
        self._accel = np.zeros((self.m, 3))

    def reset_history(self) -> None:
        self._have_prev[:] = False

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
        if g.ki:
            v = v + self._integral
        v = np.where(okc, v, 0.0)
        command, saturated = self.limits.apply(v)
        if g.ki:
            grow = np.where(okc & ~saturated[:, None], -g.ki * xi_p * dt / deg, 0.0)
            self._integral = np.clip(self._integral + grow, -g.i_limit, g.i_limit)
        self._prev_eps = np.where(okc, eps, self._prev_eps)
        self._have_prev = okc.copy()
        return LawOutput(command=command, valid=ok, saturated=saturated,
                         diagnostics={"xi": np.concatenate([xi_p, xi_q], axis=1)})

    def snapshot(self) -> dict[str, Any]:
        return {"prev_eps": self._prev_eps.copy(), "have_prev": self._have_prev.copy(),
                "integral": self._integral.copy(), "accel": self._accel.copy()}

    def restore(self, snap: dict[str, Any]) -> None:
        self._prev_eps = snap["prev_eps"].copy()
        self._have_prev = snap["have_prev"].copy()
        self._integral = snap["integral"].copy()
        self._accel = snap["accel"].copy()
