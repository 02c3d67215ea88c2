"""The per-drone reference law equals the vectorised law, for every variant in law_variants.py."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.control.ddsmc import DDSMC, DDSMCGains
from agent.control.law import CommandLimits, LawInputs
from agent.control.scalar import ScalarDDSMC
from tests.control.law_variants import DDSMC_VARIANTS, variant_id

DT = 0.02
LIM = CommandLimits(max_speed_mps=5.0, max_vertical_speed_mps=2.0)


def run_both(gains: DDSMCGains, seq: list[tuple]) -> None:
    vec = DDSMC(gains, 1, DT, LIM)
    sca = ScalarDDSMC(gains, DT, LIM)
    for k, (xi_p, xi_q, eps, deg, xi_d) in enumerate(seq):
        out = vec.step(LawInputs(np.array([xi_p]), np.array([xi_q]), np.array([eps]), np.array([deg]),
                                 np.array([xi_d])))
        cmd, valid, sat, diag = sca.step(list(xi_p), list(xi_q), list(eps), deg, list(xi_d))
        assert valid == bool(out.valid[0]) and sat == bool(out.saturated[0]), k
        assert np.allclose(cmd, out.command[0], rtol=1e-9, atol=1e-9), (k, cmd, out.command[0])
        assert set(diag) == set(out.diagnostics), k
        for key in diag:
            assert np.allclose(diag[key], out.diagnostics[key][0], rtol=1e-9, atol=1e-9), (k, key)


def trajectory(rng: np.random.Generator, n: int, nan_at: int | None = None) -> list[tuple]:
    """A drone converging on its slot with noise, sometimes saturating, with topology changes."""
    seq = []
    xp = rng.normal(size=3) * 2.0
    for k in range(n):
        xp = xp * 0.97 + rng.normal(size=3) * 0.01
        xq = rng.normal(size=3) * 0.2
        eps = np.array([1.0, 0.3, 0.0]) + rng.normal(size=3) * 0.05
        deg = 2.0 if (k // 40) % 2 else 1.0
        xd = np.array([0.0, -2.0, 0.0]) * deg
        if nan_at is not None and k == nan_at:
            xp = xp.copy()
            xp[1] = np.nan
            seq.append((xp, xq, eps, deg, xd))
            xp = rng.normal(size=3)
            continue
        seq.append((xp.copy(), xq, eps, deg, xd))
    return seq


@pytest.mark.parametrize("variant", DDSMC_VARIANTS, ids=variant_id)
def test_scalar_equals_vectorised(variant: dict) -> None:
    rng = np.random.default_rng(5)
    run_both(DDSMCGains.from_mapping(variant), trajectory(rng, 200, nan_at=120))


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(DDSMC_VARIANTS), st.integers(0, 2**31 - 1),
       st.lists(st.floats(-50, 50, allow_nan=False), min_size=15, max_size=15))
def test_scalar_equals_vectorised_on_arbitrary_inputs(variant: dict, seed: int, raw: list[float]) -> None:
    rng = np.random.default_rng(seed)
    seq = [(np.array(raw[0:3]), np.array(raw[3:6]), np.array(raw[6:9]), 1.0 + abs(raw[9]) % 3, np.array(raw[12:15]))]
    seq += trajectory(rng, 30)
    run_both(DDSMCGains.from_mapping(variant), seq)


def test_scalar_snapshot_restore_is_exact() -> None:
    rng = np.random.default_rng(2)
    seq = trajectory(rng, 80)
    a = ScalarDDSMC(DDSMCGains(), DT)
    for x in seq[:40]:
        a.step(*[list(v) if isinstance(v, np.ndarray) else v for v in x])
    b = ScalarDDSMC(DDSMCGains(), DT)
    b.restore(a.snapshot())
    for x in seq[40:]:
        args = [list(v) if isinstance(v, np.ndarray) else v for v in x]
        assert a.step(*args) == b.step(*args)
