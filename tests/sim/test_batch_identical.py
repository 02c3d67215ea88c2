"""The batch simulator's outputs are pinned bit for bit.

Speed work on sitl/batch.py, sitl/plant.py and sitl/wind.py must not move a single bit of any
trajectory, metric or recorded array: reported results (tables, tuning, the paper report) were
produced with these exact numbers. Each case runs a short simulate() and hashes every array it
returns; the reference digests below were produced by the code before the speed-up.

Two kinds of case:
* `STUB_DIGESTS` fly a fixed, local consensus law (monkeypatched in for make_law), so they pin the
  plant, wind, noise and loop bookkeeping of sitl/ alone, whatever happens in agent/control.
* `LAW_DIGESTS` fly the real ddsmc / baseline / mfac laws with their default gains, so they also
  pin agent/control and agent/scenario: a change there that moves the laws' numbers fails here.
  A change meant to move them (a new default, a re-specified law) regenerates these digests in
  the same commit and says why; a behaviour-preserving change must pass unchanged. Regenerate
  from a known-good sitl/ (never from the code under test), e.g. the one before the speed-up,
  next to the current agent/:
      mkdir -p /tmp/ref && git archive 7f87404 sitl | tar -x -C /tmp/ref && ln -sfn $PWD/agent /tmp/ref/agent
      PYTHONPATH=/tmp/ref .venv/bin/python tests/sim/test_batch_identical.py

The digests are of float64 bytes, so they depend on the host's CPU family as well as the code:
NumPy picks its transcendental kernels (exp, sin, ...) by the instruction set it finds. Each digest
table is therefore a list of reference sets, one per kind of host seen, each produced there by the
reference code, and a case passes when it reproduces its digest in one of them. Measured: the
2026-12-17 host (AMD EPYC, NumPy dispatch X86_V3, no AVX-512) gives set B for the reference sitl/
at 7f87404 *and* for the current one, and neither NumPy 2.2-2.4, OPENBLAS_CORETYPE nor capping
NumPy's dispatch (NPY_DISABLE_CPU_FEATURES) reproduces set A there, so A is a host property (most
likely AVX-512 kernels), not a code difference. On a new kind of host: regenerate with the procedure
above, check the reference and the current code agree there, and append the set.
"""

from __future__ import annotations

import hashlib
import json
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
_PLANT = {"velocity_time_constant_s": 0.25, "max_acceleration_mps2": 5, "max_speed_mps": 8,
          "drag_per_s": 0.3, "latency_s": 0.02}


