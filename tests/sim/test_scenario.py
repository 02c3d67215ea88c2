from pathlib import Path

import pytest
import yaml

from sitl.scenario import ScenarioError, load_scenario, parse_scenario, resize_scenario

SUITE = Path(__file__).resolve().parents[2] / "configs" / "experiments"
BASE = {
    "name": "t", "duration_s": 5, "drones": [
        {"id": 1, "offset_m": [0, -2, 0], "sees_leader": True},
        {"id": 2, "offset_m": [0, -4, 0], "neighbours": [1]},
    ],
}


def with_(**changes: object) -> dict:
    d = yaml.safe_load(yaml.safe_dump(BASE))
    d.update(changes)
    return d


@pytest.mark.parametrize("path", sorted(SUITE.glob("*.yaml")), ids=lambda p: p.name)
def test_every_suite_scenario_loads(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.graph().n == len(sc.drones)


def test_issue_example_keys_are_accepted() -> None:
    sc = parse_scenario(with_(
        seeds=[1, 2], rate_hz=50, controller={"type": "ddsmc"},
        leader={"trajectory": {"type": "circle", "radius_m": 20, "speed_mps": 1.0, "altitude_m": 10}},
        plant={"velocity_time_constant_s": 0.25, "max_acceleration_mps2": 5, "max_speed_mps": 8,
               "drag_per_s": 0.3, "latency_s": 0.02},
        plant_changes=[{"t_s": 35, "drones": [2], "plant": {"drag_per_s": 0.9}}],
        wind={"mean_mps": 2, "max_mps": 3, "direction_deg": 45, "gust": {"t_s": 26, "duration_s": 0.5, "peak_mps": 7}},
        formation_changes=[{"t_s": 20, "scale": 0.5}, {"t_s": 45, "scale": 1.0}]))
    assert sc.plant_change_params(sc.plant_changes[0], 2).drag_per_s == 0.9
    assert sc.plant_for(2).drag_per_s == 0.3
    assert sc.event_times() == [20, 26, 35, 45]


@pytest.mark.parametrize("data, message", [
    (with_(speed=3), "speed: Extra inputs are not permitted"),
    (with_(duration_s=-1), "duration_s: Input should be greater than 0"),
    (with_(drones=[{"id": 1, "offset_m": [0, 0, 0], "sees_leader": True}, {"id": 1, "offset_m": [0, 1, 0]}]),
     "duplicate drone ids [1]"),
    (with_(drones=[{"id": 1, "offset_m": [0, 0, 0]}, {"id": 2, "offset_m": [0, 1, 0], "neighbours": [1]}]),
     "drones [1, 2] cannot be reached"),
    (with_(drones=[{"id": 1, "offset_m": [0, 0, 0], "sees_leader": True, "neighbours": [7]}]),
     "neighbour 7, which is not in the swarm"),
    (with_(drones=[{"id": 1, "offset_m": [0, 0], "sees_leader": True}]), "drones.0.offset_m"),
    (with_(plant={"drag_per_s": -1}), "plant.drag_per_s"),
    (with_(plant={"drag": 1}), "plant.drag: Extra inputs are not permitted"),
    (with_(plant_changes=[{"t_s": 1, "drones": [9], "plant": {}}]), "plant_changes.0.drones: [9] not in the swarm"),
    (with_(controller={"type": "pid"}), "controller.type"),
    (with_(leader={"trajectory": {"type": "circle"}}), "needs speed_mps > 0"),
    (with_(wind={"mean_mps": 4, "max_mps": 3}), "max_mps must be >= mean_mps"),
    (with_(rate_hz=0), "rate_hz"),
])
def test_field_level_errors(data: dict, message: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(data)
    assert message in str(exc.value)


def test_not_a_mapping_and_bad_yaml(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="a scenario is a YAML mapping"):
        parse_scenario([1, 2])
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")


def test_resize_scenario_to_nine_keeps_a_spanning_tree():
    scn = resize_scenario(load_scenario(SUITE / "paper-gust-7.yaml"), 9)
    assert scn.ids == tuple(range(1, 10))
    assert scn.graph().reachable_from_leader() == set(range(1, 10))
    assert resize_scenario(scn, 3).ids == (1, 2, 3)


def test_each_seed_flies_its_own_starts_and_gust_times_within_the_bounds() -> None:
    import numpy as np

    path = Path(__file__).resolve().parents[2] / "configs/experiments/paper-gust-7.yaml"
    data = yaml.safe_load(path.read_text())
    base = parse_scenario({**data, "variation": {"start_m": 0.0, "gust_time_s": 0.0}})
    varied = parse_scenario({**data, "variation": {"start_m": 0.5, "gust_time_s": 2.0}})
    a, b, again = varied.for_seed(3), varied.for_seed(4), varied.for_seed(3)
    assert a == again                                       # a pure function of the seed
    assert a.wind.gust.t_s != b.wind.gust.t_s
    for sc in (a, b):
        assert abs(sc.wind.gust.t_s - base.wind.gust.t_s) <= 2.0
        for d, d0 in zip(sc.drones, base.drones, strict=True):
            dev = np.subtract(d.start_m, d0.start_m)
            assert np.all(np.abs(dev[:2]) <= 0.5) and abs(dev[2]) <= 0.125
        assert sc.variation.start_m == 0 and sc.for_seed(9) == sc   # applied once
    assert base.for_seed(3) is base                          # no variation: the scenario itself
