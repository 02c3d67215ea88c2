"""The gain variants both equivalence tests run: per-drone vs vectorised (test_scalar.py) and the
vectorised laws against their pinned digests (test_law_identical.py).

One list, so the two tests cannot drift apart: every branch of the flying law (each gain at a value
that switches a part off or changes its form) appears once. Research variants (the paper's literal
forms, decided ablations, the MFAC comparator's estimator) are not gains of the flying law; they live
in sitl/ablation.py and are tested there.
"""

from __future__ import annotations

from typing import Any

INF = float("inf")

DDSMC_VARIANTS: list[dict[str, Any]] = [
    {},                                                          # the default law, as it flies
    {"eta": 0.0},                                                # Φ̂ frozen
    {"h_p": 0.0},                                                # no observer
    {"lambda_sp": 0.0},                                          # no switching term
    {"eso_lag_s": 0.0},                                          # one-step predictor (no lag model)
    {"phi_bounds": (-INF, INF), "dead_zone": 0.0, "filter_time_s": 0.0},  # Eq. 17 without its guards
    {"learn_gate_m": None},                                      # learning never gated
    {"learn_gate_m": 0.2},                                       # a tight gate
    {"lam": 12.0, "lam_filter_s": 0.0}, {"lam": 5.0},
    {"k2p": 0.0, "k2q": 0.0},                                    # no finite-time term
    {"b1p": 0.5, "b2p": 0.3, "b1q": 0.1, "b2q": 0.2, "lambda_sq": 0.2},
    {"lambda_sp": 2.0, "boundary": 0.02, "s_limit": 0.5},        # a switching term that acts
    {"h_q": 0.1, "eso_lag_s": 0.0},                              # velocity-row observer
    {"k1p": 2.5, "k1q": 1.5, "h_p": 2e-4, "eta": 0.5},          # the paper's printed gains
    {"mu": 1.0, "delta": 0.5, "eso_limit": 0.3},
    {"model_delay_s": 0.1},                                      # dead time in the data model
    {"model_delay_s": 0.2, "eso_lag_s": 0.0, "learn_gate_m": None},
]

BASELINE_VARIANTS: list[dict[str, Any]] = [
    {}, {"accel_filter_s": 0.0},
    {"h_i": 0.32},                                               # baseline+I: DDSMC's integral path
    {"h_i": 0.5, "i_limit": 0.1, "i_gate_m": None, "i_delay_s": 0.06, "i_lag_s": 0.0},
]

MFAC_VARIANTS: list[dict[str, Any]] = [{}, {"eta": 0.0}, {"eta": 1.0, "phi_bounds": (0.2, 5.0), "learn_gate_m": None}]


def variant_id(v: dict[str, Any]) -> str:
    """A readable pytest id: the gains it sets, or `defaults`."""
    return ",".join(f"{k}={v[k]}" for k in v) or "defaults"