def _scenarios() -> dict[str, Scenario]:
    """Short flights that between them exercise every branch of the loop, the plant and the wind."""
    gusty = {
        "name": "gusty", "duration_s": 4.0, "rate_hz": 50, "seeds": [3, 4, 5],
        "leader": {"trajectory": {"type": "circle", "radius_m": 20, "speed_mps": 1.0, "altitude_m": 10}},
        "drones": _DRONES, "plant": _PLANT,
        "wind": {"mean_mps": 2, "max_mps": 3, "direction_deg": 45,
                 "gust": {"t_s": 1.5, "duration_s": 0.5, "peak_mps": 7},
                 "gusts": [{"t_s": 1.7, "duration_s": 0.8, "peak_mps": 4, "direction_deg": 170}]},
    }
    drones_het = [dict(d) for d in _DRONES]
    drones_het[1]["plant"] = {"drag_per_s": 0.9, "velocity_time_constant_s": 0.4}
    drones_het[2]["plant"] = {"velocity_integral_gain": 0.0, "quadratic_drag_per_m": 0.05}
    drones_het[3]["plant"] = {"velocity_time_constant_s": 0.5, "latency_s": 0.06}
    drones_het[4]["plant"] = {"drag_per_s": 0.6, "velocity_integral_gain": 0.0, "max_jerk_mps3": 20.0,
                              "max_acceleration_mps2": 2.0}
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
        "sensors": {"position_noise_m": 0.03, "velocity_noise_mps": 0.05},
    }
    hover = {
        "name": "hover", "duration_s": 3.0, "rate_hz": 25, "physics_hz": 100, "seeds": [2],
        "leader": {"trajectory": {"type": "hover", "altitude_m": 5}},
        "drones": _DRONES[:3], "plant": {**_PLANT, "latency_s": 0.0},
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


def _digest(res: BatchResult) -> str:
    h = hashlib.sha256()
    for name in ("t", "errors", "positions", "leader", "offsets", "phi", "d_hat", "commands"):
        a = getattr(res, name)
        h.update(name.encode())
        if a is not None:
            a = np.ascontiguousarray(a, dtype=np.float64)
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
    # repr of a float is exact (shortest round-trip), so the JSON pins the metrics bit for bit.
    h.update(json.dumps(res.metrics, sort_keys=True, default=repr).encode())
    h.update(json.dumps(res.extra, sort_keys=True, default=repr).encode())
    return h.hexdigest()[:24]


def _run(case: str, kind: str, record: bool) -> str:
    sc = _scenarios()[case]
    return _digest(simulate(sc, kind, record=record))


CASES = [(c, r) for c in ("gusty", "changes", "hover") for r in (True, False)]
LAW_CASES = [(c, k) for c in ("gusty", "changes", "hover") for k in ("ddsmc", "baseline", "mfac")]

# Produced by sitl/ as of commit 7f87404, before the speed-up, one set per host kind (the law
# digests with the agent/control and agent/scenario of the commit that last changed them).
STUB_DIGESTS: list[dict[str, str]] = [
    {  # A: the hosts of 2026-12-14..16 (CI passed on them)
        "gusty/record=True": "6159ffa25bb23bbb7df8cbf0",
        "gusty/record=False": "d738cfc96a52610e08c6729a",
        "changes/record=True": "fcf03a34441dc69599193148",
        "changes/record=False": "fee240b67941db1dc399bbcc",
        "hover/record=True": "83ad180dcd63bee97394be22",
        "hover/record=False": "c08b76dbde0d823d44d6ab70",
    },
    {  # B: 2026-12-17, AMD EPYC, NumPy 2.4.6 dispatch X86_V3 (AVX2, no AVX-512)
        "gusty/record=True": "6ea6f215fdbd8f329c467e13",
        "gusty/record=False": "d738cfc96a52610e08c6729a",
        "changes/record=True": "43393b85acbb2e01101cfd69",
        "changes/record=False": "13688d18f69883cc151f7ca6",
        "hover/record=True": "f38d967e6052c52f959efbd5",
        "hover/record=False": "c08b76dbde0d823d44d6ab70",
    },
]
LAW_DIGESTS: list[dict[str, str]] = [
    {  # A (ddsmc, mfac: none since their law changed; that host kind regenerates them)
        "gusty/baseline": "507e34c4fd8562180406d443",
        "changes/baseline": "a767e4e523c5ded29d0ade55",
        "hover/baseline": "a91a52fcb5fe3fa47812893b",
    },
    {  # B
        "gusty/ddsmc": "05f1d0047212976f12d6cf37",
        "gusty/baseline": "1914d852c70598a68a627b4f",
        "gusty/mfac": "74aa1c234be8659254d8e3f5",
        "changes/ddsmc": "a710a57d6c0d4c0b970424cc",
        "changes/baseline": "105f8dbe60c775c567d711df",
        "changes/mfac": "ff8db257ecec2d5845738e93",
        "hover/ddsmc": "07e80be2209d85ed3ddc3ef5",
        "hover/baseline": "3bf442af745c66be2eff4f63",
        "hover/mfac": "5dc8005e620dc90797e10bd7",
    },
]


def _known(digest: str, key: str, sets: list[dict[str, str]]) -> bool:
    return any(s.get(key) == digest for s in sets)


def _host() -> str:
    """What a new reference set is labelled with: NumPy's version and the SIMD features it uses."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feats  # private, so guarded
        simd = " ".join(k for k, on in feats.items() if on and k.startswith(("AVX", "FMA", "X86")))
    except ImportError:
        simd = "unknown SIMD"
    return f"NumPy {np.__version__}, {simd}"


@pytest.mark.parametrize(("case", "record"), CASES)
def test_stub_law_flight_is_bit_identical(case: str, record: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sitl.batch, "make_law", _stub_make_law)
    key = f"{case}/record={record}"
    got = _run(case, "stub", record)
    assert _known(got, key, STUB_DIGESTS), f"{key}: {got} is in no reference set ({_host()})"


@pytest.mark.parametrize(("case", "kind"), LAW_CASES)
def test_real_law_flight_is_bit_identical(case: str, kind: str) -> None:
    key = f"{case}/{kind}"
    got = _run(case, kind, record=True)
    assert _known(got, key, LAW_DIGESTS), f"{key}: {got} is in no reference set ({_host()})"


def _generate() -> None:
    real_make_law = sitl.batch.make_law
    sitl.batch.make_law = _stub_make_law  # type: ignore[assignment]
    try:
        stub = {f"{c}/record={r}": _run(c, "stub", r) for c, r in CASES}
    finally:
        sitl.batch.make_law = real_make_law
    law = {f"{c}/{k}": _run(c, k, True) for c, k in LAW_CASES}
    print(f"# a new reference set for this host ({_host()}): append each to its list")
    print("STUB_DIGESTS += " + json.dumps(stub, indent=4))
    print("LAW_DIGESTS += " + json.dumps(law, indent=4))


if __name__ == "__main__":
    _generate()
