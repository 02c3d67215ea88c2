"""Effective loop delay of the full stack, as the SITL vehicles feel it.

For every FORMATION setpoint an agent logged, find (a) the telemetry sample it was computed from
(the stub's last publish before the tick) and (b) the first physics step of the stub that
integrated it. The stub integrates each step with the setpoint it holds when the step runs, so
(b) - (a) in sim time is the delay the batch simulator does not have: 0 when the setpoint is back
within one physics step of its sample, one step (5 ms at 200 Hz) when it is late for it, and so on.
The batch simulator's formation error grows with that delay (docs/decisions/0010).

    .venv/bin/python -m bench.diagnostics.stack_delay [--duration 30] [--set KEY=YAML ...] [--stream-phases aligned]

Prints per drone the delay's percentiles and its split into 0 / 1 / 2+ physics steps, and the
period of the stub's position samples on the wall clock (how regularly its physics thread ran),
and per drone the error of the inputs its controller used (own position and velocity, neighbours'
positions and velocities) against the truth at the tick's instant: the sensor noise alone is 10 mm / 20 mm/s.
A diagnostic: reads the launcher's truth frames (an observer) and its per-step trace; nothing is
written to results.json.
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sitl.demo import DEFAULT_SCENARIO, stack_metrics
from sitl.launcher import Launcher
from sitl.link.streams import STREAM_PHASE_MODES
from sitl.scenario import load_scenario, with_duration
from sitl.stack import StackFlight
from sitl.truth import TruthFrame
from sitl.vehicles import StubVehicles

PUBLISHED: list[tuple[float, float]] = []                       # (monotonic, sim time of the state)
STEPPED: list[tuple[int, float, list[Any]]] = []                 # (step, monotonic, setpoint integrated per vehicle)
TRUTH: list[tuple[float, Any, Any]] = []                         # (instant of the state, positions, velocities)


def _record(frame: TruthFrame) -> None:
    """Observer: every publish of the stub (after its physics steps, before its telemetry goes out)."""
    PUBLISHED.append((time.monotonic(), frame.sim_t))
    if frame.t is not None:
        TRUTH.append((frame.t, frame.position, frame.velocity))


def _steps(launcher: Launcher) -> None:
    """STEPPED from the launcher's trace: each physics step, the setpoint it integrated, and the wall time
    of the publish that followed it (within the step's loop iteration)."""
    dt = launcher.dt
    walls = {round(t / dt): w for w, t in PUBLISHED}
    pending: list[tuple[int, list[Any]]] = []
    for step, vsp, _pos, _inert in launcher.trace:
        pending.append((step, [tuple(v) for v in vsp.tolist()]))
        w = walls.get(step + 1)
        if w is not None:
            STEPPED.extend((s, w, held) for s, held in pending)
            pending = []


def _input_errors(out: Path, drone_id: int, rows: dict[int, int]) -> tuple[Any, Any, Any, Any]:
    """What the controller was given minus the truth at the tick's instant: own position, own
    velocity, neighbours' positions and velocities (arrays of (n, 3), from the flight log's step
    records)."""
    t_true = np.array([x[0] for x in TRUTH])
    pos, vel = np.stack([x[1] for x in TRUTH]), np.stack([x[2] for x in TRUTH])

    def truth_at(t: float, drone: int) -> tuple[Any, Any]:
        k = int(np.clip(np.searchsorted(t_true, t) - 1, 0, len(t_true) - 2))
        a = (t - t_true[k]) / (t_true[k + 1] - t_true[k])
        r = rows[drone]
        return pos[k, r] * (1 - a) + pos[k + 1, r] * a, vel[k, r] * (1 - a) + vel[k + 1, r] * a

    own_p, own_q, nb_p, nb_q = [], [], [], []
    for f in sorted(out.glob(f"flights/*/drone-{drone_id}/replay-*.jsonl")):
        for line in f.read_text().splitlines():
            r = json.loads(line)
            if r.get("k") != "step":
                continue
            p, q = truth_at(r["t"], drone_id)
            own_p.append(np.array(r["own"][:3]) - p)
            own_q.append(np.array(r["own"][3:]) - q)
            for j, pq in r["nb"].items():
                tp, tq = truth_at(r["t"], int(j))
                nb_p.append(np.array(pq[:3]) - tp)
                nb_q.append(np.array(pq[3:]) - tq)
    return (np.array(own_p[100:]), np.array(own_q[100:]), np.array(nb_p[100:]).reshape(-1, 3),
            np.array(nb_q[100:]).reshape(-1, 3))


def _setpoints(out: Path, drone_id: int) -> list[tuple[float, list[float]]]:
    ticks = []
    for f in sorted(out.glob(f"flights/*/drone-{drone_id}/replay-*.jsonl")):
        for line in f.read_text().splitlines():
            r = json.loads(line)
            if r.get("k") == "tick" and r.get("phase") == "FORMATION" and r.get("setpoint") is not None:
                ticks.append((float(r["t"]), r["setpoint"]))
    return ticks


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=YAML",
                    help="Agent config field for every agent (A/B runs), e.g. --set timing.phase_lock_lead_s=0.0005")
    ap.add_argument("--stream-phases", choices=STREAM_PHASE_MODES, default="random",
                    help="the stub vehicles' telemetry phases (sitl/link/streams.py stream_phase_offsets)")
    a = ap.parse_args()
    overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in a.set)}
    scn = with_duration(load_scenario(DEFAULT_SCENARIO), a.duration)
    out = Path(tempfile.mkdtemp(prefix="stack-delay-"))
    vehicles = StubVehicles(scn, scn.seeds[0], stream_phases=a.stream_phases, record=True)
    launcher = vehicles.launcher
    launcher.add_observer(_record)
    with StackFlight(scn, out, vehicles=vehicles, swarm=f"delay{os.getpid()}", agent_config=overrides) as flight:
        asyncio.run(flight.fly())
        codes = list(flight.stop_agents().values())
    _steps(launcher)
    m = stack_metrics(scn, flight.truth, scn.seeds[0])
    nan = float("nan")
    print(f"formation error (SITL truth){' with ' + str(overrides) if overrides else ''}: steady "
          f"{m.get('steady_error_m') or nan:.5f} m, gust peak {m.get('peak_gust_error_m') or nan:.4f} m, "
          f"settle {m.get('settle_time_s') or nan:.2f} s")
    dt = launcher.dt
    # The stub publishes after every physics step; the position samples an agent asked for are the steps on
    # its vehicle's grid phase + k / rate (sitl/link/streams.py).
    period_s = 1.0 / scn.rate_hz

    def on_grid(t: float, phase: float) -> bool:
        x = (t - phase) / period_s
        return abs(x - round(x)) < 1e-6

    print(f"stack_delay: {len(scn.ids)} drones, {a.duration:.0f} s of formation, physics step {dt * 1e3:.1f} ms")
    rows = {d: launcher.ids.index(d) for d in scn.ids}
    for d in scn.ids:
        phase = launcher.stream_phases[rows[d]]
        samples = [(w, t) for w, t in PUBLISHED if on_grid(t, phase)]
        pub_t = [w for w, _ in samples]
        delays, si = [], 0
        for t_tick, sp in _setpoints(out, d)[100:]:     # past the formation entry
            j = bisect.bisect_right(pub_t, t_tick) - 1
            if j < 0:
                continue
            sp32 = np.float32(sp)
            while si < len(STEPPED) and STEPPED[si][1] < t_tick:
                si += 1
            for step, _w, held in STEPPED[si:si + 20]:
                v = held[rows[d]]
                if v is not None and np.array_equal(np.float32(v), sp32):
                    delays.append(step * dt - samples[j][1])
                    break
        x = np.array(delays) * 1e3
        if not len(x):
            print(f"  drone {d}: no setpoints matched")
            continue
        print(f"  drone {d}: n {len(x)}  delay p50 {np.percentile(x, 50):.1f} p90 {np.percentile(x, 90):.1f} "
              f"mean {x.mean():.1f} ms;  0 steps {np.mean(x < dt * 500):.2f}, 1 step "
              f"{np.mean((x >= dt * 500) & (x < dt * 1500)):.2f}, 2+ steps {np.mean(x >= dt * 1500):.2f}")
    print("  inputs the controllers used minus SITL truth at the tick (mean / std per axis, mm or mm/s):")
    for d in scn.ids:
        ep, eq, en, enq = _input_errors(out, d, rows)
        nb = (f"neighbour p {np.round(en.mean(0) * 1e3, 1)} / {np.round(en.std(0) * 1e3, 1)}, "
              f"neighbour q std {np.round(enq.std(0) * 1e3, 1)}" if len(en) else "no neighbours")
        print(f"  drone {d}: own p {np.round(ep.mean(0) * 1e3, 1)} / {np.round(ep.std(0) * 1e3, 1)}, "
              f"own q std {np.round(eq.std(0) * 1e3, 1)}, {nb}")
    pub_t = [w for w, t in PUBLISHED if on_grid(t, launcher.stream_phases[0])]
    period = np.diff(pub_t) * 1e3
    print(f"  stub sample period p50 {np.percentile(period, 50):.1f} p99 {np.percentile(period, 99):.1f} ms, "
          f"agent exit codes {codes}, logs {out}")
    return 0 if not any(codes) else 1


if __name__ == "__main__":
    raise SystemExit(main())
