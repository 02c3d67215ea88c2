"""The scenario as the simulators read it: the agent's file format (agent/scenario.py) plus what its
plant and wind sections mean (PlantParams, WindParams), and the transforms the full-stack tools share.

Every simulator (the batch simulator, the experiments, the tuner, the SITL stub's scenario mode, the
full-stack harness) loads scenarios through this module; an agent-side Scenario has no plant.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pydantic import model_validator

from agent import scenario as fmt
from agent.scenario import EstimateSpec, PlantChange, PlantOverride, ScenarioError, leader_trajectory
from sitl.estimate import ESTIMATE_FIELDS, EstimateParams
from sitl.estimate import PRESETS as ESTIMATE_PRESETS
from sitl.plant import PLANT_FIELDS, PlantParams
from sitl.plant import PRESETS as PLANT_PRESETS
from sitl.wind import Gust, WindParams

__all__ = ["Scenario", "ScenarioError", "leader_trajectory", "load_scenario", "parse_scenario", "resize_scenario",
           "with_duration"]

assert set(PlantOverride.model_fields) - {"preset"} == set(PLANT_FIELDS), \
    "agent.scenario.PlantOverride must mirror PlantParams"
assert set(EstimateSpec.model_fields) - {"preset"} == set(ESTIMATE_FIELDS), \
    "agent.scenario.EstimateSpec must mirror EstimateParams"
assert set(fmt.PLANT_PRESET_NAMES) == set(PLANT_PRESETS) and set(fmt.ESTIMATE_PRESET_NAMES) == set(ESTIMATE_PRESETS)


def _apply(override: PlantOverride, base: PlantParams) -> PlantParams:
    """The override on top of `base`, or on top of its preset when it names one."""
    start = PLANT_PRESETS[override.preset] if override.preset is not None else base
    return start.updated(**override.changes())


def estimate_of(spec: EstimateSpec) -> EstimateParams:
    try:
        return ESTIMATE_PRESETS[spec.preset].updated(**spec.changes())
    except ValueError as exc:
        raise ValueError(f"estimate: {exc}") from None


class Scenario(fmt.Scenario):
    """A scenario file with its plant, estimate and wind as the simulators model them."""

    @model_validator(mode="after")
    def _estimate_is_valid(self) -> Scenario:
        estimate_of(self.estimate)
        return self

    def estimate_params(self) -> EstimateParams:
        return estimate_of(self.estimate)

    def plant_for(self, drone_id: int) -> PlantParams:
        base = _apply(self.plant, PlantParams())
        d = self.drone(drone_id)
        return _apply(d.plant, base) if d.plant else base

    def plant_change_params(self, change: PlantChange, drone_id: int) -> PlantParams:
        """The plant a drone has after `change` (applied on top of its current scenario plant)."""
        current = self.plant_for(drone_id)
        for c in self.plant_changes:
            if c.t_s > change.t_s:
                break
            if drone_id in c.drones:
                current = _apply(c.plant, current)
            if c is change:
                break
        return current

    def wind_params(self) -> WindParams:
        w = self.wind
        return WindParams(mean_mps=w.mean_mps, max_mps=w.max_mps, direction_deg=w.direction_deg,
                          turbulence_mps=w.turbulence_mps, length_scale_m=w.length_scale_m,
                          gusts=tuple(Gust(g.t_s, g.duration_s, g.peak_mps, g.direction_deg)
                                      for g in w.all_gusts()))


def parse_scenario(data: Any, source: str = "<scenario>") -> Scenario:
    return fmt.parse_as(Scenario, data, source)


def load_scenario(path: str | Path) -> Scenario:
    return fmt.load_as(Scenario, path)


def with_spares(scn: Scenario, n: int) -> Scenario:
    """The scenario with n spares (`spare: true`) on the ground behind the formation's start, ids after
    the last drone's; each spare's own slot behind the formation, its row hearing drone 1's."""
    if n <= 0:
        return scn
    data = scn.model_dump(mode="json", exclude_none=True)
    first = data["drones"][0]["id"]
    top = max(d["id"] for d in data["drones"])
    for k in range(1, n + 1):
        i = top + k
        off = [-3.0 * k, -10.0, 0.0]
        data["drones"].append({"id": i, "offset_m": off, "start_m": [-6.0 - 3.0 * k, -10.0, 0.0],
                               "neighbours": [first], "spare": True})
        for table in data.get("formations", {}).values():
            table[i] = off
    data["name"] = f"{scn.name}+{n}spare"
    return parse_scenario(data, data["name"])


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
