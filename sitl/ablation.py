"""Research variants of the DDSMC law: the paper's literal forms and the ablations behind its readings.

The flying law (agent/control/ddsmc.py, scalar.py) has one form; each reading docs/controller.md
decided (A5-A16) is measured against the alternative it rejected, and those alternatives live here,
not among the law's gains, so none of them ships as a flight option. They reach into the law only
through its public seams: the `estimator` and `observer` arguments and the `learning_masks`,
`model_input` and `equivalent_denominator` methods.

`REPORT_ABLATIONS` is the list the paper suite's ablation table flies (sitl/experiment.py, §5), and
`Ablation.factory()` the law builder `sitl.batch.simulate(law_factory=...)` takes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from agent.control.ddsmc import DDSMC, DDSMCGains
from agent.control.estimator import EstimatorGains, PseudoJacobianEstimator
from agent.control.factory import LawFactory, make_law
from agent.control.law import BoolArray, CommandLimits, FloatArray, FormationLaw, LawInputs, LawOutput
from agent.control.observer import ExtendedStateObserver, ObserverGains
from sitl.scenario import Scenario

INF = float("inf")


class PrintedObserver(ExtendedStateObserver):
    """Eq. 20 as printed, in either or both of its literal forms:

    * `order = 1`: d̂(k) = d̂(k-1) + H (y(k) - ŷ(k)), a first-order filter of the innovation
      (the flying observer is the second-order ESO, A15);
    * `delta = True`: the predictor ŷ = (Φ̂ + δ) u + d̂ (the flying one predicts with Φ̂ u, A6).
    """

    def __init__(self, gains: ObserverGains, m: int, dt: float, order: int, delta: float) -> None:
        if order not in (1, 2):
            raise ValueError("observer order must be 1 or 2")
        super().__init__(gains, m, dt)
        self.order = order
        self._delta_full = np.full((m, 6), delta)

    def update(self, y_norm: FloatArray, u_prev: FloatArray, phi_prev: FloatArray, learn: BoolArray | None,
               advance: BoolArray | None) -> FloatArray:
        if not self.enabled:
            return self.d_hat
        u = self.lagged_input(u_prev, advance)
        y_pred = (phi_prev + self._delta_full) * u + self.d_hat
        lim = self.gains.limit
        if self.order == 2:
            w = self._omb1_full * self.w + (y_norm - y_pred)
            d_new = np.minimum(np.maximum(self.d_hat + self._beta2_full * w, -lim), lim)
            self.w = w if learn is None else np.where(learn, w, self.w)
        else:
            d_new = np.minimum(np.maximum(self.d_hat + self.H * (y_norm - y_pred), -lim), lim)
        self.d_hat = d_new if learn is None else np.where(learn, d_new, self.d_hat)
        return self.d_hat


class NormedEstimator(PseudoJacobianEstimator):
    """Eq. 17 with its projection normalised by μ + ||u||² over the adapted channels ("row", the
    flying law), over all six channels as printed ("vector"), or by μ + u_l² per channel ("channel")."""

    def __init__(self, gains: EstimatorGains, m: int, dt: float, norm: str) -> None:
        if norm not in ("channel", "row", "vector"):
            raise ValueError(f"unknown Eq. 17 norm {norm!r}")
        super().__init__(gains, m, dt)
        self.norm = norm

    def projection_denominator(self, u: FloatArray) -> FloatArray:
        if self.norm == "row":
            return super().projection_denominator(u)
        if self.norm == "channel":
            den: FloatArray = u * u + self.gains.mu
            return den
        n2: FloatArray = np.sum(u * u, axis=1, keepdims=True) + self.gains.mu
        return n2


@dataclass(frozen=True)
class Form:
    """What a variant changes in the law's structure (every field's default is the flying law)."""

    observer_order: int = 2
    """1: Eq. 20 as printed, first order on the increment (A15)."""
    observer_delta: bool = False
    """The ESO predicts with (Φ̂ + δ) u, as printed (A6)."""
    lag_follows_learning: bool = False
    """The observer's lagged-input state freezes with d̂ outside the gate (before A16)."""
    delta_in_equivalent: bool = False
    """(Φ̂ + δ)^-1 in the equivalent control, as printed (A5)."""
    model_input_row: bool = False
    """The position row's data-model input is u_p, as printed, not the setpoint sent (A11)."""
    adapt_velocity_row: bool = False
    """Eq. 17 on the velocity row too (A10)."""
    gate_estimator: bool = True
    """False: Φ̂ learns outside the learning gate and through saturation (only the ESO is gated)."""
    freeze_saturated: bool = True
    """False: no freeze after a saturated command."""
    eq17_norm: str = "row"
    """Eq. 17's denominator: "row" μ + ||u_p||² over the adapted position row (the flying law);
    "channel" μ + u_l², channel by channel; "vector" μ + ||u||² over all six channels, as printed."""
    position_feedforward_paper: bool = False
    """Y_p = ξ_p + (λ/l̄) ε(k-1) as printed, instead of the neighbours' displacement Ts ε."""


