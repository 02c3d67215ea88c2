"""Scenario transforms the full-stack tools share: a swarm of another size, a shorter flight."""

from __future__ import annotations

import numpy as np

from agent.scenario import Scenario, parse_scenario


def resize_scenario(scn: Scenario, n: int) -> Scenario:
    """The scenario with n drones: the first n, or the paper's V extended (drone k hears k-2)."""
    if n == len(scn.drones):
        return scn
    data = scn.model_dump(mode="json", exclude_none=True)
    drones = data["drones"]
    if n < len(drones):
        drones = drones[:n]
        keep = {d["id"] for d in drones}
        for d in drones:
            d["neighbours"] = [j for j in d.get("neighbours", []) if j in keep]
    else:
        rng = np.random.default_rng(n)
        while len(drones) < n:
            k = len(drones) + 1
            a, b = np.array(drones[k - 3]["offset_m"]), np.array(drones[k - 5]["offset_m"])
            off = a + (a - b)
            start = off + np.append(rng.uniform(-2.5, 2.5, 2), rng.uniform(-0.6, 0.6))
            drones.append({"id": k, "offset_m": off.round(3).tolist(), "start_m": start.round(2).tolist(),
                           "neighbours": [k - 2]})
    data["drones"] = drones
    data["name"] = f"{scn.name}-{n}"
    data["formation_changes"] = [c for c in data.get("formation_changes", []) if not c.get("offsets")]
    return parse_scenario(data, data["name"])


def with_duration(scn: Scenario, duration_s: float | None) -> Scenario:
    """The scenario flown for duration_s of formation (None: as it is)."""
    if duration_s is None:
        return scn
    return scn.model_copy(update={"duration_s": float(duration_s)})
