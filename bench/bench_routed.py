"""Routed-swarm benchmark: the same flight on the single loopback mesh and across routed hosts.

    mesh:    9 agents, peers of one Zenoh mesh on loopback (sitl/stack.py)
    routed:  3 network namespaces as hosts, a `ddsmc router` each, 3 agents per host as its clients,
             router links through relays (20 ms +- 5 ms, 1 % loss), mutual TLS + per-hop ACL (sitl/routed.py)

Both fly the same scenario, seed and duration. Reported per run: formation error on the estimates the
drones fly on (mean over t >= --from) and on the truth, landed, exit codes; for the routed run the ratio
to the mesh, and the Zenoh one-way time per hop class from the agents' flight logs (every neighbour and
leader state a drone received, sender stamp to receipt, all on one kernel clock): on the sender's host
(client -> router -> client) and across one router link; the leader is a client of host 1's router.
Figures merge into bench/results.json under "routed_swarm", with the load average at start and end.

    .venv/bin/python -m bench.bench_routed [--drones 9] [--duration 30] [--no-mesh] [--no-tls]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from agent.observability.replay import load_flight
from bench.common import RESULTS
from sitl import netns
from sitl.demo import DEFAULT_SCENARIO, stack_metrics
from sitl.relay import Impairment
from sitl.routed import RoutedFlight
from sitl.scenario import Scenario, load_scenario, resize_scenario, with_duration
from sitl.stack import StackFlight


def held_error(flight: StackFlight, t_from: float) -> dict[str, float | None]:
    t = np.array(flight.truth.t)
    sel = t >= t_from
    if not sel.any():
        return {"estimate_m": None, "truth_m": None}
    return {"estimate_m": float(np.array(flight.truth.errors_estimate)[sel].mean()),
            "truth_m": float(np.array(flight.truth.errors)[sel].mean())}


def hop_transits(flight_dir: Path, host_of: dict[int, int]) -> dict[str, list[float]]:
    """One-way times (s) of every distinct state received, by hop class. A transit the agent did not
    trust (above its transit_compensation_max_s, 0.1 s) is logged as 0: counted under "over the cap"."""
    out: dict[str, list[float]] = {"same host": [], "one router link": [], "over the cap": []}
    for drone_id, log in load_flight(flight_dir).items():
        seen: set[tuple[int, int]] = set()
        for tick in log.ticks:
            heard = [(j, h) for j, h in tick.neighbours.items()]
            if tick.leader is not None:
                heard.append((0, tick.leader))
            for sender, h in heard:
                if (sender, h.seq) in seen:
                    continue
                seen.add((sender, h.seq))
                if h.transit_s <= 0:
                    out["over the cap"].append(0.0)
                    continue
                src = 1 if sender == 0 else host_of[sender]     # the leader dials host 1's router
                out["same host" if src == host_of[drone_id] else "one router link"].append(h.transit_s)
    return out


def fly(flight: StackFlight, scn: Scenario, t_from: float) -> dict[str, Any]:
    with flight:
        summary = asyncio.run(flight.fly())
        codes = list(flight.stop_agents().values())
    m = stack_metrics(scn, flight.truth, scn.seeds[0])
    return {"landed": bool(summary.get("landed")), "agent_exit_codes": codes, **held_error(flight, t_from),
            "error_at_s_estimate": m.get("estimate", {}).get("error_at_s")}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drones", type=int, default=9)
    ap.add_argument("--hosts", type=int, default=3)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--from", dest="t_from", type=float, default=10.0, help="held error from this formation time")
    ap.add_argument("--delay-ms", type=float, default=20.0)
    ap.add_argument("--jitter-ms", type=float, default=5.0)
    ap.add_argument("--loss", type=float, default=0.01)
    ap.add_argument("--recovery-ms", type=float, default=None)
    ap.add_argument("--no-mesh", action="store_true")
    ap.add_argument("--no-tls", action="store_true")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    why = netns.unavailable()
    if why:
        print(f"bench_routed: {why}")
        return 2
    base = with_duration(resize_scenario(load_scenario(DEFAULT_SCENARIO), a.drones), a.duration)
    scn = base.for_seed(base.seeds[0])
    out = Path(a.out or tempfile.mkdtemp(prefix="bench-routed-"))
    res: dict[str, Any] = {"drones": a.drones, "hosts": a.hosts, "formation_s": a.duration, "held_from_s": a.t_from,
                           "link": {"delay_ms": a.delay_ms, "jitter_ms": a.jitter_ms, "loss": a.loss,
                                    "recovery_ms": a.recovery_ms if a.recovery_ms is not None else 2 * a.delay_ms},
                           "tls": not a.no_tls, "load_avg_start": os.getloadavg()[0]}
    if not a.no_mesh:
        res["mesh"] = fly(StackFlight(scn, out / "mesh", tls=not a.no_tls, swarm=f"bmesh{os.getpid()}"), scn,
                          a.t_from)
        print("mesh:", json.dumps(res["mesh"]))
    imp = Impairment(a.delay_ms / 1e3, a.jitter_ms / 1e3, a.loss,
                     None if a.recovery_ms is None else a.recovery_ms / 1e3)
    routed = RoutedFlight(scn, out / "routed", hosts=a.hosts, link=imp, tls=not a.no_tls,
                          swarm=f"brouted{os.getpid()}")
    res["routed"] = fly(routed, scn, a.t_from)
    res["routed"]["relay"] = routed.relay_stats()
    hops = hop_transits(routed.flight_dir, routed.host_of)
    res["routed"]["zenoh_oneway_ms"] = {k: {"n": len(v), "p50": float(np.percentile(v, 50) * 1e3),
                                           "p99": float(np.percentile(v, 99) * 1e3)}
                                        for k, v in hops.items() if v and k != "over the cap"}
    res["routed"]["transits_over_cap"] = len(hops["over the cap"])
    print("routed:", json.dumps(res["routed"]))
    if "mesh" in res and res["mesh"]["estimate_m"] and res["routed"]["estimate_m"] is not None:
        res["routed_over_mesh_estimate"] = res["routed"]["estimate_m"] / res["mesh"]["estimate_m"]
        res["routed_over_mesh_truth"] = res["routed"]["truth_m"] / res["mesh"]["truth_m"]
    res["load_avg_end"] = os.getloadavg()[0]
    for k in ("routed_over_mesh_estimate", "routed_over_mesh_truth", "load_avg_start", "load_avg_end"):
        if k in res:
            print(f"  {k}: {res[k]:.3f}")
    merged = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    merged["routed_swarm"] = res
    RESULTS.write_text(json.dumps(merged, indent=2, default=str) + "\n")
    ok = res["routed"]["landed"] and not any(res["routed"]["agent_exit_codes"])
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