class AblatedDDSMC(DDSMC):
    """The vectorised law with a `Form`: its components and seams replaced where the form says."""

    def __init__(self, gains: DDSMCGains, m: int, dt: float, limits: CommandLimits | None, form: Form) -> None:
        self.form = form
        estimator = None
        if form.adapt_velocity_row or form.eq17_norm != "row":
            rows = (True, True) if form.adapt_velocity_row else (True, False)
            estimator = NormedEstimator(replace(gains.estimator_gains(), rows=rows), m, dt, form.eq17_norm)
        observer = None
        if form.observer_order != 2 or form.observer_delta:
            observer = PrintedObserver(gains.observer_gains(), m, dt, form.observer_order,
                                       gains.delta if form.observer_delta else 0.0)
        super().__init__(gains, m, dt, limits, estimator=estimator, observer=observer)

    def learning_masks(self, hist: BoolArray | None, gate: BoolArray | None, saturated_prev: BoolArray | None
                       ) -> tuple[BoolArray | None, BoolArray | None, BoolArray | None]:
        f = self.form
        learn = hist
        extras = (gate, None if (saturated_prev is None or not f.freeze_saturated) else ~saturated_prev)
        for extra in extras:
            if extra is not None:
                learn = extra if learn is None else learn & extra
        return (learn if f.gate_estimator else hist), learn, (learn if f.lag_follows_learning else hist)

    def model_input(self, command: FloatArray, u: FloatArray) -> FloatArray:
        return u if self.form.model_input_row else super().model_input(command, u)

    def position_feedforward(self, eps: FloatArray, dyd_q: FloatArray) -> FloatArray:
        if self.form.position_feedforward_paper:
            return dyd_q.copy()
        return super().position_feedforward(eps, dyd_q)

    def equivalent_denominator(self, phi0: FloatArray, phi: FloatArray) -> FloatArray:
        if self.form.delta_in_equivalent:
            den: FloatArray = phi0 * (phi + self.gains.delta)
            return den
        return super().equivalent_denominator(phi0, phi)


@dataclass(frozen=True)
class Ablation:
    """One row of the ablation table: a law (`kind`), gain overrides and a structural form."""

    label: str
    kind: str = "ddsmc"
    gains: Mapping[str, Any] = field(default_factory=dict)
    form: Form | None = None

    def factory(self) -> LawFactory:
        """A builder with make_law's signature: the scenario's gains, then this row's on top."""

        def build(kind: str, gains: dict[str, Any] | None, m: int, dt: float,
                  limits: CommandLimits | None = None) -> FormationLaw:
            merged = {**(gains or {}), **self.gains}
            if self.form is None:
                return make_law(self.kind, merged, m, dt, limits)
            if self.kind != "ddsmc":
                raise ValueError(f"{self.label}: a form applies to the ddsmc law, not {self.kind}")
            return AblatedDDSMC(DDSMCGains.from_mapping(merged), m, dt, limits, self.form)

        return build


