"""One tuning procedure for every controller: the same objective, search and budget.

Deterministic, the same for every controller, in two stages of half the budget each: first the
gains every law shares in meaning (proportional rate, velocity feedback), then all free gains
from there. In a stage, a third of its budget samples the log-box on a Halton sequence (plus the
initial point; stage 2 skips this); from the best point, a pattern search
tries each free gain multiplied (then divided) by a factor and keeps stepping that way while it
improves; when a full sweep improves nothing the factor shrinks (2 -> √2 -> 2^¼ ...). Stops
after `budget` evaluations. The objective is
measured on the tuning scenario's seeds only (the paper suite reports on other seeds):

    J = mean_t error(t) + 2 · mean_{t >= 15 s} error(t) + 0.02 · settle_time_s + 0.5 · peak_gust_error
                                                   (settle = duration if never; 1e3 if diverged)

on the formation error of the estimates the drones fly on (what a law can act on, and what the
paper's table reports; the truth adds the estimator's own error, the same for every law: in the
tuning scenario truth and estimate errors move together, truth ≈ estimate + 0.17 m, measured over
gain scalings). Settling is to within max(0.1 m, 1.25 x the steady error) of the smoothed curve:
on PX4's estimate the floor can sit near 0.1 m itself.

so the transient, the steady state, the response time and the rejection of the gust all count
(0.02 m per second of settling: one second slower costs as much as 1 cm more steady error. An
earlier weight of 0.005 made a second of settling worth less than the 5 mm steady-error floor,
and the tuner bought gust peak with settling time: DDSMC settled 17 % slower than the baseline.
Both controllers were retuned with the new weight, docs/controller.md; the gust term is what a
disturbance-rejection controller is for: without it, the nominal plant, whose velocity loop
already integrates, gives an observer nothing to earn and the tuning would switch it off).
`python -m sitl.tuning` reruns the tuning that produced the defaults in
agent/control/{ddsmc,baseline}.py and prints the table.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.control.baseline import BASELINE_I_GAINS, BaselineGains
from agent.control.ddsmc import DDSMCGains
from agent.control.factory import LawFactory
from agent.control.mfac import MFAC_DEFAULTS
from sitl.batch import BatchResult, simulate
from sitl.metrics import GUST_WINDOW_S, SETTLE_THRESHOLD_M, stays_below_from
from sitl.scenario import Scenario, load_scenario


@dataclass(frozen=True)
class FreeGain:
    name: str
    initial: float
    lo: float
    hi: float


@dataclass
class TuningResult:
    controller: str
    gains: dict[str, Any]
    objective: float
    evaluations: int
    history: list[tuple[dict[str, Any], float]] = field(default_factory=list)


SETTLE_WEIGHT = 0.02  # m per second of settling (see the module docstring for why not 0.005)


def objective(scenario: Scenario, controller: str, gains: dict[str, Any] | None,
              law_factory: LawFactory | None = None) -> float:
    """J on the scenario's seeds (`law_factory`: a research variant's builder, sitl/ablation.py)."""
    return objective_of(simulate(scenario, controller, gains=gains, law_factory=law_factory))


def objective_of(res: BatchResult) -> float:
    """J of one batch result (the formula in the module docstring), on the estimate-based error."""
    if res.metrics["diverged"] or res.errors_estimate is None:
        return 1e3
    seeds = res.metrics.get("seeds") or list(res.scenario.seeds)
    return objective_of_curve(res.t, res.errors_estimate.mean(axis=0), res.scenario, seeds)


def objective_of_curve(t: np.ndarray, curve: np.ndarray, scenario: Scenario, seeds: list[int] | None = None) -> float:
    """J of one seed-mean error curve over `seeds` (default the scenario's); see the module docstring.
    With seeds that vary gust times the curve is judged up to the earliest seed's event."""
    tail = curve[t >= 15.0]
    steady = float(tail.mean()) if tail.size else 0.0
    flown = [scenario.for_seed(s) for s in (seeds or scenario.seeds)]
    events = sorted({e for sc in flown for e in sc.event_times()})
    first_event = min([e for e in events if e > 0], default=scenario.duration_s + 1.0)
    band = max(SETTLE_THRESHOLD_M, 1.25 * steady)
    settle = stays_below_from(t, curve, 0.0, first_event, band)
    settle = scenario.duration_s if settle is None else settle
    gusts = [g.t_s for sc in flown for g in sc.wind.all_gusts()]
    gust = 0.0
    if gusts:
        w = (t >= min(gusts)) & (t <= min(gusts) + GUST_WINDOW_S)
        gust = float(curve[w].max()) if w.any() else 0.0
    return float(curve.mean() + 2.0 * steady + SETTLE_WEIGHT * settle + 0.5 * gust)


def _halton(index: int, base: int) -> float:
    f, r = 1.0, 0.0
    while index > 0:
        f /= base
        r += f * (index % base)
        index //= base
    return r


_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19)


