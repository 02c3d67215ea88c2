"""`--scenario`: vehicles, homes, plants and wind come from a scenario file (agent.scenario)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl.cli import scenario_specs
from sitl.launcher import Launcher

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "configs" / "experiments" / "paper-field-3.yaml"

pytest.importorskip("agent.scenario")


@pytest.mark.skipif(not SCENARIO.exists(), reason="scenario file not in this checkout")
def test_scenario_homes_are_on_the_ground_below_the_start_positions() -> None:
    from sitl.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    specs, wind = scenario_specs(str(SCENARIO))
    assert [s.sysid for s in specs] == [d.id for d in sc.drones]
    leader = np.asarray(sc.leader_start_m(), float)
    for spec, d in zip(specs, sc.drones, strict=True):
        expect = leader + np.asarray(d.start_m, float)
        assert spec.home_ned[:2] == pytest.approx(expect[:2].tolist())
        assert spec.home_ned[2] == 0.0  # on the ground, not at the leader's altitude
        assert spec.plant == sc.plant_for(d.id)
    assert wind == sc.wind_params()
    launcher = Launcher(specs, base_port=9, wind=wind, seed=sc.seeds[0])
    try:
        # Each vehicle's local origin is its own home: all start at local (0, 0, 0) but at different
        # geodetic homes, and the swarm-frame offsets between homes are the scenario's.
        assert np.allclose(launcher.plant.position, 0.0)
        homes = np.array([launcher.frame.to_ned(h.lat_deg, h.lon_deg, h.alt_m) for h in launcher.homes])
        assert np.allclose(homes, [s.home_ned for s in specs], atol=1e-6)
        assert len({(h.lat_deg, h.lon_deg) for h in launcher.homes}) == len(specs)
    finally:
        launcher.close()
