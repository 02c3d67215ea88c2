"""Identify a vehicle: fit the plant (sitl/plant.py) to a recorded response to velocity setpoints.

Why: gains are tuned on a plant model (sitl/tuning.py), and a model that is stiffer than the real
vehicle gives gains that oscillate on it. The remedy is the control engineer's: excite the real
loop, fit the model the tuner uses, tune on the fitted model.

What is fitted: PX4's velocity controller is known (its MPC_* parameters; PlantParams' defaults are
PX4's defaults, and `start` carries a vehicle's own), so the fit varies only what PX4's parameters do
not say — the airframe: the attitude response, the dead time from setpoint to controller, the drag,
and vertically the thrust response. `velocity_scale` is the estimate's systematic velocity error
(sitl/estimate.py): PX4 controls its estimate, so a vehicle whose estimate reads 0.6x the true speed
flies faster than commanded, and the fit must know it to explain the truth.

Pure: `excitation(t)` is the setpoint schedule to fly; `fit_plant(...)` takes arrays of what was sent
and what was measured and returns the best PlantParams with its residuals. The flight that records
the arrays is an adapter (agent/identify_flight.py, `ddsmc identify`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sitl.plant import PlantParams, PointMassPlant

FloatArray = NDArray[np.float64]

EXCITATION_S = 76.0
"""Length of the schedule: north steps, east steps, a two-axis multisine, vertical steps."""

HORIZONTAL_FIELDS = ("attitude_time_constant_s", "latency_s", "drag_per_s")
VERTICAL_FIELDS = ("thrust_time_constant_s",)
FIT_FIELDS = HORIZONTAL_FIELDS + VERTICAL_FIELDS
"""What the fit varies. Speed and tilt limits are not reached by the schedule."""

_BOUNDS = {"attitude_time_constant_s": (0.0, 0.6), "latency_s": (0.0, 0.4), "drag_per_s": (0.0, 2.5),
           "thrust_time_constant_s": (0.0, 0.4)}

_MULTISINE_N = ((0.2, 0.0), (0.5, 1.3), (1.1, 2.1))
_MULTISINE_E = ((0.3, 0.4), (0.7, 2.2), (1.5, 0.9))


def excitation(t: float) -> tuple[float, float, float]:
    """(north, east, down) velocity setpoint at t s into the schedule (m/s); zero outside it.

    North: steps of 1, 3 and -1 m/s (rise time and dead time in the rise, integrator and drag in the
    tail); east: 0.5 and -2 m/s; then both axes a three-tone multisine (0.2-1.5 Hz, the band the
    formation loop lives in, 0.35 m/s per tone, faded in and out); then down 1 m/s and up 1 m/s.
    Peak speed 3 m/s: fly it where ~10 m in every horizontal direction and 3 m of height are free.
    """
    if not 0.0 <= t < EXCITATION_S:
        return (0.0, 0.0, 0.0)
    n = e = d = 0.0
    for start, v in ((1.0, 1.0), (5.0, 0.0), (9.0, 3.0), (13.0, 0.0), (17.0, -1.0), (21.0, 0.0)):
        if t >= start:
            n = v
    for start, v in ((25.0, 0.5), (29.0, 0.0), (33.0, -2.0), (37.0, 0.0)):
        if t >= start:
            e = v
    if 41.0 <= t < 61.0:
        tau = t - 41.0
        ramp = min(1.0, tau, 20.0 - tau)
        n = ramp * 0.35 * sum(math.sin(2 * math.pi * f * tau + ph) for f, ph in _MULTISINE_N)
        e = ramp * 0.35 * sum(math.sin(2 * math.pi * f * tau + ph) for f, ph in _MULTISINE_E)
    for start, v in ((63.0, -1.0), (66.0, 0.0), (69.0, 1.0), (72.0, 0.0)):
        if t >= start:
            d = v
    return (n, e, d)


@dataclass
class PlantFit:
    params: PlantParams
    rms_mps: float
    """RMS of measured minus simulated horizontal velocity over the record."""
    rms_vertical_mps: float
    rms_start_mps: float
    """The same horizontal residual for the starting plant: how much the fit explains."""
    evaluated: int
    history: list[tuple[dict[str, float], float]] = field(default_factory=list)

    def as_dict(self) -> dict[str, float]:
        return {k: round(float(getattr(self.params, k)), 4) for k in FIT_FIELDS}


def simulate_response(candidates: Sequence[PlantParams], t_sp: FloatArray, sp: FloatArray, t_meas: FloatArray,
                      v0: FloatArray, physics_hz: float = 100.0,
                      velocity_scale: Sequence[float] = (0.0, 0.0, 0.0)) -> FloatArray:
    """True velocity of every candidate plant at the measurement times, shape (k, len(t_meas), 3).

    The setpoints act by zero-order hold from their send times; PX4 controls its estimate, which
    reads (1 + velocity_scale) times the true velocity."""
    dt = 1.0 / physics_hz
    k = len(candidates)
    plant = PointMassPlant(list(candidates), dt, velocity=np.tile(np.asarray(v0, float), (k, 1)))
    t0 = float(min(t_sp[0], t_meas[0]))
    n = math.ceil((float(t_meas[-1]) - t0) / dt) + 1
    grid = t0 + dt * np.arange(n)
    idx = np.clip(np.searchsorted(t_sp, grid, side="right") - 1, 0, len(t_sp) - 1)
    sp_grid = np.where((grid >= t_sp[0])[:, None], sp[idx], 0.0)
    scale = np.asarray(velocity_scale, float)[None, :]
    out = np.empty((k, n, 3))
    wind = np.zeros((k, 3))
    for j in range(n):
        plant.step(np.broadcast_to(sp_grid[j], (k, 3)), wind, velocity_error=scale * plant.velocity)
        out[:, j] = plant.velocity
    at = np.clip(np.round((t_meas - t0) / dt).astype(int), 0, n - 1)
    return out[:, at]


History = list[tuple[dict[str, float], float]]


def _grid_fit(names: Sequence[str], base: PlantParams, score: _Score, rounds: int) -> tuple[PlantParams, float, int,
                                                                                            History]:
    lo = np.array([_BOUNDS[f][0] for f in names])
    hi = np.array([_BOUNDS[f][1] for f in names])
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    best_x, best_r, evaluated = centre, math.inf, 0
    history: History = []
    for r in range(rounds + 1):
        pts = 7 if r == 0 else 5
        axes = [np.clip(np.linspace(c - h, c + h, pts), a, b) for c, h, a, b in zip(centre, half, lo, hi, strict=True)]
        xs = np.unique(np.array(list(itertools.product(*axes))), axis=0)
        cands = [base.updated(**dict(zip(names, map(float, x), strict=True))) for x in xs]
        res = score(cands)
        evaluated += len(cands)
        i = int(np.argmin(res))
        if res[i] < best_r:
            best_x, best_r = xs[i], float(res[i])
        history.append((dict(zip(names, map(float, best_x), strict=True)), best_r))
        centre, half = best_x, half / 2.5
    fitted = base.updated(**{f: round(float(v), 4) for f, v in zip(names, best_x, strict=True)})
    return fitted, best_r, evaluated, history


class _Score:
    def __init__(self, t_sp: FloatArray, sp: FloatArray, t_meas: FloatArray, v_meas: FloatArray, axes: slice,
                 physics_hz: float, velocity_scale: Sequence[float]) -> None:
        self.args = (t_sp, sp, t_meas, v_meas[0], physics_hz, velocity_scale)
        self.v_meas, self.axes = v_meas, axes

    def __call__(self, cands: list[PlantParams]) -> FloatArray:
        t_sp, sp, t_meas, v0, hz, scale = self.args
        sim = simulate_response(cands, t_sp, sp, t_meas, v0, hz, scale)
        d = sim[..., self.axes] - self.v_meas[None, :, self.axes]
        return np.sqrt(np.mean(d * d, axis=(1, 2)))


def fit_plant(t_sp: FloatArray, sp: FloatArray, t_meas: FloatArray, v_meas: FloatArray,
              start: PlantParams | None = None, physics_hz: float = 100.0, rounds: int = 4,
              velocity_scale: Sequence[float] = (0.0, 0.0, 0.0)) -> PlantFit:
    """Least-squares fit of FIT_FIELDS so the plant reproduces v_meas under setpoints sp.

    t_sp (n,), sp (n, 3): times and setpoints sent; t_meas (m,), v_meas (m, 3): times and measured
    velocity (the truth where the vehicle streams it, else its estimate), same clock. The horizontal
    fields first (a coarse grid over the bounds, then `rounds` of grids shrinking around the best
    point, each grid one vectorised simulation), then the vertical ones with those fixed.
    """
    t_sp, sp = np.asarray(t_sp, float), np.asarray(sp, float).reshape(-1, 3)
    t_meas, v_meas = np.asarray(t_meas, float), np.asarray(v_meas, float).reshape(-1, 3)
    if len(t_sp) < 2 or len(t_meas) < 10:
        raise ValueError("too few samples to fit a plant")
    if not (np.all(np.isfinite(sp)) and np.all(np.isfinite(v_meas)) and np.all(np.isfinite(t_sp))
            and np.all(np.isfinite(t_meas))):
        raise ValueError("non-finite samples: drop them before fitting")
    start = start or PlantParams()
    horizontal = _Score(t_sp, sp, t_meas, v_meas, slice(0, 2), physics_hz, velocity_scale)
    vertical = _Score(t_sp, sp, t_meas, v_meas, slice(2, 3), physics_hz, velocity_scale)
    rms_start = float(horizontal([start])[0])
    fitted, rms_h, n_h, hist_h = _grid_fit(HORIZONTAL_FIELDS, start, horizontal, rounds)
    fitted, rms_v, n_v, hist_v = _grid_fit(VERTICAL_FIELDS, fitted, vertical, rounds)
    return PlantFit(fitted, rms_h, rms_v, rms_start, n_h + n_v, hist_h + hist_v)


def velocity_scale_of(v_true: FloatArray, v_est: FloatArray) -> tuple[float, float, float]:
    """Per axis, the least-squares s in v_est = (1 + s) v_true + c: the estimate's systematic scale error."""
    out = []
    for c in range(3):
        x, y = v_true[:, c], v_est[:, c]
        a = np.column_stack([x, np.ones_like(x)])
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        out.append(round(float(coef[0]) - 1.0, 3) if np.ptp(x) > 0.2 else 0.0)
    return (out[0], out[1], out[2])
