"""What the autopilot's estimator reports: the truth plus an estimate-error process, per vehicle.

An agent never sees its drone's true state: it flies on PX4's EKF2 output (GNSS, IMU, baro and
magnetometer fused). Measured on PX4 SITL's SIH quadrotor (docs/sitl.md, "The estimate"), that
output is wrong in ways white noise does not describe:

* the position wanders (0.1-0.3 m, correlation over seconds) as the filter follows GNSS noise;
* the velocity has its own error process (0.1-0.3 m/s), largely independent of the position's:
  the reported velocity is not the derivative of the reported position;
* almost all of the velocity error is slower than 0.1 Hz: a wandering bias of 0.1-0.3 m/s that
  the position does not share (the position stays anchored to GNSS).

Model (pure, seeded, vectorised over vehicles; one `step` per control sample):

    velocity error  e_v = scale ⊙ v_true + m + white,      m Gauss-Markov (σ_v, τ_v)
    position error  e_p = i + smooth( sqrt(1-c) n + sqrt(c) n_common ) + white
                    di/dt = β ⊙ m - i / τ_g                the estimator integrates its velocity
                                                           error, GNSS pulls it back over τ_g
                    n, n_common: Gauss-Markov (σ_p, τ_p), the rest of the GNSS wander; smooth: a
                    first-order filter of time `position_smoothing_s`

Measured on SIH, the leaky integral of the velocity error explains 85-97 % of the horizontal
position error's variance (τ_g = 1 s, β 0.7-0.9): the reported position moves with the reported
velocity and drifts back to GNSS, so from the drone's side its own estimate looks consistent while
the truth drifts away. A model without that link (position and velocity errors independent)
predicted twice the estimate-based formation error PX4 showed with the same gains.

`c` (`common_fraction`) is the share of the position error's variance that nearby receivers have in
common (real GNSS: satellites, atmosphere and ephemeris errors are shared over kilometres; SIH's
simulated receivers are independent). The stub and the batch simulator draw from the same model, so
what the agents fly on is the same in both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Axes = tuple[float, float, float]


@dataclass(frozen=True)
class EstimateParams:
    """One estimate-error process. Sigmas are stationary standard deviations per axis (N, E, D)."""

    position_sigma_m: Axes = (0.0, 0.0, 0.0)
    position_time_s: float = 2.0
    position_smoothing_s: float = 0.0
    common_fraction: float = 0.0
    velocity_sigma_mps: Axes = (0.0, 0.0, 0.0)
    velocity_time_s: float = 2.0
    velocity_scale: Axes = (0.0, 0.0, 0.0)
    """Systematic error: the estimate reads (1 + scale) times the true velocity, per axis."""
    position_from_velocity: Axes = (0.0, 0.0, 0.0)
    """β: how much of the velocity error the position estimate integrates, per axis."""
    position_pullback_s: float = 1.0
    """τ_g: the time over which GNSS pulls the integrated error back."""
    white_position_m: float = 0.0
    """Per-sample white noise on the position (sensor noise, quantisation)."""
    white_velocity_mps: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position_sigma_m", "velocity_sigma_mps", "velocity_scale", "position_from_velocity"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"{name} must be three finite numbers")
        if min(self.position_sigma_m) < 0 or min(self.velocity_sigma_mps) < 0:
            raise ValueError("sigmas must be >= 0")
        if min(self.velocity_scale) <= -1.0:
            raise ValueError("velocity_scale must be > -1 (an estimate that moves opposite to the vehicle)")
        for name in ("position_time_s", "velocity_time_s", "position_pullback_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0")
        for name in ("position_smoothing_s", "white_position_m", "white_velocity_mps"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0")
        if not 0.0 <= self.common_fraction <= 1.0:
            raise ValueError("common_fraction must be in [0, 1]")

    def updated(self, **changes: object) -> EstimateParams:
        return replace(self, **changes)  # type: ignore[arg-type]

    @property
    def is_perfect(self) -> bool:
        return (not any(self.position_sigma_m) and not any(self.velocity_sigma_mps) and not any(self.velocity_scale)
                and self.white_position_m == 0 and self.white_velocity_mps == 0)



ESTIMATE_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(EstimateParams))

PRESETS: dict[str, EstimateParams] = {
    # PX4 SITL (SIH quadrotor, EKF2 defaults, SIH's simulated GNSS): fitted to flights with the
    # vehicle's ground truth streamed beside its estimate (docs/sitl.md, "The estimate").
    "px4-sih": EstimateParams(velocity_sigma_mps=(0.16, 0.29, 0.17), velocity_time_s=3.8,
                              position_from_velocity=(0.55, 0.45, 0.9), position_pullback_s=1.5,
                              position_sigma_m=(0.043, 0.056, 0.14), position_time_s=2.3, position_smoothing_s=0.3,
                              white_position_m=0.004, white_velocity_mps=0.01),
    # A single-band GNSS receiver with EKF2, no RTK. Assumed values, not measured here: metre-level
    # absolute error that drifts over tens of seconds and is largely common to receivers metres
    # apart; good velocity.
    "gnss": EstimateParams(position_sigma_m=(0.6, 0.6, 1.0), position_time_s=30.0, position_smoothing_s=0.3,
                           common_fraction=0.8, velocity_sigma_mps=(0.05, 0.05, 0.08), velocity_time_s=2.0,
                           white_position_m=0.01, white_velocity_mps=0.02),
    # RTK fixed: centimetre error. Assumed values.
    "rtk": EstimateParams(position_sigma_m=(0.01, 0.01, 0.02), position_time_s=10.0, position_smoothing_s=0.1,
                          velocity_sigma_mps=(0.02, 0.02, 0.03), velocity_time_s=1.0,
                          white_position_m=0.003, white_velocity_mps=0.01),
    # Independent white noise on the truth: the project's earlier sensor model.
    "white": EstimateParams(white_position_m=0.01, white_velocity_mps=0.02),
    "perfect": EstimateParams(),
}


class EstimateErrors:
    """The estimate-error state of m vehicles, grouped into swarms that share their common part.

    `groups[i]` (0..G-1) names the swarm of vehicle i (the batch simulator stacks one swarm per
    seed); `seeds[g]` seeds swarm g's own random stream, so a swarm's errors do not depend on which
    other swarms share the batch. The common component is drawn once per swarm.
    """

    def __init__(self, params: Sequence[EstimateParams], dt: float, seeds: Sequence[int],
                 groups: Sequence[int] | np.ndarray | None = None) -> None:
        if not dt > 0:
            raise ValueError("dt must be > 0")
        self.params = list(params)
        self.m = len(self.params)
        self.dt = float(dt)
        self.groups = np.zeros(self.m, dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
        if self.groups.shape != (self.m,):
            raise ValueError("one group per vehicle")
        self._n_groups = int(self.groups.max()) + 1 if self.m else 0
        if len(seeds) != self._n_groups:
            raise ValueError("one seed per group")
        self._rngs = [np.random.default_rng([0xE57, int(s)]) for s in seeds]
        self._rows = [np.flatnonzero(self.groups == g) for g in range(self._n_groups)]
        ps = self.params

        def arr(name: str) -> FloatArray:
            return np.array([getattr(p, name) for p in ps], float).reshape(self.m, -1)

        def decay(times: FloatArray) -> FloatArray:
            return np.exp(-self.dt / times)

        self._a_p = decay(arr("position_time_s"))
        self._a_v = decay(arr("velocity_time_s"))
        sig_p, sig_v = arr("position_sigma_m"), arr("velocity_sigma_mps")
        c = arr("common_fraction")
        # Gauss-Markov x(k+1) = a x(k) + σ sqrt(1 - a²) w keeps the stationary std at σ.
        self._b_ind = sig_p * np.sqrt(1.0 - c) * np.sqrt(1.0 - self._a_p ** 2)
        self._b_com = sig_p * np.sqrt(c) * np.sqrt(1.0 - self._a_p ** 2)
        self._b_v = sig_v * np.sqrt(1.0 - self._a_v ** 2)
        smooth = arr("position_smoothing_s")
        self._alpha = np.where(smooth > 0, -np.expm1(-self.dt / np.maximum(smooth, 1e-12)), 1.0)
        self._scale = arr("velocity_scale")
        self._beta = arr("position_from_velocity")
        self._tau_g = arr("position_pullback_s")
        self._leak = np.exp(-self.dt / self._tau_g)
        self._white_p, self._white_v = arr("white_position_m"), arr("white_velocity_mps")
        self._perfect = all(p.is_perfect for p in ps)
        # Start in the stationary distribution, so a flight does not begin with a perfect estimate.
        r0, com0 = self._draw(6)
        self.n_ind = sig_p * np.sqrt(1.0 - c) * r0[:, 0:3]
        self.n_com = com0 * sig_p * np.sqrt(c)
        self.smoothed = self.n_ind + self.n_com
        self.m_v = sig_v * r0[:, 3:6]
        # The integrated part starts where a long-running flight would be, given its velocity error.
        self.integrated = self._beta * self.m_v * arr("position_pullback_s") * np.sqrt(
            1.0 / (1.0 + arr("position_pullback_s") / arr("velocity_time_s")))
        self.position_error = self.smoothed + self.integrated
        self.velocity_error = self.m_v.copy()

    def step(self, true_velocity: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Advance one sample; the (position, velocity) errors (m, 3) to add to the truth."""
        if self._perfect:
            self.position_error = np.zeros((self.m, 3))
            self.velocity_error = np.zeros((self.m, 3))
            return self.position_error, self.velocity_error
        r, com = self._draw(12)
        self.n_ind = self._a_p * self.n_ind + self._b_ind * r[:, 0:3]
        self.n_com = self._a_p * self.n_com + self._b_com * com
        self.smoothed += self._alpha * (self.n_ind + self.n_com - self.smoothed)
        self.m_v = self._a_v * self.m_v + self._b_v * r[:, 3:6]
        # Exact for a velocity error held over the step: i -> e^{-dt/τ_g} i + τ_g (1 - e^{-dt/τ_g}) β m.
        self.integrated = self._leak * self.integrated + (1.0 - self._leak) * self._tau_g * self._beta * self.m_v
        v = np.asarray(true_velocity, float).reshape(self.m, 3)
        self.position_error = self.integrated + self.smoothed + self._white_p * r[:, 6:9]
        self.velocity_error = self._scale * v + self.m_v + self._white_v * r[:, 9:12]
        return self.position_error, self.velocity_error

    def _draw(self, k: int) -> tuple[FloatArray, FloatArray]:
        """(m, k) independent standard normals, and (m, 3) drawn once per swarm (the same in every
        row of a swarm), each swarm from its own stream."""
        ind, com = np.empty((self.m, k)), np.empty((self.m, 3))
        for rng, rows in zip(self._rngs, self._rows, strict=True):
            com[rows] = rng.standard_normal(3)
            ind[rows] = rng.standard_normal((len(rows), k))
        return ind, com


