"""Two agent builds in one flight: CPU per agent and per thread, odd drones on this tree, even ones on another.

On a shared 2-core host the load moves by a factor of 3 within minutes, and an agent's CPU with it
(contention inflates every cost), so two runs one after the other compare the hosts' loads, not the
builds. Here both builds fly together under the same load: the drones with odd ids run this tree's
agent, the even ones `--other`'s (e.g. `git worktree add --detach /tmp/base main`), the wire format
being the same; `--swap` flips the groups (a drone's role, e.g. hearing the leader, costs too: run
both and compare the mean of the two). During formation it samples every agent's threads from /proc:

  main        the event loop (tick, drains, carry-out, asyncio)
  flightlog   the flight-log writer thread
  zenoh-rust  Zenoh's own runtime threads (rx-/tx-/net-/acc-/app-, tokio)
  zenoh-cb    the Python threads Zenoh runs subscriber callbacks on (pyo3; named by py-spy if installed)
  rerun       Rerun's threads (the onboard .rrd)
  other       the rest: MAVSDK's threads (receive, callbacks, timers) and the loop watchdog

    .venv/bin/python -m bench.diagnostics.agent_ab --other DIR [--drones 6] [--duration 30] [--swap]

A diagnostic: prints, writes nothing to results.json (bench.bench_agent gives the figures).
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import yaml

import agent.leader as leader_module
from agent.runtime.types import CommandKind
from bench.diagnostics.agent_profile import python_thread_names, thread_cpu
from sitl.demo import DEFAULT_SCENARIO
from sitl.scenario import load_scenario, resize_scenario, with_duration
from sitl.stack import StackFlight
from sitl.vehicles import StubVehicles

GROUPS = ("main", "flightlog", "zenoh-rust", "zenoh-cb", "rerun", "other")
ZENOH_RUST = ("rx-", "tx-", "net-", "acc-", "app-", "tokio")
RERUN = ("file_writer", "ChunkBatcher", "RecordingStream")


def thread_group(pid: int, tid: int, comm: str, pyname: str) -> str:
    """comm: the OS thread name; pyname: the Python thread's name from py-spy ("" if unknown)."""
    if tid == pid:
        return "main"
    if pyname.startswith("flightlog") or comm.startswith("flightlog"):
        return "flightlog"
    if "pyo3" in pyname:
        return "zenoh-cb"
    if comm.startswith(ZENOH_RUST):
        return "zenoh-rust"
    if comm.startswith(RERUN):
        return "rerun"
    return "other"


def threads(pid: int, names: dict[int, str]) -> dict[int, tuple[str, float]]:
    """tid -> (group, cpu seconds)."""
    return {tid: (thread_group(pid, tid, comm, names.get(tid, "")), cpu)
            for tid, (comm, cpu) in thread_cpu(pid).items()}


def _drop_keys(path: Path, keys: list[str]) -> None:
    data = yaml.safe_load(path.read_text())
    for key in keys:
        *parents, leaf = key.split(".")
        node = data
        for k in parents:
            node = node.get(k, {})
        node.pop(leaf, None)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--other", required=True, help="another checkout of the project (its agent flies the even ids)")
    ap.add_argument("--drones", type=int, default=6)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--drop", action="append", default=[], metavar="KEY",
                    help="a config key the other tree does not know (e.g. flight_log.rrd_rate_hz): left out of its "
                         "agents' configs")
    ap.add_argument("--swap", action="store_true", help="odd ids on --other, even ids on this tree")
    a = ap.parse_args()
    other = str(Path(a.other).resolve())
    scn = with_duration(resize_scenario(load_scenario(DEFAULT_SCENARIO), a.drones), a.duration)
    out = Path(tempfile.mkdtemp(prefix="agent-ab-"))
    window: dict[str, Any] = {}

    def on_other(i: int) -> bool:
        return (i % 2 == 0) != a.swap

    # Two builds on purpose: the leader (this process) must not refuse the mixed-version swarm.
    leader_module.version = lambda: None  # type: ignore[assignment]
    with StackFlight(scn, out, vehicles=StubVehicles(scn, scn.seeds[0]), swarm=f"ab{os.getpid()}") as flight:
        for i, p in flight.agents.items():
            if on_other(i):  # restart it from the other tree before it got anywhere
                p.kill()
                _drop_keys(flight.config_path(i), a.drop)
                p.cmd = ["env", "-C", other, *p.cmd]
                p.start()

        def sample(key: str) -> None:  # off the leader's tick: py-spy and /proc take a while
            if "names" not in window:  # py-spy's Python thread names (zenoh-cb counts as other without it)
                window["names"] = {i: python_thread_names(p.pid) for i, p in flight.agents.items() if p.pid}
            window[key] = {i: threads(p.pid, window["names"].get(i, {})) for i, p in flight.agents.items()
                           if p.pid is not None}
            window["t" + key[1]] = time.monotonic()

        def on_tick(core: Any, now: float) -> None:
            if core.mode is CommandKind.START and "start" not in window:
                window["start"] = threading.Thread(target=sample, args=("c0",), daemon=True)
                window["start"].start()
            elif core.mode is CommandKind.LAND and "end" not in window and "start" in window:
                window["start"].join()
                window["end"] = threading.Thread(target=sample, args=("c1",), daemon=True)
                window["end"].start()

        summary = asyncio.run(flight.fly(on_tick))
        if "end" not in window:
            print(f"agent_ab: the flight never reached LAND ({summary}); see {out}/logs")
            return 1
        window["end"].join()
        flight.stop_agents()
    span = window["t1"] - window["t0"]
    per: dict[str, collections.Counter[str]] = {"this": collections.Counter(), "other": collections.Counter()}
    count = collections.Counter[str]()
    for i, c1 in window["c1"].items():
        side = "other" if on_other(i) else "this"
        count[side] += 1
        c0 = window["c0"].get(i, {})
        for tid, (group, cpu) in c1.items():
            per[side][group] += cpu - c0.get(tid, (group, 0.0))[1]
    load = os.getloadavg()
    print(f"agent_ab: {a.drones} drones, {span:.1f} s of formation, landed {summary.get('landed')}, "
          f"load {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}; odd ids on {'--other' if a.swap else 'this tree'}")
    print(f"  {'% of a core per agent':<24}" + "".join(f"{g:>11}" for g in (*GROUPS, "total")))
    for side in ("this", "other"):
        n = max(1, count[side])
        vals = [100 * per[side][g] / span / n for g in GROUPS]
        print(f"  {side + ' (' + str(count[side]) + ' agents)':<24}" + "".join(f"{v:11.2f}" for v in vals)
              + f"{sum(vals):11.2f}")
    print(f"(out: {out})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
