"""The vectorised laws, swarm_errors / SwarmErrors and the leader trajectory, pinned bit for bit.

Work on agent/control that is meant to preserve behaviour (speed-ups, restructuring) must not move
a bit of any command, validity flag or logged diagnostic, for any gain variant of the flying law
(tests/control/law_variants.py, the list test_scalar.py also runs), and on the edge cases batch
flights never reach: non-finite inputs on some drones (NaN, ±inf, l̄ = 0 or NaN), topology changes
on some drones, saturation, overflow, signed zeros, reset_history, a snapshot restored into a fresh
law mid-run, and outputs kept by the caller across later steps. The default law (variant 0) is
pinned as it flies.

A change that is *meant* to change the law's numbers fails this test: regenerate `LAW_REFERENCE`
with `python tests/control/test_law_identical.py` and say in the commit what changed and why.
Never regenerate it to make a behaviour-preserving change pass.

Digests are of float64 bytes, so they depend on the host's CPU family (NumPy picks its pow/exp
kernels by instruction set; see tests/sim/test_batch_identical.py): each table is a list of
reference sets, one per host kind seen, and the run must reproduce one set whole. On a new kind of
host: run this file as a script with the code that produced the set (its commit is named below),
check the current code gives the same, and append the set.
"""

from __future__ import annotations

import hashlib
import json
import sys
from typing import Any

import numpy as np

from agent.control.errors import SwarmErrors, swarm_errors
from agent.control.factory import make_law
from agent.control.law import CommandLimits, LawInputs
from agent.control.trajectory import LeaderTrajectory

try:
    from tests.control.law_variants import BASELINE_VARIANTS, DDSMC_VARIANTS, MFAC_VARIANTS
except ImportError:  # run as a script from the repository root
    sys.path.insert(0, ".")
    from tests.control.law_variants import BASELINE_VARIANTS, DDSMC_VARIANTS, MFAC_VARIANTS

LAWS: list[tuple[str, list[dict[str, Any]]]] = [("ddsmc", DDSMC_VARIANTS), ("baseline", BASELINE_VARIANTS),
                                                ("mfac", MFAC_VARIANTS)]
LOGGED = ("xi", "phi", "d_hat", "s", "u_sw", "u_eq")
"""The diagnostics the flight log records (agent/io/flight_log.py) and replay verifies."""


def h_update(h: Any, x: Any) -> None:
    """Feed arrays (dtype, shape, bytes), dicts (sorted) and sequences into a hash."""
    if isinstance(x, dict):
        for k in sorted(x):
            h.update(str(k).encode())
            h_update(h, x[k])
    elif isinstance(x, (list, tuple)):
        for v in x:
            h_update(h, v)
    else:
        a = np.ascontiguousarray(np.asarray(x))
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())


