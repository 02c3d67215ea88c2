"""The unchanged agent flies real PX4: 3 agent processes on 3 PX4 SITL (SIH) instances, in formation.

Runs only where ../shared/px4-sitl exists (skipped elsewhere). The swarm is the paper's 3-drone
field experiment (drone 1 follows the virtual leader, drones 2 and 3 follow drone 1), flown by the
same `ddsmc agent` command, configs and leader that `ddsmc demo` uses against the SITL stub. Each
PX4 powers up at its scenario start position (PX4_HOME_LAT/LON), so the agents must go through GPS
into the shared swarm frame exactly as on a field.

The formation error is what a ground station sees: each drone's own published estimate (EKF2's
global position through the agent) against the leader's trajectory at that message's timestamp.
SIH has no wind, so this is a calm-air check of the whole chain, not a disturbance test.

The gains are the ones tuned on the plant `ddsmc identify` fitted to PX4 (configs/experiments/
px4-sih-field-3.yaml); with that plant the batch simulator predicts 0.03 m. Measured here: 0.22-0.53 m
(four runs), and the test records why in out/px4-formation.json: on this 2-core machine running
3 PX4 + 3 agents, PX4's reported position and velocity disagree. Over 3 s windows the position
moves ×0.6-1.35 of what the velocity integrates to, rotated by up to ±25° (the stub: within 1 %,
0.01 m). Length ratios below 1 are what a simulator running slower than the wall clock gives (SIH
steps in simulated time; starved of CPU its second is longer than ours), so the controller's
velocity feedback is off by that much. docs/sitl.md, "Against real PX4".
"""

from __future__ import annotations

import asyncio
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
from px4_runner import px4_available, px4_instances

from agent.io.log_format import read_records
from agent.leader import LeaderCore
from agent.records.tick import TickRecord
from agent.runtime.types import Phase
from sitl.geo import DEFAULT_SWARM_ORIGIN, SwarmFrame
from sitl.scenario import load_scenario, with_duration
from sitl.stack import StackFlight
from sitl.vehicles import ExternalVehicles

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "configs" / "experiments" / "px4-sih-field-3.yaml"
FORMATION_S = 25.0
STEADY_FROM_S = 10.0

pytestmark = [
    pytest.mark.px4,
    pytest.mark.sitl,
    pytest.mark.skipif(not px4_available(), reason="no ../shared/px4-sitl here"),
]


class ErrorRecorder:
    """Per state message: its trajectory time and that drone's |p_i - p0 - d_i| (swarm frame)."""

    def __init__(self, core_ids: tuple[int, ...]) -> None:
        self.ids = core_ids
        self.seen: dict[int, int] = {}
        self.samples: list[tuple[float, int, float]] = []
        self.vectors: list[tuple[float, ...]] = []
        self.wall_minus_mono = time.time() - time.monotonic()

    def sample(self, core: LeaderCore, now: float) -> None:
        if core.t0 is None:
            return
        wall_t0 = core.t0 + self.wall_minus_mono
        for k, i in enumerate(self.ids):
            msg = core.states.get(i)
            if msg is None or self.seen.get(i) == msg.seq:
                continue
            self.seen[i] = msg.seq
            t = msg.t - wall_t0
            if not 0.0 <= t <= core.duration_s:
                continue
            p0, _ = core.traj.state(t)
            d = core.formation.offsets(t)[k]
            e = np.asarray(msg.position) - p0 - d
            self.samples.append((t, i, float(np.linalg.norm(e))))
            self.vectors.append((t, i, *e.tolist(), *msg.velocity))

    def mean_error(self, t_from: float, t_to: float = np.inf) -> float:
        e = [err for t, _, err in self.samples if t_from <= t <= t_to]
        return float(np.mean(e)) if e else float("nan")

    def drones_seen(self, t_from: float) -> set[int]:
        return {i for t, i, _ in self.samples if t >= t_from}


