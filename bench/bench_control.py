"""Controller and batch-simulator speed. Prints a table, writes bench/results.json["control"].

Ratios are measured in the same run (the machine is noisy); absolute figures are medians of
several repeats.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from agent.control.drone import DroneController
from agent.control.errors import SwarmErrors, swarm_errors
from agent.control.factory import make_law
from agent.control.graph import FormationGraph
from agent.control.law import LawInputs
from bench.common import ROOT, print_table, update_results
from sitl.batch import simulate
from sitl.scenario import load_scenario


def per_drone_us(kind: str, steps: int = 4000, repeats: int = 5) -> float:
    rng = np.random.default_rng(0)
    c = DroneController(3, kind, None, 0.02)
    offs = {1: np.zeros(3), 2: np.array([0, -2.0, 0]), 3: np.array([1.0, -2.0, 0])}
    data = [((rng.normal(size=3), rng.normal(size=3)),
             {1: (rng.normal(size=3), rng.normal(size=3)), 2: (rng.normal(size=3), rng.normal(size=3))})
            for _ in range(steps)]
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for own, nb in data:
            c.step(own, nb, None, offs)
        out.append((time.perf_counter() - t0) / steps * 1e6)
    return statistics.median(out)


def vectorised_us_per_drone(kind: str, n: int = 1000, steps: int = 300, with_errors: bool = True) -> float:
    rng = np.random.default_rng(1)
    ids = list(range(1, n + 1))
    nbrs = {i: ([] if i == 1 else [i - 1] + ([i - 2] if i > 2 else [])) for i in ids}
    g = FormationGraph.from_neighbours(nbrs, sees_leader=[1])
    law = make_law(kind, None, n, 0.02)
    d = rng.normal(size=(n, 3))
    xi_d = g.degrees[:, None] * d - g.adjacency @ d
    p, q = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    p0, q0 = np.zeros(3), np.ones(3)
    pre = swarm_errors(p, q, p0, q0, d, g.adjacency, g.leader_links)
    # The errors as the batch simulator computes them: SwarmErrors, built once per graph (bit for
    # bit swarm_errors; a neighbour gather instead of a dense 1000 x 1000 matmul for this graph).
    errors_of = SwarmErrors(g.adjacency, g.leader_links)
    t0 = time.perf_counter()
    for _ in range(steps):
        xi_p, xi_q, eps = errors_of(p, q, p0, q0, d) if with_errors else pre
        law.step(LawInputs(xi_p, xi_q, eps, g.degrees, xi_d))
    return (time.perf_counter() - t0) / steps / n * 1e6


def batch_seconds() -> tuple[float, int]:
    sc = load_scenario(ROOT / "configs/experiments/paper-gust-7.yaml")
    seeds = list(range(100, 120))  # 20 seeds x 5 drones = 100 drone-flights of 70 s
    t0 = time.perf_counter()
    simulate(sc, "ddsmc", seeds=seeds)
    return time.perf_counter() - t0, len(seeds) * len(sc.drones)


def main() -> None:
    dd = per_drone_us("ddsmc")
    bl = per_drone_us("baseline")
    vec = vectorised_us_per_drone("ddsmc", with_errors=False)
    vec_e = vectorised_us_per_drone("ddsmc", with_errors=True)
    bsec, flights = batch_seconds()
    rows = [
        ("per-drone DDSMC step (µs)", f"{dd:.1f}", "<= 20", "yes" if dd <= 20 else "no"),
        ("per-drone baseline step (µs)", f"{bl:.1f}", "", ""),
        ("DDSMC / baseline per-drone", f"{dd / bl:.2f}", "<= 3", "yes" if dd / bl <= 3 else "no"),
        ("vectorised law, n=1000 (µs/drone)", f"{vec:.3f}", "<= 2", "yes" if vec <= 2 else "no"),
        ("vectorised law + errors, n=1000 (µs/drone)", f"{vec_e:.3f}", "", ""),
        (f"batch: {flights} drone-flights of 70 s (s)", f"{bsec:.2f}", "<= 2", "yes" if bsec <= 2 else "no"),
    ]
    print_table("Controller and batch simulator", rows)
    update_results("control", {
        "per_drone_ddsmc_us": dd, "per_drone_baseline_us": bl, "ddsmc_over_baseline": dd / bl,
        "vectorised_law_us_per_drone_n1000": vec, "vectorised_law_and_errors_us_per_drone_n1000": vec_e,
        "batch_100_drone_flights_70s_s": bsec,
    })


if __name__ == "__main__":
    main()
