"""The unchanged agent flies real PX4: `ddsmc demo --px4` with 3 drones on 3 PX4 SITL (SIH) instances.

Runs only where ../shared/px4-sitl exists (skipped elsewhere). The swarm is the paper's 3-drone field
geometry (drone 1 follows the virtual leader, drones 2 and 3 follow drone 1), flown by the same
`ddsmc agent` command, configs and leader the stub demo uses. Each PX4 powers up at its scenario start
position, so the agents go through GPS into the shared swarm frame exactly as on a field. SIH has no
wind: a calm-air check of the whole chain against the batch simulator's prediction for the same
scenario (PX4's plant, PX4 SITL's estimate-error model).

Judged apart, as docs/decisions/0041 explains: on the estimates the agents fly on (SIH's EKF2 output)
and on SIH's ground truth (which adds EKF2's own error, ~0.3 m, that no law on the companion computer
removes). out/px4-formation.json keeps the figures.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sitl.demo import AGREEMENT, run_demo

REPO = Path(__file__).resolve().parents[2]
PX4_DIR = REPO / ".." / "shared" / "px4-sitl"
SCENARIO = REPO / "configs" / "experiments" / "px4-sih-field-3.yaml"

pytestmark = [
    pytest.mark.px4,
    pytest.mark.sitl,
    pytest.mark.skipif(not (PX4_DIR / "bin" / "px4").exists(), reason="no ../shared/px4-sitl here"),
]


@pytest.mark.timeout(300)
def test_three_agents_fly_formation_on_real_px4(tmp_path: Path) -> None:
    res = run_demo(drones=3, scenario=SCENARIO, out=tmp_path / "flight", duration_s=30.0, live=False, px4=PX4_DIR)
    est, truth = res.metrics.get("estimate"), res.metrics
    b_est, b_truth = res.batch["estimate"], res.batch  # type: ignore[index]
    report = {"ok": res.ok, "reasons": res.reasons, "summary": res.summary,
              "steady_estimate_m": None if est is None else est["steady_error_m"],
              "steady_truth_m": truth["steady_error_m"], "batch_steady_estimate_m": b_est["steady_error_m"],
              "batch_steady_truth_m": b_truth["steady_error_m"]}
    (REPO / "out").mkdir(exist_ok=True)
    (REPO / "out" / "px4-formation.json").write_text(json.dumps(report, indent=1, default=str))
    assert res.summary["landed"], report
    assert est is not None, report                       # SIH streamed its estimate beside its truth
    # Came up, flew, landed, every agent exited 0. The demo's 20 % agreement is the stub's bar; real
    # PX4 is judged on the issue's: within 2x of the batch (or under 0.10 m) on the estimates the
    # agents fly on, within 2x on the truth (the old gap: 0.22-0.53 m against 0.023 m predicted).
    assert [r for r in res.reasons if f"within {AGREEMENT:.0%} of the batch" not in r] == [], report
    assert est["steady_error_m"] <= max(0.10, 2.0 * b_est["steady_error_m"]), report
    assert truth["steady_error_m"] <= 2.0 * b_truth["steady_error_m"], report
