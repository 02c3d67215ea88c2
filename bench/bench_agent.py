"""Agent benchmark: 9 SITL vehicles + 9 agent processes + the leader at 50 Hz on this machine.

Measures, during formation flight only:
  loop jitter p99     tick start - deadline, worst agent (ms)
  latency p99         own GPS sample received -> setpoint handed to MAVSDK (ms); includes the
                      sample's age at the tick, up to one telemetry period, as telemetry and the
                      loop are not phase-locked
  Zenoh one-way p99   sender wall clock -> receiver (same host clock) (ms)
  own sample age      age of the older own position/velocity sample at the tick, p99, and the share of
                      ticks that ran on the previous period's sample (it arrived after the tick began)
  CPU per agent       utime + stime over the formation window / window length (% of one core)
  missed deadlines    summed over agents (whole flight)
  load average        the host's 1/5/15-min load at the start and at the end (a shared host moves every figure)
Prints a table and merges the figures into bench/results.json under the key "agent" ("agent_no_log"
with --no-log).

`--cpu-quota 0.25`: an emulated Raspberry Pi 4. Each agent process runs in a cgroup of its own limited to
that share of one core (bench/cpu_limit.py: cgroup v2 cpu.max, or v1 cfs quota) from its start on; the
figures go under "agent_cpu_quota" with the time each agent spent throttled.

    .venv/bin/python -m bench.bench_agent [--drones 9] [--duration 30] [--no-log] [--cpu-quota 0.25]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from agent.runtime.types import CommandKind
from bench.common import RESULTS, cpu_seconds
from bench.cpu_limit import CpuLimit
from sitl.demo import DEFAULT_SCENARIO
from sitl.link.streams import STREAM_PHASE_MODES
from sitl.scenario import (
    load_scenario,
    resize_scenario,
    with_duration,
)
from sitl.stack import StackFlight
from sitl.vehicles import StubVehicles


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drones", type=int, default=9)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--no-log", action="store_true", help="Agents without their flight log.")
    ap.add_argument("--stream-phases", choices=STREAM_PHASE_MODES, default="random",
                    help="the stub vehicles' telemetry phases (sitl/link/streams.py stream_phase_offsets); "
                         "not the default: the result is not merged into bench/results.json")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=YAML",
                    help="Agent config field for every agent, e.g. --set timing.phase_lock=false (A/B runs; "
                         "the result is not merged into bench/results.json).")
    ap.add_argument("--cpu-quota", type=float, default=None, metavar="CORES",
                    help="each agent in its own cgroup limited to CORES of one core (e.g. 0.25)")
    a = ap.parse_args()
    scn = with_duration(resize_scenario(load_scenario(DEFAULT_SCENARIO), a.drones), a.duration)
    out = Path(a.out or tempfile.mkdtemp(prefix="bench-agent-"))
    overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in a.set)}
    window: dict[str, Any] = {}

    load0 = os.getloadavg()
    vehicles = StubVehicles(scn, scn.seeds[0], stream_phases=a.stream_phases)
    limit = CpuLimit(a.cpu_quota, "bench-agent") if a.cpu_quota else None
    with contextlib.ExitStack() as stack:
        if limit is not None:
            stack.enter_context(limit)
        res = _fly(a, scn, out, vehicles, overrides, window, limit)
    # The host's 1/5/15-min load before and after: on a shared host every figure above moves with it.
    res["load_avg_start"], res["load_avg_end"] = [round(x, 2) for x in load0], [round(x, 2) for x in os.getloadavg()]
    return _report(a, res, overrides)


def _fly(a: argparse.Namespace, scn: Any, out: Path, vehicles: StubVehicles, overrides: dict[str, Any],
         window: dict[str, Any], limit: CpuLimit | None) -> dict[str, Any]:
    with StackFlight(scn, out, vehicles=vehicles, swarm=f"bench{os.getpid()}", stats=True,
                     flight_log=not a.no_log, agent_config=overrides) as flight:
        if limit is not None:
            for p in flight.agents.values():
                if p.pid is not None:
                    limit.add(p.pid)

        def cpu() -> list[float]:
            return [cpu_seconds(p.pid) if p.pid is not None else float("nan") for p in flight.agents.values()]

        def on_tick(core: Any, now: float) -> None:
            if core.mode is CommandKind.START and "t0" not in window:
                window["t0"] = time.monotonic()
                window["cpu0"] = cpu()
                window["self0"] = time.process_time()
            elif core.mode is CommandKind.LAND and "t1" not in window and "t0" in window:
                window["t1"] = time.monotonic()
                window["cpu1"] = cpu()
                window["self1"] = time.process_time()

        summary = asyncio.run(flight.fly(on_tick))
        codes = list(flight.stop_agents().values())
    rec, launcher = flight.truth, vehicles.launcher
    stats = [json.loads((out / f"stats-{i}.json").read_text()) for i in scn.ids
             if (out / f"stats-{i}.json").exists()]
    span = float(window["t1"]) - float(window["t0"]) if "t1" in window else float("nan")
    cpu = [(c1 - c0) / span * 100 for c0, c1 in zip(window.get("cpu0", []), window.get("cpu1", []), strict=False)]
    own = (float(window["self1"]) - float(window["self0"])) / span * 100 if "t1" in window else float("nan")

    def worst(key: str) -> float:
        vals = [s[key] for s in stats if s.get(key) is not None]
        return max(vals) if vals else float("nan")

    res = {
        "drones": len(scn.ids), "rate_hz": scn.rate_hz, "formation_s": a.duration,
        "loop_jitter_p99_ms": worst("jitter_p99_ms"), "loop_jitter_p50_ms": worst("jitter_p50_ms"),
        "telemetry_to_setpoint_p99_ms": worst("latency_p99_ms"),
        "telemetry_to_setpoint_p50_ms": worst("latency_p50_ms"),
        "zenoh_oneway_p99_ms": worst("zenoh_p99_ms"), "zenoh_oneway_p50_ms": worst("zenoh_p50_ms"),
        "own_sample_age_p99_ms": worst("sample_age_p99_ms"),
        "ticks_on_previous_sample_pct": worst("previous_sample_pct"),
        "cpu_per_agent_pct_mean": sum(cpu) / len(cpu) if cpu else float("nan"),
        "cpu_per_agent_pct_max": max(cpu) if cpu else float("nan"),
        "cpu_sitl_plus_leader_pct": own,
        "missed_deadlines_total": sum(int(s.get("missed", 0)) for s in stats),
        "overruns_total": sum(int(s.get("overruns", 0)) for s in stats),
        "watchdog_trips": sum(int(s.get("watchdog_trips", 0)) for s in stats),
        "steady_error_m": (sum(rec.errors[len(rec.errors) // 2:]) / max(1, len(rec.errors) - len(rec.errors) // 2))
        if rec.errors else None,
        "sitl_lag_s": launcher.stats.lag_s, "sitl_stalls": launcher.stats.overruns,
        "landed": summary.get("landed"), "agent_exit_codes": codes, "host_cpus": os.cpu_count(),
    }
    if limit is not None:
        throttled = limit.throttled_s()
        res["cpu_quota_cores"] = limit.cores
        res["throttled_s_max"] = max(throttled.values()) if throttled else float("nan")
    return res


def _report(a: argparse.Namespace, res: dict[str, Any], overrides: dict[str, Any]) -> int:
    width = max(len(k) for k in res)
    print(f"bench_agent: {res['drones']} vehicles + {res['drones']} agents + leader at {res['rate_hz']:.0f} Hz")
    for k, v in res.items():
        print(f"  {k:<{width}}  {v:.3f}" if isinstance(v, float) else f"  {k:<{width}}  {v}")
    path = RESULTS
    merged = json.loads(path.read_text()) if path.exists() else {}
    if overrides or a.stream_phases != "random":
        print(f"  (overrides {overrides}, stream phases {a.stream_phases}: not written to {path})")
    else:
        key = "agent_cpu_quota" if a.cpu_quota else "agent_no_log" if a.no_log else "agent"
        merged[key] = res
        path.write_text(json.dumps(merged, indent=2, default=str) + "\n")
    return 0 if res["landed"] and not any(res["agent_exit_codes"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
