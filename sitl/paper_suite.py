"""The paper suite: every table of ../shared/paper.md, flown on PX4's plant, to one markdown report.

`ddsmc experiment --paper --out DIR` writes DIR/report.md, DIR/checks.json and per-scenario metrics
and plots. The claims are checked, not asserted: every check prints the figures it compared, and
the suite fails (exit 1) if any does.

What is measured, and on what:
* Plant: the scenarios' (PX4's default velocity controller on the airframe identified on PX4 SITL,
  sitl/plant.py); estimate: PX4 SITL's EKF2 errors (sitl/estimate.py `px4-sih`).
* Formation error = mean over followers of |p_i − p_0 − d_i|, on the estimates the drones fly on
  (what a law can act on, and what the paper's own logs would show) and on the truth (the estimate
  error added: on SIH's EKF2 about 0.3 m that no law removes). Checks are judged on the estimates.
* Report seeds 3-7 (the tuning used 1-2); each seed varies turbulence, start positions (±0.5 m)
  and gust times (±2 s). Tables give the seed mean and, where it decides a comparison, ± the
  standard deviation over seeds.
* The paper's table has two readings: *gust* (the rows are a 0.5 s gust of that peak on a 2 m/s
  wind, as its text says), and *continuous* (a steady wind at the row's speed: its rows differ at
  t = 2 s and it cites actuator saturation at 15 m/s). Beside each row: what holding position in
  that wind needs, drag × wind against the tilt limit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent.control.baseline import BASELINE_I_GAINS
from agent.control.factory import LawFactory
from sitl.ablation import REPORT_ABLATIONS
from sitl.batch import BatchResult
from sitl.experiment import simulate_with_progress, write_metrics, write_plots
from sitl.metrics import AFTER_GUST_S, ERROR_TIMES_S
from sitl.plant import G, PlantParams
from sitl.report import PAPER_TABLE, fmt, markdown_table
from sitl.scenario import Scenario, load_scenario

CHECK_TIMES_S = (10, 30, 50, 70)
"""The paper's table at t >= 10 s: the times its claim ("below 0.1 m after 15 s") is about."""
PAPER_GUST_T_S = 26.0
"""The paper's gust starts at 26 s, so its t = 30 s is AFTER_GUST_S[0] = 4 s after the gust."""
assert AFTER_GUST_S[0] == 30 - PAPER_GUST_T_S
CONTINUOUS_MARGIN = 0.8
"""In the continuous reading a row is checked only if holding station needs at most this share of
the tilt-limited acceleration (the rest is what the controller needs to move)."""


@dataclass
class Check:
    name: str
    passed: bool
    detail: str


@dataclass
class SuiteReport:
    markdown: str
    path: Path
    checks: list[Check] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)


def spread(metrics: dict[str, Any], key: str, digits: int = 3) -> str:
    """'mean ± std' over the seeds of a scalar metric (the metrics' `spread`)."""
    s = metrics.get("spread", {}).get(key)
    if s is None:
        v = metrics.get(key)
        return fmt(v, digits) if v is not None else "never"
    return f"{s[0]:.{digits}f} ± {s[1]:.{digits}f}"


def at_times(metrics: dict[str, Any]) -> list[float | None]:
    return [metrics["error_at_s"].get(str(t)) for t in ERROR_TIMES_S]


def after_gust(metrics: dict[str, Any]) -> float | None:
    """Seed mean of the error 4 s after each seed's own gust (the paper's t = 30 s)."""
    return metrics.get("error_after_gust_s", {}).get(str(AFTER_GUST_S[0]))


def paper_cells(metrics: dict[str, Any], gust: bool) -> list[float | None]:
    """Ours at the paper's check times; in the gust reading t = 30 s is taken relative to the gust."""
    at = at_times(metrics)
    return [after_gust(metrics) if gust and t == 30 else at[ERROR_TIMES_S.index(t)] for t in CHECK_TIMES_S]