def correlation_time(x: FloatArray, dt: float) -> float:
    """The lag at which x's autocorrelation first falls below 1/e (s); nan if it never does."""
    x = np.asarray(x, float) - np.mean(x)
    var = float(np.mean(x * x))
    if var <= 0:
        return math.nan
    for lag in range(1, len(x) // 2):
        if float(np.mean(x[:-lag] * x[lag:])) / var < math.exp(-1):
            return lag * dt
    return math.nan


def leaky_integral(x: FloatArray, dt: float, tau_s: float) -> FloatArray:
    """di/dt = x - i / τ along the first axis (the estimator's integrated velocity error)."""
    leak = math.exp(-dt / tau_s)
    out = np.empty_like(np.asarray(x, float))
    i = np.zeros(out.shape[1:])
    for k, v in enumerate(np.asarray(x, float)):
        i = leak * i + (1.0 - leak) * tau_s * v
        out[k] = i
    return out


PULLBACK_GRID_S = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)


def fit_estimate(dt: float, p_true: FloatArray, v_true: FloatArray, p_est: FloatArray, v_est: FloatArray,
                 smoothing_s: float = 0.3) -> EstimateParams:
    """The estimate-error model of a recording: truth and estimate resampled on one grid of step dt.

    Velocity: per-axis std of (estimate - truth), one correlation time (the median over axes).
    Position: its error (mean removed: the estimator's origin is not the truth's) regressed, per
    axis, on the leaky integral of the velocity error for each pull-back time of PULLBACK_GRID_S;
    the best τ_g and its β, and the residual's std and correlation time as the independent wander.
    The systematic scale and the common fraction stay zero: one vehicle cannot show them."""
    ep = np.asarray(p_est, float) - np.asarray(p_true, float)
    ep = ep - ep.mean(axis=0)
    ev = np.asarray(v_est, float) - np.asarray(v_true, float)

    def median_time(x: FloatArray) -> float:
        finite = [t for t in (correlation_time(x[:, c], dt) for c in range(3)) if math.isfinite(t)]
        return round(float(np.median(finite)), 2) if finite else 1.0

    best: tuple[float, float, FloatArray, FloatArray] | None = None
    for tau in PULLBACK_GRID_S:
        integ = leaky_integral(ev, dt, tau)
        beta = np.array([float(integ[:, c] @ ep[:, c]) / max(float(integ[:, c] @ integ[:, c]), 1e-12)
                         for c in range(3)])
        beta = np.clip(beta, 0.0, 3.0)
        resid = ep - beta * integ
        score = float((resid * resid).sum())
        if best is None or score < best[0]:
            best = (score, tau, beta, resid)
    assert best is not None
    _, tau_g, beta, resid = best
    return EstimateParams(position_sigma_m=tuple(round(float(s), 3) for s in resid.std(axis=0)),  # type: ignore[arg-type]
                          position_time_s=median_time(resid), position_smoothing_s=smoothing_s,
                          velocity_sigma_mps=tuple(round(float(s), 3) for s in ev.std(axis=0)),  # type: ignore[arg-type]
                          velocity_time_s=median_time(ev),
                          position_from_velocity=tuple(round(float(b), 2) for b in beta),  # type: ignore[arg-type]
                          position_pullback_s=tau_g)