def estimate_consistency(flight_dir: Path, drone_id: int, window: int = 150) -> list[tuple[float, float]]:
    """(angle in degrees, length ratio) of position displacement against integrated velocity, per window."""
    ticks = [r for f in sorted((flight_dir / f"drone-{drone_id}").glob("replay-*.jsonl")) for r in read_records(f)
             if isinstance(r, TickRecord) and r.phase is Phase.FORMATION]
    if len(ticks) <= window:
        return []
    t = np.array([r.t for r in ticks])
    p = np.array([r.report[0] for r in ticks])[:, :2]
    q = np.array([r.report[1] for r in ticks])[:, :2]
    ip = np.concatenate([[np.zeros(2)], np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(t)[:, None], axis=0)])
    out = []
    for a in range(0, len(t) - window, window):
        dp, dv = p[a + window] - p[a], ip[a + window] - ip[a]
        if np.linalg.norm(dv) > 0.5:
            ang = np.degrees(np.arctan2(dp[1], dp[0]) - np.arctan2(dv[1], dv[0]))
            out.append((float((ang + 180) % 360 - 180), float(np.linalg.norm(dp) / np.linalg.norm(dv))))
    return out


@pytest.mark.timeout(240)
def test_three_agents_fly_formation_on_real_px4(tmp_path: Path) -> None:
    scn = with_duration(load_scenario(SCENARIO), FORMATION_S)
    frame = SwarmFrame(DEFAULT_SWARM_ORIGIN)
    ls = scn.leader_start_m()
    homes = []
    for d in scn.drones:
        g = frame.to_geodetic([ls[0] + d.start_m[0], ls[1] + d.start_m[1], 0.0])
        homes.append((g.lat_deg, g.lon_deg, g.alt_m))
    out = tmp_path / "flight"
    swarm = f"px4t{os.getpid()}"
    try:
        insts = px4_instances(tmp_path / "px4", homes)
    except LookupError as e:
        pytest.skip(str(e))
    with insts as px4s:
        rec = ErrorRecorder(scn.ids)
        # The same harness as the demo, on real autopilots: no truth source, so the flight is judged on
        # what the drones publish (ErrorRecorder).
        vehicles = ExternalVehicles({d.id: px.url for d, px in zip(scn.drones, px4s, strict=True)})
        with StackFlight(scn, out, vehicles=vehicles, swarm=swarm, flight_id=f"{swarm}-flight") as flight:
            summary = asyncio.run(flight.fly(rec.sample, up_timeout_s=90.0, land_timeout_s=60.0))
            codes = list(flight.stop_agents().values())
    logs = {d.id: (out / "logs" / f"agent-{d.id}.log").read_text(errors="replace")[-3000:] for d in scn.drones}
    steady = rec.mean_error(STEADY_FROM_S)
    initial = rec.mean_error(0.0, 1.0)
    flights = sorted((out / "flights").glob("*"))
    consistency = {d.id: estimate_consistency(flights[0], d.id) for d in scn.drones} if flights else {}
    report = {"summary": summary, "codes": codes, "steady_error_m": steady, "initial_error_m": initial,
              "error_5_10_m": rec.mean_error(5.0, STEADY_FROM_S), "samples": len(rec.samples),
              "estimate_consistency_deg_ratio": consistency}
    (REPO / "out").mkdir(exist_ok=True)
    (REPO / "out" / "px4-formation.json").write_text(json.dumps(report, indent=1, default=str))
    np.save(REPO / "out" / "px4-formation-errors.npy", np.array(rec.vectors))
    assert summary["t0"] is not None, (summary, logs)
    assert summary["landed"], (summary, logs)
    assert codes == [0, 0, 0], (codes, logs)
    # Every drone kept publishing through the formation (no agent fell silent or into a failsafe).
    assert rec.drones_seen(FORMATION_S - 2.0) == set(scn.ids), report
    assert np.isfinite(steady), report
    # Converged from the 2-3 m start and holds the formation; the remaining error is PX4's estimate
    # inconsistency on this machine (recorded in the report), not the controller diverging.
    # Bounds with margin over the 0.22-0.53 m seen (from 2.5-2.7 m at t = 0): this test must not
    # flake on a loaded CI machine, and a diverging or oscillating swarm still fails it.
    assert steady < 0.8 and steady < 0.3 * initial, report