def station_keeping(plant: PlantParams, wind_mps: float) -> tuple[float, float, bool]:
    """(acceleration m/s², tilt deg, within CONTINUOUS_MARGIN of the tilt limit) to hold still in a wind."""
    a = plant.drag_per_s * wind_mps + plant.quadratic_drag_per_m * wind_mps ** 2
    return a, math.degrees(math.atan2(a, G)), a <= CONTINUOUS_MARGIN * plant.max_acceleration_mps2


def continuous(sc: Scenario, wind_mps: float) -> Scenario:
    """The continuous reading of a table row: a steady wind at the row's speed, no gust."""
    w = sc.wind.model_copy(update={"mean_mps": wind_mps, "max_mps": wind_mps + 1.0, "gust": None, "gusts": []})
    return sc.model_copy(update={"wind": w, "name": f"{sc.name}-continuous"})


SENSING = ("rtk", "perfect")
"""Besides PX4 SITL's estimate, the gust reading is flown on an RTK-grade estimate and on the true
state (what the paper's simulation gives its controller): the same gains, another sensor."""


def with_sensing(sc: Scenario, preset: str) -> Scenario:
    """The scenario with the drones flying on another estimate preset (sitl/estimate.py)."""
    return sc.model_copy(update={"estimate": sc.estimate.model_copy(update={"preset": preset}),
                                 "name": f"{sc.name}-{preset}"})


