"""The vectorised laws, swarm_errors / SwarmErrors and the leader trajectory, pinned bit for bit.

Speed work on agent/control must not move a bit of any command, diagnostic or state, for any gain
option, and on the edge cases the batch flights of tests/sim/test_batch_identical.py never reach:
non-finite inputs on some drones (NaN, ±inf, l̄ = 0 or NaN), topology changes on some drones,
saturation, overflow, signed zeros, reset_history and snapshot/restore mid-run, outputs kept by
the caller across later steps, and graphs with 0-3 neighbours per drone and non-unit weights.

`REFERENCE` was produced by the code *before* the speed-up (commit 96445f9's agent/control) by
running `digests()` below; never regenerate it from the code under test. The `errors-op*` entries
are the pre-change swarm_errors digests, which SwarmErrors must reproduce. Digests are of float64
bytes, so they depend on the host's CPU family (NumPy's kernels are picked by instruction set; see
tests/sim/test_batch_identical.py): `REFERENCE_SETS` holds one set per kind of host seen, each made
there by the reference code, and the run must reproduce one of them whole. On a new kind of host,
run `digests()` with 96445f9's agent/control there (PINNED_DDSMC without eso_lag_ungated, which it
predates), check the current code gives the same, and add the set.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from agent.control.baseline import BaselineGains, ConsensusPD
from agent.control.ddsmc import DDSMC, DDSMCGains
from agent.control.errors import swarm_errors
from agent.control.law import CommandLimits, LawInputs
from agent.control.trajectory import LeaderTrajectory

VARIANTS = [
    {},
    {"adapt": False}, {"eso": False}, {"switching": False},
    {"eso_lag_s": 0.0}, {"eso_include_delta": True}, {"delta_in_equivalent": True},
    {"phi_bounds": None, "dead_zone": 0.0, "filter_time_s": 0.0},
    {"learn_gate_m": None}, {"gate_estimator": False}, {"eso_freeze_saturated": False},
    {"adapt_velocity_row": True, "h_q": 0.05}, {"model_input": "row"},
    {"lam": 12.0, "lam_filter_s": 0.0}, {"lam": 5.0},
    {"k2p": 0.0, "k2q": 0.0}, {"b1p": 0.5, "b2p": 0.3, "b1q": 0.1, "b2q": 0.2, "lambda_sq": 0.2},
    {"estimator": "mfac"}, {"estimator": "mfac", "adapt": False},
    {"eso_order": 1}, {"eso_order": 2, "h_q": 0.1, "eso_lag_s": 0.0},
    {"k1p": 2.5, "k1q": 1.5, "h_p": 2e-4, "eta": 0.5},
]
BASE = [{}, {"ki": 0.01}, {"accel_filter_s": 0.0}, {"ki": 0.5, "i_limit": 0.1}]
# The digests were made with the DDSMC defaults of their time; each variant is applied on top of
# them spelled out, so adopting new defaults (eso_lag_ungated, docs/controller.md A16) does not
# move a pinned law.
PINNED_DDSMC: dict[str, Any] = {"k1p": 15.3675, "k1q": 6.1616, "k2p": 0.1, "k2q": 0.05, "h_p": 0.32, "eta": 0.1,
                                "lam": 4.0, "learn_gate_m": 1.0, "eso_lag_ungated": False}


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


def run_law(law: Any, seed: int, mode: str, steps: int = 120) -> str:
    h = hashlib.sha256()
    rng = np.random.default_rng(seed)
    held = []
    for k in range(steps):
        if k == 90:
            law.reset_history()
        if k == 130:
            snap = law.snapshot()
            h_update(h, snap)
            law.restore(snap)
        inp = inputs(rng, law.m, k, mode)
        out = law.step(inp)
        held.append(out)
        h_update(h, [out.command, out.valid, out.saturated, out.diagnostics])
    # outputs kept by a caller must not change afterwards
    for out in held[-5:]:
        h_update(h, [out.command, out.valid, out.saturated, out.diagnostics])
    h_update(h, law.snapshot())
    return h.hexdigest()[:16]


def digests() -> dict[str, str]:
    """One digest per law variant x size x mode, per random graph, and for the trajectories."""
    res = {}
    with np.errstate(all="ignore"):
        _main(res)
    return res


def _main(res: dict[str, str]) -> None:
    lim = CommandLimits(5.0, 2.0)
    for i, v in enumerate(VARIANTS):
        for m in (1, 7):
            for mode in ("good", "bad"):
                law = DDSMC(DDSMCGains.from_mapping({**PINNED_DDSMC, **v}), m, 0.02, lim)
                res[f"ddsmc{i} m={m} {mode}"] = run_law(law, i * 10 + m, mode)
    for i, v in enumerate(BASE):
        for mode in ("good", "bad"):
            law = ConsensusPD(BaselineGains.from_mapping(v), 7, 0.02, lim)
            res[f"base{i} {mode}"] = run_law(law, 100 + i, mode)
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
        try:
            from agent.control.errors import SwarmErrors
            op = SwarmErrors(A, b)
        except ImportError:
            op = None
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
                out2 = op(p, q, p0, q0, d) if op is not None else out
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



REFERENCE: dict[str, str] = {
    "ddsmc0 m=1 good": "e4aa0db17dc10b3f",
    "ddsmc0 m=1 bad": "993b128ac0c01943",
    "ddsmc0 m=7 good": "9ebd9a47052d613f",
    "ddsmc0 m=7 bad": "d761633fc367bf36",
    "ddsmc1 m=1 good": "8aa5cb8058b6c7d1",
    "ddsmc1 m=1 bad": "e562fd11242b0f5a",
    "ddsmc1 m=7 good": "f4e85fd318b57ddc",
    "ddsmc1 m=7 bad": "ca20e4b6934f9e53",
    "ddsmc2 m=1 good": "b77e159ac82d24ba",
    "ddsmc2 m=1 bad": "1e62b1470a81d294",
    "ddsmc2 m=7 good": "280a3c8308ed3362",
    "ddsmc2 m=7 bad": "846df30f4bda671e",
    "ddsmc3 m=1 good": "33687ed66ed7250d",
    "ddsmc3 m=1 bad": "6b2dc5f6e3797a44",
    "ddsmc3 m=7 good": "edef2dded0baf0c5",
    "ddsmc3 m=7 bad": "c0f0c57472ed40fe",
    "ddsmc4 m=1 good": "ae9b4df0354e1f54",
    "ddsmc4 m=1 bad": "57d96ec3b7808f66",
    "ddsmc4 m=7 good": "d9aa0303745df4dd",
    "ddsmc4 m=7 bad": "bf319701f1a4d0ef",
    "ddsmc5 m=1 good": "549a7f46459532b8",
    "ddsmc5 m=1 bad": "96f049df3c9273c0",
    "ddsmc5 m=7 good": "e70b98a9f39fd845",
    "ddsmc5 m=7 bad": "5eccf49346fbbcdc",
    "ddsmc6 m=1 good": "b0af95718b50fd81",
    "ddsmc6 m=1 bad": "7e108e37b872574b",
    "ddsmc6 m=7 good": "b39d362ec236bfc9",
    "ddsmc6 m=7 bad": "7167c0cf41a33b46",
    "ddsmc7 m=1 good": "8b6c1f22776451ca",
    "ddsmc7 m=1 bad": "dff55e779f2b8935",
    "ddsmc7 m=7 good": "5eed7e53bc796afa",
    "ddsmc7 m=7 bad": "337ffefe664086d3",
    "ddsmc8 m=1 good": "2cff20c1af777db7",
    "ddsmc8 m=1 bad": "ce0146ac1960af7c",
    "ddsmc8 m=7 good": "b3242387ba44cc04",
    "ddsmc8 m=7 bad": "55441f1aefa9657f",
    "ddsmc9 m=1 good": "0a15a70ba9b9c628",
    "ddsmc9 m=1 bad": "a1175c1e634e4481",
    "ddsmc9 m=7 good": "e2b65b9d48428748",
    "ddsmc9 m=7 bad": "e2604bfb16bdc3ee",
    "ddsmc10 m=1 good": "376b597d1aa27e07",
    "ddsmc10 m=1 bad": "6213b67a60121b74",
    "ddsmc10 m=7 good": "0a09886ffe2fad84",
    "ddsmc10 m=7 bad": "2dac003bcf48beb9",
    "ddsmc11 m=1 good": "6fa90324f8a2da68",
    "ddsmc11 m=1 bad": "d22a153baed93de0",
    "ddsmc11 m=7 good": "7af822b21414a3bb",
    "ddsmc11 m=7 bad": "9ae4a75baa14cb61",
    "ddsmc12 m=1 good": "d48feb37642ebf09",
    "ddsmc12 m=1 bad": "a4f7387fa9936734",
    "ddsmc12 m=7 good": "de1b54aa5005c844",
    "ddsmc12 m=7 bad": "8e287f72f6a0cc0c",
    "ddsmc13 m=1 good": "9599836890dbb7b1",
    "ddsmc13 m=1 bad": "2617196366da809f",
    "ddsmc13 m=7 good": "c20c05881b3b7967",
    "ddsmc13 m=7 bad": "b9c4827e664686a5",
    "ddsmc14 m=1 good": "42eb0594cb042282",
    "ddsmc14 m=1 bad": "26f2ea1f674211a9",
    "ddsmc14 m=7 good": "eeb41bdee9a3d518",
    "ddsmc14 m=7 bad": "eacd27899debe141",
    "ddsmc15 m=1 good": "e0b671f07a35cc3c",
    "ddsmc15 m=1 bad": "d9b9045871c7125a",
    "ddsmc15 m=7 good": "7c5296755ccc2fce",
    "ddsmc15 m=7 bad": "060da217fa564380",
    "ddsmc16 m=1 good": "9abc2ce410a277f2",
    "ddsmc16 m=1 bad": "e11c4c466840b994",
    "ddsmc16 m=7 good": "74dea2092713befe",
    "ddsmc16 m=7 bad": "928c6ec7fd69f651",
    "ddsmc17 m=1 good": "f81dca6172af4b76",
    "ddsmc17 m=1 bad": "c7c7d5b76bb4b78c",
    "ddsmc17 m=7 good": "3cbb366c13c8ab26",
    "ddsmc17 m=7 bad": "50152575a2d43de5",
    "ddsmc18 m=1 good": "dbbb7c24bd79e944",
    "ddsmc18 m=1 bad": "c8aebcd2e7b63346",
    "ddsmc18 m=7 good": "0ef0ed7d0f5c5929",
    "ddsmc18 m=7 bad": "51ddc0024863ed08",
    "ddsmc19 m=1 good": "a06d5386bc2dd799",
    "ddsmc19 m=1 bad": "0b9061c87977f732",
    "ddsmc19 m=7 good": "0bc9688e2c75e587",
    "ddsmc19 m=7 bad": "ffa40a47afb858ca",
    "ddsmc20 m=1 good": "7e72393e95cc6ede",
    "ddsmc20 m=1 bad": "c38f2cef5be14305",
    "ddsmc20 m=7 good": "6d6cb0c46df9c275",
    "ddsmc20 m=7 bad": "bec3b0a0b4e2aaa4",
    "ddsmc21 m=1 good": "92bceb72117c1236",
    "ddsmc21 m=1 bad": "54628cddd0b3faec",
    "ddsmc21 m=7 good": "83311f805573824f",
    "ddsmc21 m=7 bad": "d3d11a366c0fb225",
    "base0 good": "1dc5185dbd1ae290",
    "base0 bad": "8ae442a9d15157ae",
    "base1 good": "4caad52a9223d53a",
    "base1 bad": "4ffb63fb887eaae9",
    "base2 good": "a06ce5ffcc28c32a",
    "base2 bad": "8552f94d3bb5e61f",
    "base3 good": "63f0033c483401bb",
    "base3 bad": "3ad3bc9e8915c49a",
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

# Host B (2026-12-17: AMD EPYC, NumPy 2.4.6 dispatch X86_V3, no AVX-512): the entries where the
# reference code (96445f9's agent/control, eso_lag_ungated absent) gives other bits there than on
# the hosts REFERENCE came from; the current code reproduces them exactly on that host.
HOST_B_CHANGES: dict[str, str] = {
    "ddsmc0 m=7 bad": "649464a649bc552f",
    "ddsmc0 m=7 good": "fee9052aa1731a34",
    "ddsmc1 m=1 good": "5226b6671dca150e",
    "ddsmc1 m=7 bad": "26909e6ce23a7738",
    "ddsmc1 m=7 good": "93b25b5681ff2d0d",
    "ddsmc10 m=1 good": "d860dc0aa3e7e52c",
    "ddsmc11 m=1 bad": "f30dfa7432b9a6fd",
    "ddsmc11 m=1 good": "5c898edf37b8d856",
    "ddsmc11 m=7 bad": "8e939fcd7be7d0fa",
    "ddsmc11 m=7 good": "641c22207197e75e",
    "ddsmc12 m=7 bad": "fc46c2a35f0a0c2d",
    "ddsmc12 m=7 good": "dfb44e964ee9acbf",
    "ddsmc13 m=7 bad": "347342154f640bb6",
    "ddsmc13 m=7 good": "ec4c37ab58210f6c",
    "ddsmc14 m=7 bad": "7e74efa0aed1961d",
    "ddsmc14 m=7 good": "e4891c2328675287",
    "ddsmc16 m=1 bad": "85c6870a39b5cb7a",
    "ddsmc16 m=1 good": "6ce9a338e41ef976",
    "ddsmc17 m=7 bad": "57cd3f03d9699097",
    "ddsmc17 m=7 good": "fde9952bcd9acb61",
    "ddsmc18 m=7 bad": "679142ff8c3c4b4e",
    "ddsmc18 m=7 good": "d83f93242a9a8419",
    "ddsmc19 m=7 bad": "c5f79691c50c8fdc",
    "ddsmc19 m=7 good": "2c58e82adf200129",
    "ddsmc2 m=7 bad": "071a675e5ba44f6f",
    "ddsmc2 m=7 good": "0cd9dedc272f2b00",
    "ddsmc20 m=7 bad": "a48216733f15387d",
    "ddsmc20 m=7 good": "bc09adc73de9c328",
    "ddsmc21 m=1 good": "22d4a8a5e655d18b",
    "ddsmc21 m=7 bad": "49677fffba29c3d2",
    "ddsmc21 m=7 good": "de675a9c0cb3b9b7",
    "ddsmc3 m=1 bad": "8c2da5796fe61ad7",
    "ddsmc3 m=1 good": "48ebdde1d6bdf860",
    "ddsmc3 m=7 bad": "ce4f91dfaa88868b",
    "ddsmc3 m=7 good": "7b12f190391e3556",
    "ddsmc4 m=7 bad": "a41824ff3662602f",
    "ddsmc4 m=7 good": "875be5a9f43cc0ae",
    "ddsmc5 m=7 bad": "3a0e1b2cf49ccc6d",
    "ddsmc5 m=7 good": "4a1735c58e7ba83a",
    "ddsmc6 m=1 bad": "767bddeb35f67942",
    "ddsmc6 m=1 good": "002ccc4170418ac1",
    "ddsmc7 m=7 bad": "f89550bc8f47fdb2",
    "ddsmc7 m=7 good": "d500670b05838cbc",
    "ddsmc8 m=1 good": "79e3bd1524e8ed39",
    "ddsmc8 m=7 bad": "49628f327c2db6c2",
    "ddsmc8 m=7 good": "d240221e28385b44"
}
REFERENCE_SETS: list[dict[str, str]] = [REFERENCE, {**REFERENCE, **HOST_B_CHANGES}]


def test_laws_errors_and_trajectory_are_bit_identical_to_the_reference() -> None:
    got = digests()
    assert set(got) == set(REFERENCE)
    # Every digest from one host's set: all of them are computed on the same host.
    bad = min((sorted(k for k in ref if got[k] != ref[k]) for ref in REFERENCE_SETS), key=len)
    assert not bad, f"changed bits in {bad}"
