"""Formation metrics shared by the batch simulator, the full-stack demo and replay.

One definition, so the three can never disagree about what "formation error" means (agent/formation.py,
re-exported here as `formation_error`; the views and replay use the same function):

    error(t) = mean over followers of |p_i(t) - p_0(t) - d_i(t)|      (true states, metres)

* error_at_s[T]     mean over seeds of error at the sample nearest T seconds;
* settle_time_s     first t from which error stays < 0.1 m until the first event (gust, plant
                    change, formation change) or the end; None if it never does. Judged on the
                    error averaged over SETTLE_SMOOTHING_S (centred): on PX4's estimate a drone's
                    error wanders by centimetres within a second, and one such excursion above
                    0.1 m is not a formation that failed to settle;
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
SETTLE_SMOOTHING_S = 1.0
STEADY_FROM_S = 15.0
DIVERGED_M = 50.0
GUST_WINDOW_S = 10.0
AFTER_GUST_S: tuple[int, ...] = (4,)
"""Seconds after each flight's own gust at which the error is also sampled: the paper's t = 30 s is
4 s after its gust at 26 s, and report seeds move the gust by up to ±2 s (Scenario.variation), so a
fixed t = 30 s samples one seed 2 s and another 6 s after its gust."""


def smoothed(t: FloatArray, err: FloatArray, span_s: float = SETTLE_SMOOTHING_S) -> FloatArray:
    """Centred moving average over span_s (shorter at the ends); non-finite values stay non-finite."""
    if len(t) < 2 or span_s <= 0:
        return err
    dt = float(t[1] - t[0])
    k = min(len(err), max(1, round(span_s / dt)))
    if k <= 1:
        return err
    kernel = np.ones(k)
    num = np.convolve(np.where(np.isfinite(err), err, 0.0), kernel, mode="same")
    den = np.convolve(np.ones_like(err), kernel, mode="same")
    out = num / den
    return np.where(np.isfinite(err), out, err)


def stays_below_from(t: FloatArray, err: FloatArray, start: float, end: float,
                      threshold: float = SETTLE_THRESHOLD_M) -> float | None:
    """First time >= start from which the smoothed err < threshold holds until `end` (exclusive)."""
    window = (t >= start) & (t < end)
    idx = np.flatnonzero(window)
    if idx.size == 0:
        return None
    # Smoothed within the window only: an event after `end` must not leak back into it.
    below = smoothed(t[idx], err[idx]) < threshold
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
    settle = stays_below_from(t, err_f, 0.0, first_event)
    steady_mask = t >= STEADY_FROM_S
    steady = float(np.mean(err_f[steady_mask])) if steady_mask.any() else None
    peak_gust = None
    after_gust: dict[str, float | None] = {str(d): None for d in AFTER_GUST_S}
    if gust_times:
        g = min(gust_times)
        w = (t >= g) & (t <= g + GUST_WINDOW_S)
        peak_gust = float(np.max(err_f[w])) if w.any() else None
        for d in AFTER_GUST_S:
            if t[-1] + 1e-9 >= g + d:
                after_gust[str(d)] = float(err_f[int(np.argmin(np.abs(t - (g + d))))])
    reconverge: list[float | None] = []
    later_events = sorted(events)
    for tc in formation_changes:
        nxt = min([e for e in later_events if e > tc + 1e-9], default=duration_s + 1.0)
        t_ok = stays_below_from(t, err_f, tc, nxt)
        reconverge.append(None if t_ok is None else t_ok - tc)
    return {"error_at_s": at, "settle_time_s": settle, "steady_error_m": steady,
            "peak_gust_error_m": peak_gust, "error_after_gust_s": after_gust, "reconverge_time_s": reconverge,
            "diverged": diverged}


def flight_metrics(t: FloatArray, errors: FloatArray, seeds: Sequence[int], events: Sequence[float],
                   formation_changes: Sequence[float], gust_times: Sequence[float],
                   duration_s: float, seed_events: Sequence[tuple[Sequence[float], Sequence[float]]] | None = None
                   ) -> dict[str, Any]:
    """metrics.json content from per-seed error curves errors (S, N) sampled at times t (N,).

    `seed_events`: per seed its own (events, gust times) where seeds vary them (Scenario.variation);
    the seed-mean curve is judged on the scenario's nominal ones. `spread` holds, for each scalar
    metric, the mean and standard deviation over the seeds' own values."""
    errors = np.atleast_2d(errors)
    mean_curve = errors.mean(axis=0)
    out = curve_metrics(t, mean_curve, events, formation_changes, gust_times, duration_s)
    out["per_seed"] = {}
    for k, s in enumerate(seeds):
        ev, gu = seed_events[k] if seed_events is not None else (events, gust_times)
        out["per_seed"][str(s)] = curve_metrics(t, errors[k], ev, formation_changes, gu, duration_s)
    out["diverged"] = bool(out["diverged"] or any(v["diverged"] for v in out["per_seed"].values()))
    # Each seed sampled after its own gust, then averaged: the seed-mean curve would blur the gusts.
    for d, v in out["error_after_gust_s"].items():
        vals = [p["error_after_gust_s"][d] for p in out["per_seed"].values()]
        if v is not None and all(x is not None for x in vals):
            out["error_after_gust_s"][d] = float(np.mean(vals))
    spread: dict[str, list[float] | None] = {}
    for key in ("steady_error_m", "settle_time_s", "peak_gust_error_m"):
        vals = [v[key] for v in out["per_seed"].values()]
        finite = [float(x) for x in vals if x is not None and np.isfinite(x)]
        spread[key] = [float(np.mean(finite)), float(np.std(finite))] if len(finite) == len(vals) and vals else None
    out["spread"] = spread
    return out
