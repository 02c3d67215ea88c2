"""Where an agent's CPU goes at 50 Hz: per thread (from /proc) and per Python function (py-spy).

Flies the demo scenario through the full stack (StackFlight: stub vehicles, one `ddsmc agent` per
drone, the leader) and, during formation, samples one agent:

  threads     utime + stime of every thread of the agent process over the window, by thread name
              (Zenoh's Rust runtime names its threads rx-/tx-/net-/acc-; MAVSDK's and Python's
              threads are all "python": py-spy's thread list maps their ids to Python names)
  functions   py-spy --gil (only samples holding the GIL, i.e. Python on CPU), self and inclusive
              counts of the hottest frames, if py-spy is installed (`pip install py-spy`)

    .venv/bin/python -m bench.diagnostics.agent_profile [--drones 5] [--duration 40] [--drone 3]
        [--no-log] [--set KEY=YAML ...]

A diagnostic: prints, writes nothing to results.json (bench.bench_agent gives the figures).
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import contextlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from agent.runtime.types import CommandKind
from bench.common import CLOCK_TICKS
from sitl.demo import DEFAULT_SCENARIO
from sitl.scenario import load_scenario, resize_scenario, with_duration
from sitl.stack import StackFlight
from sitl.vehicles import StubVehicles


def thread_cpu(pid: int) -> dict[int, tuple[str, float]]:
    """tid -> (name, cpu seconds) of every thread of pid."""
    out: dict[int, tuple[str, float]] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            f = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[int(task.name)] = (name, (int(f[11]) + int(f[12])) / CLOCK_TICKS)
    return out


def python_thread_names(pid: int) -> dict[int, str]:
    """tid -> the Python thread's top-level function, from `py-spy dump` (empty without py-spy)."""
    spy = shutil.which("py-spy") or str(Path(os.sys.executable).parent / "py-spy")
    if not Path(spy).exists():
        return {}
    try:
        text = subprocess.run([spy, "dump", "--pid", str(pid), "--nonblocking"], capture_output=True, text=True,
                              timeout=20).stdout
    except (OSError, subprocess.TimeoutExpired):
        return {}
    names: dict[int, str] = {}
    for line in text.splitlines():
        # Thread 12345 (idle): "MainThread"
        parts = line.split()
        if line.startswith("Thread ") and len(parts) > 1 and '"' in line:
            with contextlib.suppress(ValueError):
                names[int(parts[1], 0)] = line.split('"', 2)[1]
    return names


def spy_functions(pid: int, seconds: float, out: Path) -> None:
    spy = Path(os.sys.executable).parent / "py-spy"
    if not spy.exists():
        print("  (py-spy not installed: no per-function profile)")
        return
    subprocess.run([str(spy), "record", "--pid", str(pid), "--duration", str(int(seconds)), "--rate", "250",
                    "--gil", "--nonblocking", "--format", "raw", "--output", str(out)], capture_output=True)


def report_functions(raw: Path, top: int = 30) -> None:
    if not raw.exists():
        return
    total, own, incl = 0, collections.Counter[str](), collections.Counter[str]()
    for line in raw.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        k = int(n)
        total += k
        frames = stack.split(";")
        own[frames[-1]] += k
        for f in set(frames):
            incl[f] += k
    print(f"\nPython holding the GIL: {total} samples at 250 Hz ({total / 250:.1f} s of CPU)")
    print("  self:")
    for f, k in own.most_common(top):
        print(f"    {100 * k / total:5.1f} %  {f}")
    print("  inclusive:")
    for f, k in incl.most_common(top + 25):
        if "runpy" in f or "typer" in f or "click" in f or "asyncio/runners" in f:
            continue
        print(f"    {100 * k / total:5.1f} %  {f}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drones", type=int, default=5)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--drone", type=int, default=3, help="the agent profiled")
    ap.add_argument("--no-log", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=YAML")
    a = ap.parse_args()
    scn = with_duration(resize_scenario(load_scenario(DEFAULT_SCENARIO), a.drones), a.duration)
    out = Path(tempfile.mkdtemp(prefix="agent-profile-"))
    overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in a.set)}
    window: dict[str, Any] = {}
    raw = out / "py-spy.txt"

    def sample(pid: int) -> None:
        time.sleep(2.0)  # past the START transient
        t0, c0 = time.monotonic(), thread_cpu(pid)
        window["names"] = python_thread_names(pid)
        spy_functions(pid, a.duration - 8.0, raw)
        window["span"], window["c0"], window["c1"] = time.monotonic() - t0, c0, thread_cpu(pid)

    vehicles = StubVehicles(scn, scn.seeds[0])
    with StackFlight(scn, out, vehicles=vehicles, swarm=f"prof{os.getpid()}", flight_log=not a.no_log,
                     agent_config=overrides) as flight:
        def on_tick(core: Any, now: float) -> None:
            if core.mode is CommandKind.START and "thread" not in window:
                pid = flight.agents[a.drone].pid
                assert pid is not None
                window["thread"] = threading.Thread(target=sample, args=(pid,), daemon=True)
                window["thread"].start()

        asyncio.run(flight.fly(on_tick))
        window["thread"].join()
        flight.stop_agents()
    span, c0, c1, names = window["span"], window["c0"], window["c1"], window.get("names", {})
    by_name: collections.Counter[str] = collections.Counter()
    for tid, (name, cpu) in c1.items():
        label = f"{name}:{names[tid]}" if names.get(tid) else name
        by_name[label] += cpu - c0.get(tid, (name, 0.0))[1]
    total = sum(by_name.values())
    print(f"agent {a.drone} of {a.drones}, {span:.1f} s of formation: {100 * total / span:.1f} % of a core")
    for label, cpu in by_name.most_common():
        if cpu > 0:
            print(f"  {100 * cpu / span:5.2f} %  {label}")
    report_functions(raw)
    print(f"(out: {out})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
