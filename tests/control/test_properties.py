"""Property tests: any finite input gives a finite, bounded command; any NaN gives a safe zero."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agent.control.factory import make_law
from agent.control.law import CommandLimits, LawInputs

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
LIM = CommandLimits(max_speed_mps=8.0, max_vertical_speed_mps=3.0)


def _inputs(a: np.ndarray, deg: float) -> LawInputs:
    return LawInputs(a[:, 0:3], a[:, 3:6], a[:, 6:9], np.full(a.shape[0], deg), a[:, 9:12])


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["ddsmc", "baseline", "mfac"]),
       st.lists(arrays(np.float64, (2, 12), elements=finite), min_size=1, max_size=8),
       st.sampled_from([1.0, 2.0, 3.0]))
def test_finite_inputs_give_bounded_commands(kind: str, seq: list[np.ndarray], deg: float) -> None:
    law = make_law(kind, None, 2, 0.02, LIM)
    for a in seq:
        out = law.step(_inputs(a, deg))
        assert np.all(np.isfinite(out.command))
        assert np.all(np.hypot(out.command[:, 0], out.command[:, 1]) <= 8.0 + 1e-9)
        assert np.all(np.abs(out.command[:, 2]) <= 3.0 + 1e-9)
        assert out.valid.all()


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["ddsmc", "baseline", "mfac"]), arrays(np.float64, (1, 12), elements=finite),
       st.integers(0, 11), st.sampled_from([np.nan, np.inf, -np.inf]))
def test_non_finite_input_gives_zero(kind: str, a: np.ndarray, where: int, bad: float) -> None:
    law = make_law(kind, None, 1, 0.02, LIM)
    law.step(_inputs(np.zeros((1, 12)), 1.0))
    a = a.copy()
    a[0, where] = bad
    out = law.step(_inputs(a, 1.0))
    assert np.array_equal(out.command, np.zeros((1, 3)))
    assert not out.valid[0]
