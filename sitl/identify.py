"""Identify a vehicle's velocity loop: fit the point-mass plant to a recorded velocity response.

Why: the DDSMC gains are tuned on a plant model (sitl/tuning.py). Against a vehicle whose
velocity loop is much slower or more delayed than that model (real PX4 with its default
MPC_XY_VEL_* gains is: ~0.5 s time constant and ~0.15 s dead time against the nominal 0.25 s /
0.02 s), gains tuned on the nominal model oscillate. The remedy a control engineer uses is the
one here: excite the real loop, fit the model the tuner uses, tune on the fitted model.

Pure: `excitation(t)` is the setpoint schedule to fly, `fit_plant(...)` takes arrays of what was
sent and what was measured and returns the best PlantParams with its residual. The flight that
records the arrays is an adapter (sitl/identify_flight.py, `ddsmc sitl identify`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sitl.plant import PlantParams, PointMassPlant

FloatArray = NDArray[np.float64]

EXCITATION_S = 24.0
"""Length of the schedule: steps of two sizes and signs, then a three-tone multisine."""

FIT_FIELDS = ("velocity_time_constant_s", "velocity_integral_gain", "drag_per_s", "latency_s")
"""What the fit varies. Speed and acceleration limits are not excited by a <= 1 m/s schedule."""

_BOUNDS = {"velocity_time_constant_s": (0.08, 1.5), "velocity_integral_gain": (0.0, 4.0),
           "drag_per_s": (0.0, 2.0), "latency_s": (0.0, 0.4)}


def excitation(t: float) -> tuple[float, float]:
    """(north, east) velocity setpoint at t s into the schedule (m/s); zero outside it.

    North gets steps (0.5, 1.0, -1.0 m/s, each followed by a stop): the time constant and dead
    time show in the rise, the integrator and drag in the tail. East gets a multisine at 0.2, 0.5
    and 1.1 Hz (the band the formation loop lives in) with 0.35 m/s per tone.
    """
    if not 0.0 <= t < EXCITATION_S:
        return (0.0, 0.0)
    steps = ((1.0, 0.5), (4.0, 0.0), (7.0, 1.0), (10.0, 0.0), (13.0, -1.0), (16.0, 0.0))
    north = 0.0
    for start, value in steps:
        if t >= start:
            north = value
    east = 0.0
    if 2.0 <= t < 22.0:
        tau = t - 2.0
        ramp = min(1.0, tau / 1.0, (20.0 - tau) / 1.0)  # fade in and out: no step on the east axis
        east = ramp * 0.35 * sum(math.sin(2 * math.pi * f * tau + ph)
                                 for f, ph in ((0.2, 0.0), (0.5, 1.3), (1.1, 2.1)))
    return (north, east)


@dataclass
class PlantFit:
    params: PlantParams
    rms_mps: float
    """RMS of measured minus simulated horizontal velocity over the fitted window."""
    rms_nominal_mps: float
    """The same residual for the starting (nominal) plant: how much the fit explains."""
    evaluated: int
    history: list[tuple[dict[str, float], float]] = field(default_factory=list)

    def as_dict(self) -> dict[str, float]:
        return {k: round(float(getattr(self.params, k)), 4) for k in FIT_FIELDS}


def _simulate(candidates: list[PlantParams], t_sp: FloatArray, sp: FloatArray, t_meas: FloatArray,
              v0: FloatArray, physics_hz: float) -> FloatArray:
    """Velocity of every candidate plant at the measurement times, shape (k, len(t_meas), 2)."""
    dt = 1.0 / physics_hz
    k = len(candidates)
    plant = PointMassPlant(candidates, dt, velocity=np.tile(np.append(v0, 0.0), (k, 1)))
    t0 = float(min(t_sp[0], t_meas[0]))
    n = math.ceil((float(t_meas[-1]) - t0) / dt) + 1
    grid = t0 + dt * np.arange(n)
    # Zero-order hold of what was sent (the vehicle acts on the latest setpoint it received).
    idx = np.clip(np.searchsorted(t_sp, grid, side="right") - 1, 0, len(t_sp) - 1)
    sp_grid = np.where((grid >= t_sp[0])[:, None], sp[idx], 0.0)
    out = np.empty((k, n, 2))
    cmd = np.zeros((k, 3))
    for j in range(n):
        cmd[:, :2] = sp_grid[j]
        plant.step(cmd, np.zeros((k, 3)))
        out[:, j] = plant.velocity[:, :2]
    at = np.clip(np.round((t_meas - t0) / dt).astype(int), 0, n - 1)
    return out[:, at]


def fit_plant(t_sp: FloatArray, sp: FloatArray, t_meas: FloatArray, v_meas: FloatArray,
              start: PlantParams | None = None, physics_hz: float = 100.0, rounds: int = 4) -> PlantFit:
    """Least-squares fit of FIT_FIELDS so PointMassPlant reproduces v_meas under setpoints sp.

    t_sp (n,), sp (n, 2): times and horizontal setpoints sent; t_meas (m,), v_meas (m, 2): times and
    measured horizontal velocity (same clock). Coarse grid over the bounds, then `rounds` of grids
    shrinking around the best point; every grid is one vectorised simulation (PointMassPlant
    holds one vehicle per candidate), so a fit is a few seconds however many candidates.
    """
    t_sp, sp = np.asarray(t_sp, float), np.asarray(sp, float).reshape(-1, 2)
    t_meas, v_meas = np.asarray(t_meas, float), np.asarray(v_meas, float).reshape(-1, 2)
    if len(t_sp) < 2 or len(t_meas) < 10:
        raise ValueError("too few samples to fit a plant")
    if not (np.all(np.isfinite(sp)) and np.all(np.isfinite(v_meas))):
        raise ValueError("non-finite samples: drop them before fitting")
    start = start or PlantParams()
    # Large limits: the schedule must not hit them, and the fit must not explain data with them.
    base = start.updated(max_acceleration_mps2=20.0, max_speed_mps=20.0, max_jerk_mps3=None)
    v0 = v_meas[0]

    def residuals(cands: list[PlantParams]) -> FloatArray:
        sim = _simulate(cands, t_sp, sp, t_meas, v0, physics_hz)
        return np.sqrt(np.mean((sim - v_meas[None]) ** 2, axis=(1, 2)))

    rms_nominal = float(residuals([base])[0])
    lo = np.array([_BOUNDS[f][0] for f in FIT_FIELDS])
    hi = np.array([_BOUNDS[f][1] for f in FIT_FIELDS])
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    best_x, best_r, evaluated = centre, math.inf, 0
    history: list[tuple[dict[str, float], float]] = []
    for r in range(rounds + 1):
        pts = 7 if r == 0 else 5
        axes = [np.clip(np.linspace(c - h, c + h, pts), a, b) for c, h, a, b in zip(centre, half, lo, hi, strict=True)]
        xs = np.unique(np.array(list(itertools.product(*axes))), axis=0)
        cands = [base.updated(**dict(zip(FIT_FIELDS, map(float, x), strict=True))) for x in xs]
        res = residuals(cands)
        evaluated += len(cands)
        i = int(np.argmin(res))
        if res[i] < best_r:
            best_x, best_r = xs[i], float(res[i])
        history.append((dict(zip(FIT_FIELDS, map(float, best_x), strict=True)), best_r))
        centre, half = best_x, half / 2.5
    fitted = start.updated(**{f: round(float(v), 4) for f, v in zip(FIT_FIELDS, best_x, strict=True)})
    return PlantFit(fitted, best_r, rms_nominal, evaluated, history)