def coordinate_search(evaluate: Callable[[dict[str, Any]], float], free: list[FreeGain],
                      fixed: dict[str, Any], budget: int, controller: str,
                      global_fraction: float = 1.0 / 3.0, halton_start: int = 1) -> TuningResult:
    """A third of the budget on a Halton sample of the log-box (plus the initial point), the rest on a
    pattern search from the best point, with line steps: a successful direction is followed until it
    stops paying. If the pattern search converges with budget left, the Halton sequence continues
    (from `halton_start` past the points already drawn) until a point beats the best, and the
    pattern search restarts there: a converged search with unspent budget had stopped in a local
    minimum (measured: the baseline's search stopped after 61 of 96 evaluations at a J 4 % worse
    than a point it never tried)."""
    history: list[tuple[dict[str, Any], float]] = []
    current = {g.name: g.initial for g in free}
    best = evaluate({**fixed, **current})
    history.append((dict(current), best))
    n_eval = 1

    def halton_point(k: int) -> dict[str, float]:
        return {g.name: float(math.exp(math.log(g.lo) + _halton(k, _PRIMES[i]) * (math.log(g.hi) - math.log(g.lo))))
                for i, g in enumerate(free)}

    n_global = max(0, int(budget * global_fraction))
    next_halton = max(halton_start, n_global)
    for k in range(halton_start, halton_start + n_global - 1):
        point = halton_point(k)
        value = evaluate({**fixed, **point})
        n_eval += 1
        history.append((dict(point), value))
        if value < best:
            best, current = value, point
    factor = 2.0

    def trial_of(name: str, value: float) -> tuple[dict[str, float], float] | None:
        nonlocal n_eval
        g = next(x for x in free if x.name == name)
        v = float(np.clip(value, g.lo, g.hi))
        if n_eval >= budget or math.isclose(v, current[name]):
            return None
        trial = dict(current)
        trial[name] = v
        result = evaluate({**fixed, **trial})
        n_eval += 1
        history.append((dict(trial), result))
        return trial, result

    while n_eval < budget:
        improved = False
        for g in free:
            for direction in (factor, 1.0 / factor):
                moved = False
                while True:
                    t = trial_of(g.name, current[g.name] * direction)
                    if t is None or t[1] >= best:
                        break
                    current, best, moved, improved = t[0], t[1], True, True
                if moved:
                    break
        if not improved:
            factor = math.sqrt(factor)
            if factor < 1.05:
                # Converged: spend what is left on the Halton sequence; restart from a better point.
                while n_eval < budget:
                    point = halton_point(next_halton)
                    next_halton += 1
                    value = evaluate({**fixed, **point})
                    n_eval += 1
                    history.append((dict(point), value))
                    if value < best:
                        best, current, factor = value, point, 2.0
                        break
    return TuningResult(controller, {**fixed, **{k: round(v, 4) for k, v in current.items()}}, best, n_eval, history)


# Bounds are design ranges, not results: the observer gain h (per step) spans observer time constants
# from 4 s (0.005) to 0.04 s (0.5) at 50 Hz -- below that the observer is off in all but name, and a
# log-space search started down there cannot feel the slope (measured: it stalls at the bound).
SEARCH_SPACES: dict[str, tuple[list[FreeGain], dict[str, Any]]] = {
    # λ (the paper's learning factor of the velocity-row feed-forward) is searched from 1 over
    # [0.1, 30]; the switching gain λ_s is not searched any more: two tunings drove it to its floor
    # and the ablation shows the switching term neutral, so it stays at that floor (0.001).
    # k2p, k2q (the paper's finite-time gains on sig(e)^γ1, until then fixed at 0.1 / 0.05) are
    # searched since the A16 retune (docs/controller.md); that search kept the defaults.
    "ddsmc": ([FreeGain("k1p", 2.5, 0.5, 30.0), FreeGain("k1q", 1.5, 0.05, 10.0),
               FreeGain("h_p", 0.02, 0.005, 0.5), FreeGain("eta", 0.2, 0.01, 1.0),
               FreeGain("lam", 1.0, 0.1, 30.0), FreeGain("learn_gate_m", 0.5, 0.05, 2.0),
               FreeGain("k2p", 0.1, 0.01, 10.0), FreeGain("k2q", 0.05, 0.005, 2.0)], {}),
    "baseline": ([FreeGain("kp", 2.0, 0.5, 30.0), FreeGain("kv", 0.5, 0.05, 10.0)], {}),
    # baseline+I's integral path is DDSMC's observer (agent/control/baseline.py): its gain and gate
    # span DDSMC's h_p and learn_gate_m ranges (the integrator it replaced had ki over [0.01, 30],
    # whose floor was an integral time of ~1300 s against the observer's 4 s).
    "baseline+I": ([FreeGain("kp", 2.0, 0.5, 30.0), FreeGain("kv", 0.5, 0.05, 10.0),
                    FreeGain("h_i", 0.02, 0.005, 0.5), FreeGain("i_gate_m", 0.5, 0.05, 2.0)], {}),
}
# The standard-MFAC comparator keeps DDSMC's controller, so it searches DDSMC's gains.
SEARCH_SPACES["mfac"] = SEARCH_SPACES["ddsmc"]
BUDGET = 96