REPORT_ABLATIONS: list[Ablation] = [
    Ablation("DDSMC (all parts)"),
    Ablation("without PJM adaptation (Φ̂ frozen, η = 0)", gains={"eta": 0.0}),
    Ablation("without ESO (h = 0)", gains={"h_p": 0.0, "h_q": 0.0}),
    Ablation("without switching term (λ_s = 0)", gains={"lambda_sp": 0.0, "lambda_sq": 0.0}),
    Ablation("ESO as printed: first-order on the increment (Eq. 20, A15)", form=Form(observer_order=1)),
    Ablation("ESO as printed: one-step predictor (no lag, A7)", gains={"eso_lag_s": 0.0}),
    Ablation("ESO as printed: predictor with (Φ̂+δ)u (A6)", form=Form(observer_delta=True)),
    Ablation("ESO lag state frozen with d̂ outside the gate (before A16)", form=Form(lag_follows_learning=True)),
    Ablation("Eq. 17 as printed: no bounds, no dead zone, no filter (A9)",
             gains={"phi_bounds": (-INF, INF), "dead_zone": 0.0, "filter_time_s": 0.0}),
    Ablation("Eq. 17 on the velocity row too (A10)", form=Form(adapt_velocity_row=True)),
    Ablation("Eq. 17 normalised by μ + u_l² per channel (A18)", form=Form(eq17_norm="channel")),
    Ablation("Eq. 17 normalised by μ + ||u||² over all six channels, as printed (A18)",
             form=Form(eq17_norm="vector")),
    Ablation("Y_p = ξ_p + (λ/l̄) ε as printed (A20)", form=Form(position_feedforward_paper=True)),
    Ablation("no low-pass on ε in the λ term (A21)", gains={"lam_filter_s": 0.0}),
    Ablation("switching at Theorem 1's level, λ_s = 3 m/s > p95 ||Δd|| (A17)", gains={"lambda_sp": 3.0}),
    Ablation("data-model input u_p as printed (A11)", form=Form(model_input_row=True)),
    Ablation("Φ̂ learns outside the gate and through saturation", form=Form(gate_estimator=False)),
    Ablation("no freeze after a saturated command", form=Form(freeze_saturated=False)),
    Ablation("(Φ̂+δ)⁻¹ in the equivalent control, as printed (A5)", form=Form(delta_in_equivalent=True)),
    Ablation("standard MFAC estimator", kind="mfac"),
    Ablation("baseline (consensus PD)", kind="baseline"),
]


class _Counting:
    """A law wrapper that counts, over every drone and sample, how often Φ̂ and d̂ sit at their bounds
    (the law's `phi_clamped`, `d_hat_clamped` diagnostics) and collects the observer's one-step
    errors |Δd| (position row, per drone) where it learned."""

    def __init__(self, inner: FormationLaw) -> None:
        self.inner = inner
        self.m, self.dt = inner.m, inner.dt
        self.phi_samples = self.d_samples = 0
        self.phi_at = 0.0
        self.d_at = 0.0
        self.delta_d: list[FloatArray] = []
        obs = getattr(inner, "observer", None)
        self._obs = obs if hasattr(obs, "one_minus_beta1") else None
        self._w = None if self._obs is None else self._obs.w.copy()

    def reset(self) -> None:
        self.inner.reset()

    def reset_history(self) -> None:
        self.inner.reset_history()

    def snapshot(self) -> dict[str, object]:
        return self.inner.snapshot()

    def restore(self, snap: dict[str, object]) -> None:
        self.inner.restore(snap)

    def step(self, inputs: LawInputs) -> LawOutput:
        out = self.inner.step(inputs)
        d = out.diagnostics
        if "phi_clamped" in d:
            self.phi_samples += 1
            self.phi_at += float(d["phi_clamped"].mean())
        if "d_hat_clamped" in d:
            self.d_samples += 1
            self.d_at += float(d["d_hat_clamped"].mean())
        if self._obs is not None and self._w is not None:
            w = self._obs.w
            moved = (w[:, :3] != self._w[:, :3]).any(axis=1)
            if moved.any():
                nu = w[:, :3] - self._obs.one_minus_beta1[:, :3] * self._w[:, :3]
                self.delta_d.append(np.linalg.norm(nu[moved], axis=1))
            self._w = w.copy()
        return out