class Suite:
    """One run of the suite: scenarios flown, markdown and checks collected."""

    def __init__(self, suite_dir: Path, out: Path, console: Any, quick: bool) -> None:
        self.dir, self.out, self.console = suite_dir, out, console
        self.seeds: list[int] | None = [3, 4] if quick else None
        self.quick = quick
        self.md: list[str] = []
        self.checks: list[Check] = []

    def scenario(self, name: str) -> Scenario:
        return load_scenario(self.dir / f"{name}.yaml")

    def fly(self, sc: Scenario, controller: str = "ddsmc", gains: dict[str, Any] | None = None,
            save: str | None = None, law_factory: LawFactory | None = None) -> BatchResult:
        res = simulate_with_progress(sc, controller, gains, self.console, f"{sc.name} [{controller}]", self.seeds,
                                     law_factory=law_factory)
        if save:
            d = self.out / save
            d.mkdir(parents=True, exist_ok=True)
            write_metrics(d / "metrics.json", res.metrics)
            write_plots(res, d)
        return res

    def check(self, name: str, passed: bool, detail: str) -> None:
        self.checks.append(Check(name, bool(passed), detail))

    # -- 1 ---------------------------------------------------------------------------------------
    def table(self) -> None:
        rows: list[list[Any]] = []
        for reading in ("gust", "continuous"):
            for g, paper in PAPER_TABLE.items():
                base = self.scenario(f"paper-gust-{g}")
                plant = base.plant_for(base.ids[0])
                if reading == "gust":
                    sc = base
                    peak_wind = (base.wind.max_mps or base.wind.mean_mps) + g
                    a, tilt, _ = station_keeping(plant, peak_wind)
                    amax = plant.max_acceleration_mps2
                    limit = f"{peak_wind:.0f} m/s for 0.5 s: {a:.1f} m/s² ({tilt:.0f}°) of {amax:.1f}"
                    feasible = True
                else:
                    sc = continuous(base, float(g))
                    a, tilt, feasible = station_keeping(plant, float(g))
                    limit = (f"{g} m/s steady: {a:.1f} m/s² ({tilt:.0f}°) of {plant.max_acceleration_mps2:.1f}"
                             + ("" if feasible else " — beyond what it can hold and still move"))
                res = self.fly(sc, save=f"{sc.name}")
                est, tru = res.metrics["estimate"], res.metrics
                gust = reading == "gust"
                ag = after_gust(est) if gust else ""
                rows.append([f"{g} m/s {reading}: estimate", *at_times(est), ag, spread(est, "steady_error_m"),
                             spread(est, "settle_time_s", 2), spread(est, "peak_gust_error_m"), limit])
                rows.append([f"{g} m/s {reading}: truth", *at_times(tru), after_gust(tru) if gust else "",
                             spread(tru, "steady_error_m"), "", "", ""])
                if gust:
                    rows.append([f"{g} m/s: paper", *paper, paper[ERROR_TIMES_S.index(30)], "", "", "", ""])
                paper_at = [paper[ERROR_TIMES_S.index(t)] for t in CHECK_TIMES_S]
                pairs = list(zip(paper_cells(est, gust), paper_at, strict=True))
                detail = " ".join(f"{fmt(o)}≤{p}" for o, p in pairs)
                ok = all(o is not None and o <= p for o, p in pairs)
                when = "t = 10, gust + 4, 50, 70 s" if gust else "t = 10/30/50/70 s"
                if gust or feasible:
                    self.check(f"{reading} reading, {g} m/s: estimate error at {when} ≤ paper", ok, detail)
                if gust:
                    for preset in SENSING:
                        r2 = self.fly(with_sensing(sc, preset), save=f"{sc.name}-{preset}")
                        e2 = r2.metrics["estimate"]
                        rows.append([f"{g} m/s gust, {preset} state: estimate", *at_times(e2), after_gust(e2),
                                     spread(e2, "steady_error_m"), spread(e2, "settle_time_s", 2),
                                     spread(e2, "peak_gust_error_m"), ""])
                        p2 = list(zip(paper_cells(e2, True), paper_at, strict=True))
                        self.check(f"gust reading, {g} m/s, {preset} state: error at {when} ≤ paper",
                                   all(o is not None and o <= q for o, q in p2),
                                   " ".join(f"{fmt(o)}≤{q}" for o, q in p2))
                if reading == "gust" and g == 7:
                    st = est["settle_time_s"]
                    # The paper: "converged to within 0.1 m after 15 seconds".
                    self.check("gust 7 m/s: settles below 0.1 m within 15 s (estimates)",
                               st is not None and st <= 15.0, f"settle {fmt(st, 2)} s")
        self.md += ["## 1. Formation error under wind (the paper's table, both readings)", "",
                    "Rows: DDSMC on the estimates (PX4 SITL's EKF2 errors), the same flights on the truth, the "
                    "same gust flights on an RTK-grade estimate and on the true state (the paper's simulation "
                    "gives its controller the true state), and the paper. *gust + 4 s*: the error 4 s after each "
                    "seed's own gust, averaged over seeds; the paper's gust starts at 26 s, so its t = 30 s is this "
                    "cell, while our t = 30 s column samples seeds whose gusts move by ±2 s anywhere from 2 to 6 s "
                    "after theirs. The gust-reading checks use it for the paper's t = 30 s. Steady = mean "
                    "over t ≥ 15 s; ± is the standard deviation over seeds. *Holding station* is the acceleration "
                    "the drag of that wind takes, against the tilt limit; in the continuous reading a row whose "
                    f"need exceeds {CONTINUOUS_MARGIN:.0%} of the limit is reported and not checked: no controller "
                    "can hold a formation there.", "",
                    markdown_table(["row", *(f"t={t}s" for t in ERROR_TIMES_S), "gust + 4 s", "steady (m)",
                                    "settle (s)", "gust peak (m)", "holding station"], rows), ""]

    # -- 2, 3 --------------------------------------------------------------------------------------
    def formation_and_scale(self) -> None:
        res = self.fly(self.scenario("paper-formation-change"), save="paper-formation-change")
        rc = res.metrics["estimate"]["reconverge_time_s"]
        self.check("time-varying formation: reconverges < 0.1 m within 5 s of each change (estimates)",
                   all(r is not None and r <= 5.0 for r in rc), f"reconverge {[fmt(r, 2) for r in rc]} s")
        rows = [["formation change", *at_times(res.metrics["estimate"]), ", ".join(fmt(r, 2) for r in rc),
                 spread(res.metrics["estimate"], "steady_error_m"), spread(res.metrics, "steady_error_m")]]
        for preset in SENSING:  # as in section 1: the same flights on a better estimate
            sc = with_sensing(self.scenario("paper-formation-change"), preset)
            r2 = self.fly(sc, save=sc.name)
            rc2 = r2.metrics["estimate"]["reconverge_time_s"]
            self.check(f"time-varying formation, {preset} state: reconverges < 0.1 m within 5 s of each change",
                       all(r is not None and r <= 5.0 for r in rc2), f"reconverge {[fmt(r, 2) for r in rc2]} s")
            rows.append([f"formation change, {preset} state", *at_times(r2.metrics["estimate"]),
                         ", ".join(fmt(r, 2) for r in rc2), spread(r2.metrics["estimate"], "steady_error_m"), ""])
        for name, label in (("paper-9-drones", "9 drones, 7 m/s gust"), ("paper-field-3", "3-drone field geometry")):
            r = self.fly(self.scenario(name), save=name)
            est = r.metrics["estimate"]
            st, ss = est["settle_time_s"], est["steady_error_m"]
            self.check(f"{label}: converges (settles, steady < 0.1 m on the estimates)",
                       st is not None and ss is not None and ss < 0.1, f"settle {fmt(st, 2)} s, steady {fmt(ss, 4)} m")
            rows.append([label, *at_times(est), fmt(st, 2), spread(est, "steady_error_m"),
                         spread(r.metrics, "steady_error_m")])
        self.md += ["## 2–3. Time-varying formation, nine drones, the field geometry", "",
                    "The paper: reconverged within 5 s after each change; nine drones alike. On PX4 SITL's "
                    "estimate the 0.1 m band is the estimate error's own floor; the RTK and true-state rows fly the "
                    "same formation changes on a better estimate, as in section 1.", "",
                    markdown_table(["flight", *(f"t={t}s" for t in ERROR_TIMES_S), "reconverge / settle (s)",
                                    "steady, estimate (m)", "steady, truth (m)"], rows), ""]

    # -- 4 -----------------------------------------------------------------------------------------
    def comparisons(self) -> None:
        laws: list[tuple[str, str, dict[str, Any] | None]] = [
            ("ddsmc", "ddsmc", None), ("baseline", "baseline", None), ("baseline+I", "baseline", BASELINE_I_GAINS),
            ("mfac", "mfac", None)]
        # The comparators the targets are against: the PD with DDSMC's own integral path and
        # protections, and the standard MFAC estimator inside DDSMC's controller.
        rivals = ("baseline+I", "mfac")
        rows: list[list[Any]] = []
        true_rows: list[list[Any]] = []
        for name in ("paper-gust-7", "uncertainty-heterogeneous", "uncertainty-plant-change", "uncertainty-offnominal"):
            sc = self.scenario(name)
            m = {label: self.fly(sc, kind, gains).metrics for label, kind, gains in laws}
            if name != "paper-gust-7":
                true_rows += self.true_state_comparison(with_sensing(sc, "perfect"), laws)
            est = {k: v["estimate"] for k, v in m.items()}
            d = est["ddsmc"]
            sd = d["steady_error_m"]
            for label, _, _ in laws:
                e = est[label]
                se = e["steady_error_m"]
                red = 1.0 - sd / se if se and label != "ddsmc" else None
                rows.append([name if label == "ddsmc" else "", label, spread(e, "steady_error_m"),
                             spread(e, "settle_time_s", 2), spread(e, "peak_gust_error_m"), fmt(after_gust(e)),
                             spread(m[label], "steady_error_m"), "" if red is None else f"{100 * red:.0f} %"])
            for rival in rivals:
                b = est[rival]
                sb = b["steady_error_m"]
                red = 1.0 - sd / sb if sb else None
                note = " (inside the seed spread)" if _within_spread(d, b, "steady_error_m") else ""
                if name == "paper-gust-7":
                    self.check(f"PX4 plant: DDSMC steady error no worse than {rival} (estimates)",
                               sd is not None and sb is not None and sd <= sb + 1e-4,
                               f"{fmt(sd, 4)} vs {fmt(sb, 4)} m{note}")
                    continue
                self.check(f"{name}: DDSMC steady error ≥ 41 % lower than {rival} (estimates)",
                           red is not None and red >= 0.41, f"{fmt(sd, 4)} vs {fmt(sb, 4)} m "
                           f"({fmt(100 * (red or 0), 0)} % lower){note}")
                gd, gb = d["peak_gust_error_m"], b["peak_gust_error_m"]
                self.check(f"{name}: DDSMC gust peak no larger than {rival}'s", gd is not None and gb is not None
                           and gd <= gb + 1e-4, f"{fmt(gd)} vs {fmt(gb)} m")
                td, tb = d["settle_time_s"], b["settle_time_s"]
                self.check(f"{name}: DDSMC settles no slower than {rival}",
                           td is not None and (tb is None or td <= tb + 1e-9), f"{fmt(td, 2)} vs {fmt(tb, 2)} s")
        self.md += ["## 4. Comparison with the PD, the equally protected PD and standard MFAC", "",
                    "Every law with the gains the same tuner and budget found on `tuning.yaml` (PX4's default plant, "
                    "PX4 SITL's estimate errors, seeds 1–2). *baseline* is the model-based consensus PD; "
                    "*baseline+I* is that PD with DDSMC's own integral path (its disturbance observer with the "
                    "same learning gate, saturation freeze, input-lag and dead-time model); *mfac* keeps DDSMC's "
                    "controller and replaces its estimator by the standard one (agent/control/mfac.py). The targets "
                    "are against baseline+I and mfac: what is left between them and DDSMC is what DDSMC's own "
                    "parts buy. *paper-gust-7* is the plant they were tuned on; the uncertainty scenarios are "
                    "PX4-like airframes none was tuned on. Values on the estimates, mean ± std over seeds; "
                    "*gust + 4 s* the error 4 s after each seed's own gust (seed mean); the truth's steady error "
                    "beside.", "",
                    markdown_table(["scenario", "law", "steady (m)", "settle (s)", "gust peak (m)", "gust + 4 s (m)",
                                    "steady, truth (m)", "DDSMC's steady error below it"], rows), "",
                    "The same uncertainty flights with every law on the true state (the paper's simulation gives "
                    "its controllers the true state; no checks, the targets above are judged on the estimates):", "",
                    markdown_table(["scenario", "law", "steady (m)", "settle (s)", "gust peak (m)",
                                    "DDSMC's steady error below it"], true_rows), ""]

    def true_state_comparison(self, sc: Scenario, laws: list[tuple[str, str, dict[str, Any] | None]]
                              ) -> list[list[Any]]:
        """Rows of every law flown on `sc` (a true-state scenario): steady, settle, gust peak, DDSMC's margin."""
        est = {label: self.fly(sc, kind, gains).metrics["estimate"] for label, kind, gains in laws}
        sd = est["ddsmc"]["steady_error_m"]
        out = []
        for label, _, _ in laws:
            e = est[label]
            se = e["steady_error_m"]
            red = f"{100 * (1.0 - sd / se):.0f} %" if se and sd is not None and label != "ddsmc" else ""
            out.append([sc.name if label == "ddsmc" else "", label, spread(e, "steady_error_m"),
                        spread(e, "settle_time_s", 2), spread(e, "peak_gust_error_m"), red])
        return out

    # -- 5 -----------------------------------------------------------------------------------------
    def ablations(self) -> None:
        rows = []
        for abl in REPORT_ABLATIONS:
            row: list[Any] = [abl.label]
            for name in ("paper-gust-7", "uncertainty-heterogeneous"):
                r = self.fly(self.scenario(name), abl.kind, law_factory=abl.factory())
                e = r.metrics["estimate"]
                row += [spread(e, "steady_error_m"), spread(e, "settle_time_s", 2), fmt(r.metrics["diverged"])]
            rows.append(row)
        self.md += ["## 5. Ablation (each part removed, and the paper's literal forms; sitl/ablation.py)", "",
                    markdown_table(["variant", "PX4 steady (m)", "PX4 settle (s)", "PX4 diverged",
                                    "heterogeneous steady (m)", "heterogeneous settle (s)", "heterogeneous diverged"],
                                   rows), ""]

    # -- 6 -----------------------------------------------------------------------------------------
    def sweep(self) -> None:
        taus = (0.3, 0.55, 0.9)
        lats = (0.0, 0.1, 0.2, 0.35) if not self.quick else (0.0, 0.35)
        drags = (0.5, 1.0, 2.0) if not self.quick else (0.5, 2.0)
        base = self.scenario("paper-gust-7")
        nominal = base.plant_for(base.ids[0])
        rows, all_ok = [], True
        for tau in taus:
            for lat in lats:
                for dr in drags:
                    plant = base.plant.model_copy(update={"velocity_time_constant_s": tau, "latency_s": lat,
                                                          "drag_per_s": nominal.drag_per_s * dr})
                    r = self.fly(base.model_copy(update={"plant": plant}))
                    x = r.extra
                    ok = (not r.metrics["diverged"]) and x["phi_at_bound"] < 0.5 and x["d_hat_at_limit"] < 0.05
                    all_ok &= ok
                    rows.append([f"{tau}", f"{1000 * lat:.0f}", f"×{dr}", r.metrics["estimate"]["steady_error_m"],
                                 r.metrics["estimate"]["settle_time_s"], f"{100 * x['phi_at_bound']:.0f} %",
                                 f"{100 * x['d_hat_at_limit']:.1f} %", "ok" if ok else "FAIL"])
        self.check("sweep τ 0.3–0.9 s, dead time +0–350 ms, drag ×0.5–×2: no divergence; Φ̂ at a bound < 50 % "
                   "and d̂ at its limit < 5 % of the time", all_ok, f"{len(rows)} plants")
        self.md += ["## 6. Robustness sweep (default gains, plants never tuned on; 7 m/s gust)", "",
                    "τ = 1 / MPC_XY_VEL_P_ACC; dead time = the link's latency on top of the 0.17 s attitude lag. "
                    "*at bound*: share of samples with Φ̂ on its projection bound, d̂ on its limit — the check "
                    "fails when the bounds, not the adaptation, hold the estimates.", "",
                    markdown_table(["τ (s)", "latency (ms)", "drag", "steady (m)", "settle (s)", "Φ̂ at bound",
                                    "d̂ at limit", ""], rows), ""]

    def run(self) -> SuiteReport:
        t0 = time.time()
        for section in (self.table, self.formation_and_scale, self.comparisons, self.ablations, self.sweep):
            section()
        head = [
            "# DDSMC paper suite", "",
            "Generated by `ddsmc experiment --paper` (sitl/paper_suite.py, whose docstring says what is measured "
            "and on what). Plant: PX4's default velocity controller on the airframe identified on PX4 SITL; "
            "estimate errors: PX4 SITL's EKF2 (`px4-sih`). Formation error on the estimates the drones fly on, "
            "truth beside. Report seeds 3–7 (tuning used 1–2), each with its own starts and gust times.", ""]
        tail = ["## Checks", "", markdown_table(["check", "result", "figures"],
                                                [[c.name, "PASS" if c.passed else "FAIL", c.detail]
                                                 for c in self.checks]),
                "", f"Suite time: {time.time() - t0:.0f} s" + (" (quick: 2 seeds)" if self.quick else "")]
        text = "\n".join(head + self.md + tail)
        path = self.out / "report.md"
        path.write_text(text)
        write_metrics(self.out / "checks.json", {"passed": all(c.passed for c in self.checks),
                                                  "checks": [c.__dict__ for c in self.checks]})
        return SuiteReport(markdown=text, path=path, checks=self.checks)


def _within_spread(a: dict[str, Any], b: dict[str, Any], key: str) -> bool:
    sa, sb = a.get("spread", {}).get(key), b.get("spread", {}).get(key)
    if sa is None or sb is None:
        return False
    return abs(sa[0] - sb[0]) <= math.hypot(sa[1], sb[1])


def run_paper_suite(suite: Path, out: Path, console: Any = None, quick: bool = False) -> SuiteReport:
    out.mkdir(parents=True, exist_ok=True)
    return Suite(suite, out, console, quick).run()