# Stage 1 tunes the gains every law shares in meaning (the proportional rate and the velocity
# feedback: linearised, DDSMC *is* a consensus PD), stage 2 everything from there.
CORE_GAINS = {"ddsmc": ("k1p", "k1q"), "mfac": ("k1p", "k1q"), "baseline": ("kp", "kv"), "baseline+I": ("kp", "kv")}


def tune(scenario: Scenario, name: str, budget: int = BUDGET) -> TuningResult:
    """Two stages with half the budget each, the same for every controller."""
    free, fixed = SEARCH_SPACES[name]
    kind = "baseline" if name.startswith("baseline") else name

    def evaluate(g: dict[str, Any]) -> float:
        return objective(scenario, kind, g)

    core = [g for g in free if g.name in CORE_GAINS[name]]
    rest = {g.name: g.initial for g in free if g.name not in CORE_GAINS[name]}
    first = coordinate_search(evaluate, core, {**fixed, **rest}, budget // 2, name)
    start = [FreeGain(g.name, float(first.gains.get(g.name, g.initial)), g.lo, g.hi) for g in free]
    second = coordinate_search(evaluate, start, fixed, budget - first.evaluations, name, global_fraction=0.0,
                               halton_start=budget)
    best = second if second.objective <= first.objective else first
    # The search is local, and a changed objective can leave it in a worse minimum than the gains
    # in use (measured: the baseline's search under the new settle weight gave J = 0.1234, its
    # previous defaults 0.1181). So every law's current defaults are one more candidate, scored by
    # the same objective; the better of the two is the result.
    defaults = current_defaults(name)
    value = evaluate({**fixed, **defaults})
    history = first.history + second.history + [(dict(defaults), value)]
    n = first.evaluations + second.evaluations + 1
    if value < best.objective:
        return TuningResult(name, {**fixed, **defaults}, value, n, history)
    return TuningResult(name, best.gains, best.objective, n, history)


def current_defaults(name: str) -> dict[str, Any]:
    """The free gains' values in the law's current defaults (what the agent would fly today)."""
    free, _ = SEARCH_SPACES[name]
    if name == "ddsmc":
        base: dict[str, Any] = DDSMCGains().to_dict()
    elif name == "mfac":
        base = DDSMCGains.from_mapping(MFAC_DEFAULTS).to_dict()
    else:
        base = BaselineGains().to_dict()
        if name == "baseline+I":
            base.update(BASELINE_I_GAINS)
    return {g.name: float(base[g.name]) for g in free}


def main(argv: list[str]) -> int:
    """python -m sitl.tuning [SCENARIO] [NAME ...] [--out FILE]: tune the named controllers (all by default).

    Results merge into FILE (default bench/tuning.json), so tuning one controller keeps the others'."""
    args = list(argv)
    out = Path("bench") / "tuning.json"
    if "--out" in args:
        i = args.index("--out")
        out = Path(args[i + 1])
        del args[i:i + 2]
    path = args[0] if args else "configs/experiments/tuning.yaml"
    names = args[1:] or ["ddsmc", "baseline", "baseline+I", "mfac"]
    scenario = load_scenario(path)
    previous = json.loads(out.read_text()).get("results", {}) if out.exists() else {}
    results = dict(previous)
    for name in names:
        r = tune(scenario, name)
        results[name] = {"gains": r.gains, "objective": r.objective, "evaluations": r.evaluations}
        print(f"{name:11s} J={r.objective:.4f} after {r.evaluations} evaluations: {r.gains}", flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"scenario": str(path), "budget": BUDGET, "results": results,
                               "objective": f"mean e + 2 steady + {SETTLE_WEIGHT:g} settle + 0.5 gust peak"},
                              indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
