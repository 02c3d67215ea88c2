"""Formation metrics shared by the batch simulator, the full-stack demo and replay.

One definition, so the three can never disagree about what "formation error" means (agent/formation.py,
re-exported here as `formation_error`; the views and replay use the same function):

    error(t) = mean over followers of |p_i(t) - p_0(t) - d_i(t)|      (true states, metres)

* error_at_s[T]     mean over seeds of error at the sample nearest T seconds;
* settle_time_s     first t from which error stays < 0.1 m until the first event (gust, plant
                    change, formation change) or the end; None if it never does;
* steady_error_m    mean of error over t >= 15 s;
* peak_gust_error_m max error from the first gust's start to 10 s after it (None without gusts);
* reconverge_time_s per formation change: time from the change until error stays < 0.1 m up to
                    the next event or the end (None if it does not);
* diverged          any non-finite state or error above 50 m.

Top-level figures are computed on the seed-mean error curve; `per_seed` has each seed's own.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agent.formation import formation_error as formation_error  # the one definition, re-exported

FloatArray = NDArray[np.float64]

ERROR_TIMES_S: tuple[int, ...] = (2, 5, 10, 30, 50, 70)
SETTLE_THRESHOLD_M = 0.1
STEADY_FROM_S = 15.0
DIVERGED_M = 50.0
GUST_WINDOW_S = 10.0


def _stays_below_from(t: FloatArray, err: FloatArray, start: float, end: float) -> float | None:
    """First time >= start from which err < threshold holds until `end` (exclusive)."""
    window = (t >= start) & (t < end)
    idx = np.flatnonzero(window)
    if idx.size == 0:
        return None
    below = err[idx] < SETTLE_THRESHOLD_M
    if not below[-1]:
        return None
    above = np.flatnonzero(~below)
    first = idx[0] if above.size == 0 else idx[above[-1] + 1]
    return float(t[first])


def curve_metrics(t: FloatArray, err: FloatArray, events: Sequence[float], formation_changes: Sequence[float],
                  gust_times: Sequence[float], duration_s: float) -> dict[str, Any]:
    finite = bool(np.all(np.isfinite(err)))
    diverged = (not finite) or bool(np.nanmax(err) > DIVERGED_M)
    err_f = np.where(np.isfinite(err), err, np.inf)
    at: dict[str, float | None] = {}
    for T in ERROR_TIMES_S:
        if t[-1] + 1e-9 >= T:
            at[str(T)] = float(err_f[int(np.argmin(np.abs(t - T)))])
        else:
            at[str(T)] = None
    first_event = min([e for e in events if e > 0], default=duration_s + 1.0)
    settle = _stays_below_from(t, err_f, 0.0, first_event)
    steady_mask = t >= STEADY_FROM_S
    steady = float(np.mean(err_f[steady_mask])) if steady_mask.any() else None
    peak_gust = None
    if gust_times:
        g = min(gust_times)
        w = (t >= g) & (t <= g + GUST_WINDOW_S)
        peak_gust = float(np.max(err_f[w])) if w.any() else None
    reconverge: list[float | None] = []
    later_events = sorted(events)
    for tc in formation_changes:
        nxt = min([e for e in later_events if e > tc + 1e-9], default=duration_s + 1.0)
        t_ok = _stays_below_from(t, err_f, tc, nxt)
        reconverge.append(None if t_ok is None else t_ok - tc)
    return {"error_at_s": at, "settle_time_s": settle, "steady_error_m": steady,
            "peak_gust_error_m": peak_gust, "reconverge_time_s": reconverge, "diverged": diverged}


def flight_metrics(t: FloatArray, errors: FloatArray, seeds: Sequence[int], events: Sequence[float],
                   formation_changes: Sequence[float], gust_times: Sequence[float],
                   duration_s: float) -> dict[str, Any]:
    """metrics.json content from per-seed error curves errors (S, N) sampled at times t (N,)."""
    errors = np.atleast_2d(errors)
    mean_curve = errors.mean(axis=0)
    out = curve_metrics(t, mean_curve, events, formation_changes, gust_times, duration_s)
    out["per_seed"] = {
        str(s): curve_metrics(t, errors[k], events, formation_changes, gust_times, duration_s)
        for k, s in enumerate(seeds)
    }
    out["diverged"] = bool(out["diverged"] or any(v["diverged"] for v in out["per_seed"].values()))
    return out
