"""The batch simulator's outputs are pinned: a change that moves a trajectory is a decision, not an accident.

Speed and structure work on sitl/ (and the laws in agent/control) must not change what a flight
does: reported results (tables, tuning, the paper report) were produced with these numbers. Each
case runs a short simulate() and compares a fingerprint of every array and metric it returns (size,
sum, sum of |x|, sum of x², first, middle and last element) with the recorded one to 1e-9 relative:
exact on one host, and blind only to the last-bit differences of NumPy's transcendental kernels
between CPU families (measured: AVX-512 and AVX2 hosts differ there), which a bit-level digest
could not tell from a real change.

Two kinds of case:
* `STUB_FINGERPRINTS` fly a fixed, local consensus law (monkeypatched in for make_law), so they
  pin the plant, wind, estimate errors and loop bookkeeping of sitl/ alone;
* `LAW_FINGERPRINTS` fly the real ddsmc / baseline / mfac laws, so they also pin agent/control.
Both fail, never skip, when the code changes what a flight does. When a change is meant to (a new
model, a fixed law), regenerate with `.venv/bin/python tests/sim/test_batch_identical.py` and say
in the commit what moved and why.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import sitl.batch
from agent.control.law import CommandLimits, LawInputs, LawOutput
from sitl.batch import BatchResult, simulate
from sitl.scenario import Scenario, parse_scenario

_DRONES = [
    {"id": 1, "offset_m": [0.0, -2.0, 0.0], "start_m": [2.2, -4.4, 0.6], "sees_leader": True},
    {"id": 2, "offset_m": [-1.2, -4.0, 0.0], "start_m": [-3.6, -5.8, -0.5], "neighbours": [1]},
    {"id": 3, "offset_m": [1.2, -4.0, 0.0], "start_m": [3.8, -2.4, 0.4], "neighbours": [1]},
    {"id": 4, "offset_m": [-2.4, -6.0, 0.0], "start_m": [-1.0, -8.8, -0.6], "neighbours": [2]},
    {"id": 5, "offset_m": [2.4, -6.0, 0.0], "start_m": [4.9, -7.6, 0.5], "neighbours": [3, 2]},
]
_PLANT: dict[str, Any] = {}  # PX4's default plant


def _scenarios() -> dict[str, Scenario]:
    """Short flights that between them exercise every branch of the loop, the plant and the wind."""
    gusty = {
        "name": "gusty", "duration_s": 4.0, "rate_hz": 50, "seeds": [3, 4, 5],
        "leader": {"trajectory": {"type": "circle", "radius_m": 20, "speed_mps": 1.0, "altitude_m": 10}},
        "drones": _DRONES, "plant": _PLANT, "estimate": {"preset": "px4-sih"},
        "wind": {"mean_mps": 2, "max_mps": 3, "direction_deg": 45,
                 "gust": {"t_s": 1.5, "duration_s": 0.5, "peak_mps": 7},
                 "gusts": [{"t_s": 1.7, "duration_s": 0.8, "peak_mps": 4, "direction_deg": 170}]},
    }
    drones_het = [dict(d) for d in _DRONES]
    drones_het[1]["plant"] = {"drag_per_s": 0.9, "velocity_time_constant_s": 0.4}
    drones_het[2]["plant"] = {"velocity_integral_gain": 0.0, "quadratic_drag_per_m": 0.05}
    drones_het[3]["plant"] = {"velocity_time_constant_s": 0.5, "latency_s": 0.06}
    drones_het[4]["plant"] = {"drag_per_s": 0.6, "velocity_integral_gain": 0.0, "max_jerk_mps3": 20.0,
                              "max_acceleration_mps2": 2.0, "anti_windup": "conditional"}
    changes = {
        "name": "changes", "duration_s": 5.0, "rate_hz": 50, "seeds": [7, 1],
        "leader": {"trajectory": {"type": "line", "speed_mps": 1.5, "altitude_m": 8, "heading_deg": 30}},
        "drones": drones_het, "plant": _PLANT,
        "wind": {"mean_mps": 3, "max_mps": 4.5, "direction_deg": 300, "length_scale_m": 12,
                 "gust": {"t_s": 2.2, "duration_s": 1.0, "peak_mps": 10}},
        # Latency grows in flight (the delay buffer must grow), drag and the integrator change.
        "plant_changes": [{"t_s": 1.0, "drones": [2, 4], "plant": {"drag_per_s": 0.9, "latency_s": 0.1}},
                          {"t_s": 1.0, "drones": [5], "plant": {"velocity_integral_gain": 0.0}},
                          {"t_s": 3.1, "drones": [1], "plant": {"max_speed_mps": 2.0, "latency_s": 0.0}}],
        "formation_changes": [{"t_s": 1.2, "scale": 0.5},
                              {"t_s": 2.5, "offsets": {1: [0.5, -1.0, 0.2], 3: [2.0, -3.0, 0.0]}},
                              {"t_s": 3.6, "scale": 1.0}],
        "formation_transition_s": 0.3,
        "estimate": {"preset": "white", "white_position_m": 0.03, "white_velocity_mps": 0.05,
                     "velocity_sigma_mps": [0.1, 0.2, 0.05], "velocity_scale": [-0.2, 0.0, 0.1]},
        "controller": {"velocity_consistency_s": 0.25},
    }
    hover = {
        "name": "hover", "duration_s": 3.0, "rate_hz": 25, "physics_hz": 100, "seeds": [2],
        "leader": {"trajectory": {"type": "hover", "altitude_m": 5}},
        "drones": _DRONES[:3], "plant": {"preset": "stiff", "latency_s": 0.0}, "estimate": {"preset": "perfect"},
        "wind": {"mean_mps": 0.0},
        "formation_changes": [{"t_s": 1.0, "scale": 2.0}],
        "limits": {"max_speed_mps": 3.0, "max_vertical_speed_mps": 1.0},
    }
    return {d["name"]: parse_scenario(d) for d in (gusty, changes, hover)}  # type: ignore[index]


class _StubLaw:
    """A fixed consensus law (local to this test) so the stub cases pin sitl/ alone."""

    name = "stub"

    def __init__(self, m: int, dt: float, limits: CommandLimits) -> None:
        self.m, self.dt, self.limits = m, dt, limits
        self._i = np.zeros((m, 3))

    def reset(self) -> None:
        self._i[:] = 0.0

    def step(self, inputs: LawInputs) -> LawOutput:
        deg = inputs.deg[:, None]
        self._i += self.dt * (inputs.xi_p + inputs.xi_d) / deg
        v = inputs.eps / deg - 0.9 * (inputs.xi_p + inputs.xi_d) / deg - 0.4 * inputs.xi_q / deg - 0.1 * self._i
        command, saturated = self.limits.apply(v)
        return LawOutput(command=command, valid=np.ones(self.m, bool), saturated=saturated,
                         diagnostics={"phi": 1.0 + 0.0 * np.concatenate([v, v], axis=1),
                                      "d_hat": np.concatenate([self._i, -self._i], axis=1)})

    def snapshot(self) -> dict[str, object]:
        return {"i": self._i.copy()}

    def restore(self, snap: dict[str, object]) -> None:
        self._i = np.array(snap["i"])


def _stub_make_law(kind: str, gains: dict[str, Any] | None, m: int, dt: float,
                   limits: CommandLimits | None = None) -> _StubLaw:
    return _StubLaw(m, dt, limits or CommandLimits())


Fingerprint = dict[str, list[float]]


def _fingerprint(res: BatchResult) -> Fingerprint:
    out: Fingerprint = {}
    for name in ("t", "errors", "errors_estimate", "positions", "leader", "offsets", "phi", "d_hat", "commands"):
        a = getattr(res, name)
        if a is None:
            continue
        raw = np.ascontiguousarray(a, dtype=np.float64).ravel()
        x = np.nan_to_num(raw, nan=0.0)
        out[name] = [float(x.size), float(np.isnan(raw).sum()), float(x.sum()), float(np.abs(x).sum()),
                     float((x * x).sum()), float(x[0]), float(x[x.size // 2]), float(x[-1])]
    flat: list[float] = []
    _numbers(res.metrics, flat)
    _numbers(res.extra, flat)
    out["metrics"] = flat
    return out


def _numbers(obj: Any, into: list[float]) -> None:
    """Every number in a nested metrics dict, in key order (None and booleans as numbers too)."""
    if isinstance(obj, dict):
        for k in sorted(obj, key=str):
            _numbers(obj[k], into)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _numbers(v, into)
    elif isinstance(obj, bool) or obj is None:
        into.append(-1.0 if obj is None else float(obj))
    elif isinstance(obj, (int, float)):
        into.append(float(obj))


def _same(got: Fingerprint, want: Fingerprint) -> list[str]:
    """What differs beyond 1e-9 relative (empty: the same flight)."""
    diffs = []
    for name in sorted(set(got) | set(want)):
        g, w = got.get(name), want.get(name)
        if g is None or w is None or len(g) != len(w):
            diffs.append(f"{name}: {g} vs {w}")
            continue
        bad = [i for i, (x, y) in enumerate(zip(g, w, strict=True))
               if not math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-9)]
        if bad:
            diffs.append(f"{name}[{bad[:4]}]: {[g[i] for i in bad[:2]]} vs {[w[i] for i in bad[:2]]}")
    return diffs


def _run(case: str, kind: str, record: bool) -> Fingerprint:
    sc = _scenarios()[case]
    return _fingerprint(simulate(sc, kind, record=record))


CASES = [(c, r) for c in ("gusty", "changes", "hover") for r in (True, False)]
LAW_CASES = [(c, k) for c in ("gusty", "changes", "hover") for k in ("ddsmc", "baseline", "mfac")]
FINGERPRINTS = json.loads((Path(__file__).with_name("batch_fingerprints.json")).read_text())


@pytest.mark.parametrize(("case", "record"), CASES)
def test_stub_law_flight_is_unchanged(case: str, record: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sitl.batch, "make_law", _stub_make_law)
    key = f"{case}/record={record}"
    diffs = _same(_run(case, "stub", record), FINGERPRINTS["stub"][key])
    assert not diffs, f"{key} moved: {diffs}"


@pytest.mark.parametrize(("case", "kind"), LAW_CASES)
def test_real_law_flight_is_unchanged(case: str, kind: str) -> None:
    key = f"{case}/{kind}"
    diffs = _same(_run(case, kind, record=True), FINGERPRINTS["law"][key])
    assert not diffs, f"{key} moved: {diffs}"


def _generate() -> None:
    real_make_law = sitl.batch.make_law
    sitl.batch.make_law = _stub_make_law  # type: ignore[assignment]
    try:
        stub = {f"{c}/record={r}": _run(c, "stub", r) for c, r in CASES}
    finally:
        sitl.batch.make_law = real_make_law
    law = {f"{c}/{k}": _run(c, k, True) for c, k in LAW_CASES}
    path = Path(__file__).with_name("batch_fingerprints.json")
    path.write_text(json.dumps({"stub": stub, "law": law}, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    _generate()