def measure(scenario: Scenario, ablation: Ablation) -> dict[str, Any]:
    """The tuning objective J (sitl/tuning.py), the flight metrics, the fraction of drone-samples with
    Φ̂ / d̂ at a bound, and |Δd| percentiles (m/s) for one variant on the scenario's seeds."""
    from sitl.batch import simulate
    from sitl.tuning import objective_of

    box: list[_Counting] = []
    build = ablation.factory()

    def counted(kind: str, gains: dict[str, Any] | None, m: int, dt: float,
                limits: CommandLimits | None = None) -> FormationLaw:
        box.append(_Counting(build(kind, gains, m, dt, limits)))
        return box[-1]

    res = simulate(scenario, ablation.kind, law_factory=counted)
    law = box[-1]
    dd = np.concatenate(law.delta_d) if law.delta_d else np.array([np.nan])
    return {"J": objective_of(res), "steady_m": res.metrics["steady_error_m"], "settle_s": res.metrics["settle_time_s"],
            "gust_peak_m": res.metrics["peak_gust_error_m"], "phi_at_bound": law.phi_at / max(law.phi_samples, 1),
            "d_hat_at_limit": law.d_at / max(law.d_samples, 1), "delta_d_p50": float(np.percentile(dd, 50)),
            "delta_d_p95": float(np.percentile(dd, 95))}


def main(argv: list[str]) -> int:
    """python -m sitl.ablation SCENARIO [--gains JSON] [SUBSTRING ...]: measure the report's rows
    (those whose label contains a SUBSTRING; all by default) with the gains JSON on top of each."""
    import json
    import sys

    from sitl.report import fmt, markdown_table
    from sitl.scenario import load_scenario

    args = list(argv)
    extra: dict[str, Any] = {}
    if "--gains" in args:
        i = args.index("--gains")
        extra = json.loads(args[i + 1])
        del args[i:i + 2]
    if not args:
        print(main.__doc__, file=sys.stderr)
        return 2
    scenario = load_scenario(args[0])
    rows = []
    for abl in REPORT_ABLATIONS:
        if args[1:] and not any(s in abl.label for s in args[1:]):
            continue
        gains = dict(abl.gains) if abl.kind == "baseline" else {**extra, **abl.gains}
        r = measure(scenario, replace(abl, gains=gains))
        rows.append([abl.label, fmt(r["J"], 4), fmt(r["steady_m"], 4), fmt(r["settle_s"], 2), fmt(r["gust_peak_m"], 4),
                     f"{100 * r['phi_at_bound']:.1f} %", f"{100 * r['d_hat_at_limit']:.1f} %",
                     f"{fmt(r['delta_d_p50'], 2)} / {fmt(r['delta_d_p95'], 2)}"])
        print(f"{abl.label}: J {r['J']:.4f}", file=sys.stderr, flush=True)
    print(markdown_table(["variant", "J", "steady (m)", "settle (s)", "gust peak (m)", "Φ̂ at bound",
                          "d̂ at limit", "|Δd| p50 / p95 (m/s)"], rows))
    return 0


if __name__ == "__main__":
    import sys as _sys

    raise SystemExit(main(_sys.argv[1:]))