def inputs(rng: np.random.Generator, m: int, k: int, mode: str) -> LawInputs:
    """Step k's inputs: noisy, sometimes saturating; in mode 'bad' with non-finite rows and l̄ <= 0."""
    scale = 5.0 if k % 37 < 5 else 0.3      # sometimes saturating
    xp = rng.normal(size=(m, 3)) * scale
    xq = rng.normal(size=(m, 3)) * scale
    eps = rng.normal(size=(m, 3))
    deg = np.where(np.arange(m) % 3 == 0, 2.0, 1.0)
    if (k // 25) % 2:
        deg = deg.copy()
        deg[1 % m] = 3.0
    xd = rng.normal(size=(m, 3))
    if mode == "bad":
        if k % 11 == 3:
            xp[2 % m, 1] = np.nan
        if k % 13 == 5:
            eps[0, 0] = np.inf
        if k % 17 == 7:
            deg = deg.copy()
            deg[4 % m] = 0.0
        if k % 19 == 2:
            xd[3 % m, 2] = -np.inf
        if k % 23 == 9:
            xq[:] = np.nan
        if k % 29 == 4:
            deg = deg.copy()
            deg[5 % m] = np.nan
    if k % 31 == 0:
        xp[1 % m] = -0.0
        xq[1 % m] = 0.0
    if k % 41 == 1:
        xp[:] *= 1e306  # overflow territory
    return LawInputs(xp, xq, eps, deg, xd)


def run_law(kind: str, gains: dict[str, Any], m: int, seed: int, mode: str, steps: int = 160) -> str:
    """Outputs of `steps` samples; at 90 reset_history, at 120 the state moves into a fresh law."""
    lim = CommandLimits(5.0, 2.0)
    law = make_law(kind, gains, m, 0.02, lim)
    h = hashlib.sha256()
    rng = np.random.default_rng(seed)
    held = []
    for k in range(steps):
        if k == 90:
            law.reset_history()
        if k == 120:
            fresh = make_law(kind, gains, m, 0.02, lim)
            fresh.restore(law.snapshot())
            law = fresh
        out = law.step(inputs(rng, m, k, mode))
        held.append(out)
        h_update(h, [out.command, out.valid, out.saturated, {k: v for k, v in out.diagnostics.items() if k in LOGGED}])
    # outputs kept by a caller must not change afterwards
    for out in held[-5:]:
        h_update(h, [out.command, out.valid, out.saturated, {k: v for k, v in out.diagnostics.items() if k in LOGGED}])
    return h.hexdigest()[:16]


def law_digests() -> dict[str, str]:
    """One digest per law x variant x size x input mode."""
    res = {}
    with np.errstate(all="ignore"):
        for kind, variants in LAWS:
            for i, v in enumerate(variants):
                for m in (1, 7):
                    for mode in ("good", "bad"):
                        res[f"{kind}{i} m={m} {mode}"] = run_law(kind, v, m, 1000 * len(kind) + 10 * i + m, mode)
    return res


def errors_digests() -> dict[str, str]:
    """swarm_errors and SwarmErrors over random graphs and edge cases, and the leader trajectories."""
    res: dict[str, str] = {}
    with np.errstate(all="ignore"):
        _errors(res)
    return res


def _errors(res: dict[str, str]) -> None:
    # swarm_errors over graphs and edge cases
    rng = np.random.default_rng(9)
    for gi in range(40):
        n = int(rng.integers(1, 9))
        A = np.zeros((n, n))
        kmax = [1, 2, 3, 2][gi % 4]
        for r in range(n):
            others = [j for j in range(n) if j != r]
            if others:
                for j in rng.choice(others, size=min(len(others), int(rng.integers(0, kmax + 1))), replace=False):
                    A[r, j] = 1.0 if gi % 5 else 0.7
        b = (rng.random(n) < 0.5).astype(float)
        h = hashlib.sha256()
        h2 = hashlib.sha256()
        op = SwarmErrors(A, b)
        for shape in [(), (4,), (2, 3)]:
            for case in range(6):
                p = rng.normal(size=(*shape, n, 3))
                q = rng.normal(size=(*shape, n, 3))
                p0 = rng.normal(size=(*shape, 3))
                q0 = rng.normal(size=(*shape, 3))
                d = rng.normal(size=(n, 3)) if case % 2 else rng.normal(size=(*shape, n, 3))
                if case == 2:
                    p.flat[0] = np.nan
                if case == 3:
                    q[..., 0, :] = -0.0
                    p[..., 0, :] = -0.0
                    p[..., 1 % n, :] = -0.0
                    q[..., 1 % n, :] = -0.0
                    d = np.zeros_like(d)
                    q0 = np.zeros_like(q0) * -1.0
                if case == 4:
                    q0 = np.full_like(q0, np.inf)
                if case == 5:
                    p *= 1e307
                out = swarm_errors(p, q, p0, q0, d, A, b)
                h_update(h, out)
                h_update(h, [np.signbit(o) for o in out])
                out2 = op(p, q, p0, q0, d)
                h_update(h2, out2)
                h_update(h2, [np.signbit(o) for o in out2])
                # inputs must be untouched
                h_update(h, [p, q, p0, q0, d])
        res[f"errors{gi} n={n}"] = h.hexdigest()[:16]
        res[f"errors-op{gi} n={n}"] = h2.hexdigest()[:16]
    h = hashlib.sha256()
    for kind in ("hover", "line", "circle"):
        tr = LeaderTrajectory(kind=kind, altitude_m=7.0, speed_mps=1.3, radius_m=15.0, heading_deg=35.0)
        tr0 = LeaderTrajectory(kind=kind, speed_mps=1.0)
        for t in np.arange(-1, 200, 0.37):
            h_update(h, [tr.state(t), tr0.state(float(t)), tr0.state(int(t))])
    res["trajectory"] = h.hexdigest()[:16]


ERRORS_REFERENCE: dict[str, str] = {
    "errors0 n=4": "c3de007370f6274b",
    "errors-op0 n=4": "00b82eb8a1f3689c",
    "errors1 n=7": "cec1965e3eaec94b",
    "errors-op1 n=7": "cbc426aa54a4b769",
    "errors2 n=7": "93c30def6eb457ce",
    "errors-op2 n=7": "09630ac16fcba029",
    "errors3 n=4": "37f4c8421e9d7f62",
    "errors-op3 n=4": "0c31230c2927ffa1",
    "errors4 n=2": "1981e46b0609cc15",
    "errors-op4 n=2": "ed01459482a25f3f",
    "errors5 n=8": "fc6a9745ff9f179a",
    "errors-op5 n=8": "f065bace95458518",
    "errors6 n=6": "78a403012c153f22",
    "errors-op6 n=6": "83515f74b4619289",
    "errors7 n=6": "f0fa407d87cd58cf",
    "errors-op7 n=6": "4bec160ca08c2496",
    "errors8 n=4": "13ce0cbf1996451c",
    "errors-op8 n=4": "0a33491bb12930b7",
    "errors9 n=6": "8e48be7bb290f559",
    "errors-op9 n=6": "e300f3304a98071e",
    "errors10 n=8": "e14885ce7924a5ec",
    "errors-op10 n=8": "113ad7c1bbda3405",
    "errors11 n=5": "af59b27d0b02bea9",
    "errors-op11 n=5": "45ce4df56f75477a",
    "errors12 n=7": "12bbd3e4091710c8",
    "errors-op12 n=7": "e4c0dde2d1e0ae18",
    "errors13 n=7": "844885c26bfb6890",
    "errors-op13 n=7": "c3b58a425ce69337",
    "errors14 n=6": "1c895ff66ec4b701",
    "errors-op14 n=6": "5453c50ade85d9f4",
    "errors15 n=2": "b5623c79782d48b5",
    "errors-op15 n=2": "ac42a4c9ee85c4fe",
    "errors16 n=5": "fc71e588c7509f8d",
    "errors-op16 n=5": "f7d50df785be20de",
    "errors17 n=7": "a238fcd9c7017d7c",
    "errors-op17 n=7": "0fe8a6c581946568",
    "errors18 n=4": "d4f510ac1d307b81",
    "errors-op18 n=4": "9e41bf361c2ad681",
    "errors19 n=1": "6a793a5386b55334",
    "errors-op19 n=1": "dbded9afa88bb95e",
    "errors20 n=7": "cf692a9bcd90d8ed",
    "errors-op20 n=7": "c6cb98f8b3439262",
    "errors21 n=6": "d0caf31b94b91c7b",
    "errors-op21 n=6": "1303b9d35af83fb8",
    "errors22 n=6": "3370b2c055b19ca2",
    "errors-op22 n=6": "8aa962338b50b5d5",
    "errors23 n=2": "581dac4606ba424f",
    "errors-op23 n=2": "09613ee0699b0645",
    "errors24 n=5": "116ab8f52ed22b60",
    "errors-op24 n=5": "49a0437ed45e61de",
    "errors25 n=6": "82c8599d59f7eaf0",
    "errors-op25 n=6": "ece66581de637472",
    "errors26 n=8": "fdf7c8d4c7c34083",
    "errors-op26 n=8": "8f7a566ee192ecc1",
    "errors27 n=6": "7be6edbe34c60915",
    "errors-op27 n=6": "9fae2b01ff68c877",
    "errors28 n=4": "7d5b6857e2398c2a",
    "errors-op28 n=4": "434d7305adcaf54e",
    "errors29 n=8": "0cfd4a3f4ee09706",
    "errors-op29 n=8": "aa27255cc479b335",
    "errors30 n=4": "d4e173c9c4012e21",
    "errors-op30 n=4": "6501849e0fb506ef",
    "errors31 n=4": "8f2e3c45c1ff2393",
    "errors-op31 n=4": "d6bdaf638df69015",
    "errors32 n=2": "532e15676bc3ab40",
    "errors-op32 n=2": "72a6b32e4031b26a",
    "errors33 n=1": "aa3d5272fa0c8d38",
    "errors-op33 n=1": "77bfcf6728386b6f",
    "errors34 n=4": "de6e462569379de2",
    "errors-op34 n=4": "125917488c36ab45",
    "errors35 n=5": "f97b1b15a1dfaa78",
    "errors-op35 n=5": "b4d315a818e54413",
    "errors36 n=5": "d2afbef1bdd2e1f1",
    "errors-op36 n=5": "b1f6f5cdfc2e0aa1",
    "errors37 n=2": "de7322e0aad9ace3",
    "errors-op37 n=2": "2a3cd3b032183660",
    "errors38 n=8": "5958d9adba3189fb",
    "errors-op38 n=8": "65418d887899c976",
    "errors39 n=7": "ea708a7c158153e8",
    "errors-op39 n=7": "1fc39057547bbeb0",
    "trajectory": "190997556f699dc7"
}

"""Produced by the code before SwarmErrors (commit 96445f9's agent/control): every host kind seen."""

LAW_REFERENCE: list[dict[str, str]] = [
    {  # host B (AMD EPYC, NumPy 2.4 dispatch X86_V3, no AVX-512): the defaults tuned on PX4's plant,
        # baseline+I and mfac as re-specified with DDSMC's protections
        "ddsmc0 m=1 good": "2fe4164445cf256c",
        "ddsmc0 m=1 bad": "1e1c3d292c10fb0c",
        "ddsmc0 m=7 good": "1ee4f7c2da148445",
        "ddsmc0 m=7 bad": "d53ecb896bc2e6c0",
        "ddsmc1 m=1 good": "acb603cc3ce795ec",
        "ddsmc1 m=1 bad": "58be5c0573436dfe",
        "ddsmc1 m=7 good": "5d1a9911d0f3721a",
        "ddsmc1 m=7 bad": "79ff661f5acba1f3",
        "ddsmc2 m=1 good": "6459bd289c461992",
        "ddsmc2 m=1 bad": "3cf737c6d012af59",
        "ddsmc2 m=7 good": "9da902594d2d129c",
        "ddsmc2 m=7 bad": "1b8c97b2ce167b5d",
        "ddsmc3 m=1 good": "df95d6dd3146dda9",
        "ddsmc3 m=1 bad": "2f62a48008806135",
        "ddsmc3 m=7 good": "88cbe659312629dc",
        "ddsmc3 m=7 bad": "d680c70a2ae98a9b",
        "ddsmc4 m=1 good": "08aa5405a9500939",
        "ddsmc4 m=1 bad": "e99b3cd551c0904f",
        "ddsmc4 m=7 good": "e11ca0b05f0f971f",
        "ddsmc4 m=7 bad": "33a97dcb07dc34e6",
        "ddsmc5 m=1 good": "459d08974c8ed683",
        "ddsmc5 m=1 bad": "b5b32346182879cd",
        "ddsmc5 m=7 good": "954498a104a80dad",
        "ddsmc5 m=7 bad": "ea9ccd44869aac5a",
        "ddsmc6 m=1 good": "4bbede07429d644f",
        "ddsmc6 m=1 bad": "8118e35d0927b211",
        "ddsmc6 m=7 good": "1211fa2dfcf47e08",
        "ddsmc6 m=7 bad": "e7a73facefe931e3",
        "ddsmc7 m=1 good": "0020e7a2e6c73d08",
        "ddsmc7 m=1 bad": "5d083f32daed5d29",
        "ddsmc7 m=7 good": "27481d0c4ccb23f4",
        "ddsmc7 m=7 bad": "42a63a3992d47af3",
        "ddsmc8 m=1 good": "ed2ecfd0cebb3d0e",
        "ddsmc8 m=1 bad": "752e96d96975e85d",
        "ddsmc8 m=7 good": "6bef8c5e63c0aa0e",
        "ddsmc8 m=7 bad": "e1aee91bd2aafbce",
        "ddsmc9 m=1 good": "977e13fddd507657",
        "ddsmc9 m=1 bad": "24ddab453d14440d",
        "ddsmc9 m=7 good": "3c5255277e9702d7",
        "ddsmc9 m=7 bad": "568eb1cc0976a9a7",
        "ddsmc10 m=1 good": "206ccd3c91deeba2",
        "ddsmc10 m=1 bad": "da3b774a70642ea9",
        "ddsmc10 m=7 good": "710e8f2dbbd3dc86",
        "ddsmc10 m=7 bad": "95c1702ed0ce09bf",
        "ddsmc11 m=1 good": "6515e325287517d2",
        "ddsmc11 m=1 bad": "6844c9a6c055af54",
        "ddsmc11 m=7 good": "693cea0f95a9effc",
        "ddsmc11 m=7 bad": "4bf3e58a8e081651",
        "ddsmc12 m=1 good": "c1f307d3ebf62d7f",
        "ddsmc12 m=1 bad": "89f2db190cff5e3c",
        "ddsmc12 m=7 good": "4fc505d9532b0e7e",
        "ddsmc12 m=7 bad": "425f29b8846a0df8",
        "ddsmc13 m=1 good": "96d5d923ad7ec95a",
        "ddsmc13 m=1 bad": "cbc2d887d1dd3cf9",
        "ddsmc13 m=7 good": "8f83e96f3fbb931e",
        "ddsmc13 m=7 bad": "464433e9c32dbb6f",
        "ddsmc14 m=1 good": "94dc15cd5438f744",
        "ddsmc14 m=1 bad": "24102e55022372d0",
        "ddsmc14 m=7 good": "f0b06759843c4cac",
        "ddsmc14 m=7 bad": "d8a67db9e31625d9",
        "ddsmc15 m=1 good": "191719f12108adc9",
        "ddsmc15 m=1 bad": "5021e8e1f7651e55",
        "ddsmc15 m=7 good": "2fc4c23ac6a306f0",
        "ddsmc15 m=7 bad": "c4e8ac08e7237620",
        "ddsmc16 m=1 good": "9d6ccd31a4b77d26",
        "ddsmc16 m=1 bad": "6ec6d7ad661c5bb4",
        "ddsmc16 m=7 good": "18a4ec172fb39e6c",
        "ddsmc16 m=7 bad": "7e9359db3ef81b3d",
        "ddsmc17 m=1 good": "cef365c2d881feba",
        "ddsmc17 m=1 bad": "45a1dee6c4703211",
        "ddsmc17 m=7 good": "d36c5ca3d08f08aa",
        "ddsmc17 m=7 bad": "26208633138600a3",
        "baseline0 m=1 good": "965500441e499b64",
        "baseline0 m=1 bad": "0938763757aab96c",
        "baseline0 m=7 good": "e4f2c9bddb457f82",
        "baseline0 m=7 bad": "f520c18b1eee8bf0",
        "baseline1 m=1 good": "3de3c6044c17b562",
        "baseline1 m=1 bad": "ba85cee2ab2cc396",
        "baseline1 m=7 good": "0df55e73ccb18dd2",
        "baseline1 m=7 bad": "2b85aa67f7b87348",
        "baseline2 m=1 good": "98f73407976c42da",
        "baseline2 m=1 bad": "6a51ccabfab9fd8d",
        "baseline2 m=7 good": "5812be0eca008c92",
        "baseline2 m=7 bad": "d3b969d893e564fc",
        "baseline3 m=1 good": "631e7f1dbaf6fd78",
        "baseline3 m=1 bad": "641706ca6d266775",
        "baseline3 m=7 good": "821562a8eb51f5f4",
        "baseline3 m=7 bad": "aa5bd029b34ffdc7",
        "mfac0 m=1 good": "13a3c8333fb39d5d",
        "mfac0 m=1 bad": "74823a25450d9ccb",
        "mfac0 m=7 good": "c3df5ef97e24982b",
        "mfac0 m=7 bad": "131b1b8eb5016625",
        "mfac1 m=1 good": "8af88a7ab20d54f3",
        "mfac1 m=1 bad": "aef503a95e3fab75",
        "mfac1 m=7 good": "645f3d07915b6035",
        "mfac1 m=7 bad": "9f8192e9de2f00b8",
        "mfac2 m=1 good": "02c4e05189edb09f",
        "mfac2 m=1 bad": "833d9c14c63b243d",
        "mfac2 m=7 good": "c00ccaaec3eda7fc",
        "mfac2 m=7 bad": "dad6628a6dc5eda6",
    },
]
"""One set per host kind, produced by the code named in each comment."""


def test_errors_and_trajectory_are_bit_identical_to_the_reference() -> None:
    got = errors_digests()
    assert set(got) == set(ERRORS_REFERENCE)
    bad = sorted(k for k in ERRORS_REFERENCE if got[k] != ERRORS_REFERENCE[k])
    assert not bad, f"changed bits in {bad}"


def test_laws_are_bit_identical_to_the_reference() -> None:
    got = law_digests()
    for ref in LAW_REFERENCE:
        assert set(got) == set(ref), "the variant lists changed: regenerate (see the module docstring)"
    # Every digest from one host's set: all of them are computed on the same host.
    bad = min((sorted(k for k in ref if got[k] != ref[k]) for ref in LAW_REFERENCE), key=len)
    assert not bad, f"changed bits in {bad}"


if __name__ == "__main__":
    print(json.dumps(law_digests(), indent=4))
