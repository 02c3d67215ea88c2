"""Effective loop delay of the full stack, as the SITL vehicles feel it.

For every FORMATION setpoint an agent logged, find (a) the telemetry sample it was computed from
(the stub's last publish before the tick) and (b) the first physics step of the stub that
integrated it. The stub integrates each step with the setpoint it holds when the step runs, so
(b) - (a) in sim time is the delay the batch simulator does not have: 0 when the setpoint is back
within one physics step of its sample, one step (5 ms at 200 Hz) when it is late for it, and so on.
The batch simulator's formation error grows with that delay (docs/architecture.md, "Stack vs batch").

    .venv/bin/python bench/stack_delay.py [--duration 30]

Prints per drone the delay's percentiles and its split into 0 / 1 / 2+ physics steps, and the
period of the stub's position samples on the wall clock (how regularly its physics thread ran).
A diagnostic: instruments the launcher by wrapping two of its methods in this process only;
nothing is written to results.json.
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import sitl.launcher as launcher_mod  # noqa: E402
from agent.demo import DEFAULT_SCENARIO, _fly, with_duration  # noqa: E402
from agent.scenario import load_scenario  # noqa: E402

PUBLISHED: list[tuple[float, float]] = []                       # (monotonic, sim time of the state)
STEPPED: list[tuple[int, float, list[Any]]] = []                 # (step, monotonic, setpoint held per vehicle)


def _instrument() -> None:
    cls = launcher_mod.Launcher
    publish, physics = cls._publish, cls._physics_step

    def _publish(self: Any, t: float) -> None:
        PUBLISHED.append((time.monotonic(), t))
        publish(self, t)

    def _physics_step(self: Any, step: int) -> None:
        held = [None if c.offboard_sp is None else c.offboard_sp.velocity for c in self.cores]
        STEPPED.append((step, time.monotonic(), held))
        physics(self, step)

    cls._publish, cls._physics_step = _publish, _physics_step  # type: ignore[method-assign]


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
    a = ap.parse_args()
    _instrument()
    scn = with_duration(load_scenario(DEFAULT_SCENARIO), a.duration)
    out = Path(tempfile.mkdtemp(prefix="stack-delay-"))
    _, _, codes, launcher = asyncio.run(_fly(scn, out, scn.seeds[0], f"delay{os.getpid()}", None))
    dt = launcher.dt
    # _publish runs every physics step; the position samples the agents asked for are the steps on
    # the 1/rate grid (every stream is sent on its rate's grid from t = 0, sitl/vehicle.py).
    period_s = 1.0 / scn.rate_hz
    samples = [(w, t) for w, t in PUBLISHED if abs(t / period_s - round(t / period_s)) < 1e-6]
    pub_t = [w for w, _ in samples]
    print(f"stack_delay: {len(scn.ids)} drones, {a.duration:.0f} s of formation, physics step {dt * 1e3:.1f} ms")
    for vi, d in enumerate(scn.ids):
        delays, si = [], 0
        for t_tick, sp in _setpoints(out, d)[100:]:     # past the formation entry
            j = bisect.bisect_right(pub_t, t_tick) - 1
            if j < 0:
                continue
            sp32 = np.float32(sp)
            while si < len(STEPPED) and STEPPED[si][1] < t_tick:
                si += 1
            for step, _w, held in STEPPED[si:si + 20]:
                v = held[vi]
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
    period = np.diff(pub_t) * 1e3
    print(f"  stub sample period p50 {np.percentile(period, 50):.1f} p99 {np.percentile(period, 99):.1f} ms, "
          f"agent exit codes {codes}, logs {out}")
    return 0 if not any(codes) else 1


if __name__ == "__main__":
    raise SystemExit(main())
