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
    {  # host B (AMD EPYC, NumPy 2.4 dispatch X86_V3, no AVX-512): every law with its defaults tuned
        # on the loop through the agent (tuning.yaml: PX4 plant + 40 ms, PX4 SITL estimate), data model
        # 0.55 s lag + 0.16 s dead time
        "ddsmc0 m=1 good": "eb5a4d34cb98cbbd",
        "ddsmc0 m=1 bad": "8e77655f14a52994",
        "ddsmc0 m=7 good": "79331bca47094fe0",
        "ddsmc0 m=7 bad": "c06df526162a2325",
        "ddsmc1 m=1 good": "8feb6aab23bc7628",
        "ddsmc1 m=1 bad": "4d908580d6981596",
        "ddsmc1 m=7 good": "46e6eaa69a157fc7",
        "ddsmc1 m=7 bad": "cf854db01f1218cf",
        "ddsmc2 m=1 good": "6ffa538c45407ec4",
        "ddsmc2 m=1 bad": "c70e3f704fc00fbb",
        "ddsmc2 m=7 good": "25244aa11d0fdca8",
        "ddsmc2 m=7 bad": "b4c9b0040f437c13",
        "ddsmc3 m=1 good": "ccfb38b6ec396027",
        "ddsmc3 m=1 bad": "f15fa43539902046",
        "ddsmc3 m=7 good": "477a0be2ae3d694c",
        "ddsmc3 m=7 bad": "5518f0d35aa26d96",
        "ddsmc4 m=1 good": "1cfe859091351960",
        "ddsmc4 m=1 bad": "0d11ce9c45e5a27e",
        "ddsmc4 m=7 good": "a639663f5dfb11a4",
        "ddsmc4 m=7 bad": "fd955d645cafff7f",
        "ddsmc5 m=1 good": "441312e2dbcbee2a",
        "ddsmc5 m=1 bad": "1b6b222637006be9",
        "ddsmc5 m=7 good": "2f35b8aeca436bbb",
        "ddsmc5 m=7 bad": "74252f568d51ff88",
        "ddsmc6 m=1 good": "8bb8661f7ca71626",
        "ddsmc6 m=1 bad": "c4d6f2735d4797dc",
        "ddsmc6 m=7 good": "003b08c2510ffd0e",
        "ddsmc6 m=7 bad": "ae2a9bf5c24c52c1",
        "ddsmc7 m=1 good": "05889dffc4f2525f",
        "ddsmc7 m=1 bad": "a02ce880f8f4f617",
        "ddsmc7 m=7 good": "80fa4b50e7a45631",
        "ddsmc7 m=7 bad": "0ac19b793f9d8900",
        "ddsmc8 m=1 good": "4e049ba2d06ba230",
        "ddsmc8 m=1 bad": "ecb12d19b9b02615",
        "ddsmc8 m=7 good": "8b55569fef6e89db",
        "ddsmc8 m=7 bad": "aef46430896f0071",
        "ddsmc9 m=1 good": "dcbb92880ff35567",
        "ddsmc9 m=1 bad": "4e4c3c6870746fa2",
        "ddsmc9 m=7 good": "b6a24b79827ef2a7",
        "ddsmc9 m=7 bad": "e58efabe8af9317e",
        "ddsmc10 m=1 good": "c08cb4a55c281685",
        "ddsmc10 m=1 bad": "1fded5e2b14a7d42",
        "ddsmc10 m=7 good": "8130e799b0749b5b",
        "ddsmc10 m=7 bad": "7a4ceb24142d8b03",
        "ddsmc11 m=1 good": "2bbc9fd22e521252",
        "ddsmc11 m=1 bad": "c53e1b1e0bbd56ed",
        "ddsmc11 m=7 good": "fb699e7e32b9eceb",
        "ddsmc11 m=7 bad": "8d1a0c7f700f38e9",
        "ddsmc12 m=1 good": "a7819086d8e4eadf",
        "ddsmc12 m=1 bad": "25d96a95e8403907",
        "ddsmc12 m=7 good": "5b45f98cb7ff430b",
        "ddsmc12 m=7 bad": "f03218f15a2abe75",
        "ddsmc13 m=1 good": "e1d3c5b8e3cf7b4b",
        "ddsmc13 m=1 bad": "f09d60405b7f7dbf",
        "ddsmc13 m=7 good": "41f0f9014be1e0dc",
        "ddsmc13 m=7 bad": "36d70b891e9234e8",
        "ddsmc14 m=1 good": "2afbde0eebfa6446",
        "ddsmc14 m=1 bad": "85dc5a1ead65581d",
        "ddsmc14 m=7 good": "3672097324f582e9",
        "ddsmc14 m=7 bad": "dffaafd945ee40d3",
        "ddsmc15 m=1 good": "bfd5312efda2274d",
        "ddsmc15 m=1 bad": "e7b8cfaf65bceab5",
        "ddsmc15 m=7 good": "3ab916503ba80bac",
        "ddsmc15 m=7 bad": "306d3039fbb8e70a",
        "ddsmc16 m=1 good": "c3695027980ad9db",
        "ddsmc16 m=1 bad": "09f15a96d45bb76b",
        "ddsmc16 m=7 good": "6493d695012ec7c5",
        "ddsmc16 m=7 bad": "051b03ce6477593f",
        "ddsmc17 m=1 good": "343ea95ca3041a35",
        "ddsmc17 m=1 bad": "c56f54f9714910ee",
        "ddsmc17 m=7 good": "20766e1375f41ac0",
        "ddsmc17 m=7 bad": "c799b1da0d730a6d",
        "baseline0 m=1 good": "fda4e8a9cf87c821",
        "baseline0 m=1 bad": "de82623cd0b97e6c",
        "baseline0 m=7 good": "76cdd43072971e33",
        "baseline0 m=7 bad": "6f69a9a761bb84db",
        "baseline1 m=1 good": "fddf3cf2556b6b39",
        "baseline1 m=1 bad": "b2effd312e24dd68",
        "baseline1 m=7 good": "ecddabcd702f2d20",
        "baseline1 m=7 bad": "93e318d9d8fd3e42",
        "baseline2 m=1 good": "a4447759c1e0a259",
        "baseline2 m=1 bad": "c148a87f3b362d1d",
        "baseline2 m=7 good": "0d22701ef6dd3fe7",
        "baseline2 m=7 bad": "098788089326abeb",
        "baseline3 m=1 good": "7e21f0b8927c2e0e",
        "baseline3 m=1 bad": "f8f4de557a608d73",
        "baseline3 m=7 good": "8b2f6a4526566fdc",
        "baseline3 m=7 bad": "bcc1aae09e6af38a",
        "mfac0 m=1 good": "f96ae434e7e6512a",
        "mfac0 m=1 bad": "6c484705767917a6",
        "mfac0 m=7 good": "53787b4fcc77f6cf",
        "mfac0 m=7 bad": "f83de4506394c866",
        "mfac1 m=1 good": "97f7e63d92ef31c6",
        "mfac1 m=1 bad": "a70fcfb430f56d6f",
        "mfac1 m=7 good": "458ae8c14165ed11",
        "mfac1 m=7 bad": "921ec843a8781b34",
        "mfac2 m=1 good": "f50f980a13540ee3",
        "mfac2 m=1 bad": "a65893dca6f02c33",
        "mfac2 m=7 good": "bc2c9c770d4c897f",
        "mfac2 m=7 bad": "75bb1c3b58dca4e2",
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
