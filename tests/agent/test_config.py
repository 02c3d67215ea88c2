"""Agent configs: the shipped ones load; every bad field is named; unknown keys rejected."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.config import ConfigError, load_config, parse_config

ROOT = Path(__file__).resolve().parents[2]
INLINE = {
    "swarm": "t1", "drone_id": 2,
    "mavlink": {"url": "udpin://0.0.0.0:14541"},
    "zenoh": {"listen": ["tcp/127.0.0.1:7502"], "connect": ["tcp/127.0.0.1:7501"]},
    "formation": {"drones": [{"id": 1, "offset_m": [0, 0, 0], "sees_leader": True},
                             {"id": 2, "offset_m": [0, 2, 0], "neighbours": [1]}]},
}


def errors_of(data: dict) -> dict[str, str]:
    with pytest.raises(ConfigError) as exc:
        parse_config(data, ROOT / "configs")
    return dict(exc.value.errors)


def test_inline_config_resolves():
    plan = parse_config(INLINE)
    assert plan.neighbours == (1,) and not plan.sees_leader
    assert plan.takeoff_altitude_m == 10.0
    assert plan.graph.ids == (1, 2)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_shipped_drone_configs_load(n):
    plan = load_config(ROOT / f"configs/drone-{n}.yaml")
    assert plan.drone_id == n
    assert plan.scenario is not None


def test_unknown_key_is_rejected_by_name():
    errs = errors_of({**INLINE, "zenho": {}})
    assert "zenho" in errs


def test_unknown_drone_id():
    errs = errors_of({**INLINE, "drone_id": 9})
    assert "drone 9 is not in the swarm" in errs["drone_id"]


def test_neighbour_not_in_swarm():
    bad = {**INLINE, "formation": {"drones": [{"id": 1, "offset_m": [0, 0, 0], "sees_leader": True},
                                              {"id": 2, "offset_m": [0, 2, 0], "neighbours": [7]}]}}
    errs = errors_of(bad)
    assert "neighbour 7" in errs["formation.drones.1.neighbours"]


def test_no_spanning_tree():
    bad = {**INLINE, "formation": {"drones": [{"id": 1, "offset_m": [0, 0, 0]},
                                              {"id": 2, "offset_m": [0, 2, 0], "neighbours": [1]}]}}
    assert "spanning tree" in errors_of(bad)["formation.drones"]


def test_bad_endpoint_and_url_and_rate_all_reported_together():
    errs = errors_of({**INLINE, "zenoh": {"listen": ["tcp/127.0.0.1"], "connect": ["tcp/127.0.0.1:99999"]},
                      "mavlink": {"url": "udpin:/0.0.0.0:14540"}})
    assert {"zenoh.listen.0", "zenoh.connect.0", "mavlink.url"} <= set(errs)
    errs = errors_of({**INLINE, "rate_hz": 0})
    assert "rate_hz" in errs and "greater than 0" in errs["rate_hz"]


def test_multicast_is_opt_in_and_peer_needs_someone():
    errs = errors_of({**INLINE, "zenoh": {}})
    assert "reaches nobody" in errs["zenoh"]
    parse_config({**INLINE, "zenoh": {"multicast": True}})
    assert "router" in errors_of({**INLINE, "zenoh": {"mode": "client"}})["zenoh.connect"]


def test_missing_scenario_file_named():
    errs = errors_of({**INLINE, "formation": {"scenario": "nope.yaml"}})
    assert "cannot read" in errs["formation.scenario"]


def test_serial_url_accepted():
    fence = {"north_m": [-50, 50], "east_m": [-50, 50], "down_m": [-30, -2]}
    parse_config({**INLINE, "mavlink": {"url": "serial:///dev/ttyACM0:57600"}, "safety": {"geofence": fence}})


def test_default_takeoff_altitude_is_the_drones_starting_slot():
    """Leader altitude less start_m z (NED down): formation flight starts from the scenario's
    geometry, the batch simulator's t = 0 (the paper suite staggers its starts by +-0.6 m)."""
    data = {**INLINE, "formation": {"drones": [
        {"id": 1, "offset_m": [0, 0, 0], "start_m": [0, 0, 0.6], "sees_leader": True},
        {"id": 2, "offset_m": [0, 2, 0], "start_m": [1, 2, -0.5], "neighbours": [1]}]}}
    assert parse_config(data).takeoff_altitude_m == pytest.approx(10.5)
    assert parse_config({**data, "drone_id": 1}).takeoff_altitude_m == pytest.approx(9.4)
    assert parse_config({**data, "takeoff_altitude_m": 7.0}).takeoff_altitude_m == 7.0
    deep = {**data, "formation": {"drones": [
        {"id": 1, "offset_m": [0, 0, 0], "start_m": [0, 0, 12.0], "sees_leader": True},
        {"id": 2, "offset_m": [0, 2, 0], "neighbours": [1]}]}, "drone_id": 1}
    assert "takeoff_altitude_m" in errors_of(deep)


def test_timing_knobs_live_in_their_section_and_old_keys_say_where():
    plan = parse_config({**INLINE, "timing": {"phase_lock_lead_s": 0.001, "wake_margin_s": 0.0}})
    assert plan.config.timing.phase_lock_lead_s == 0.001 and plan.config.timing.wake_margin_s == 0.0
    errs = errors_of({**INLINE, "phase_lock_lead_s": 0.001, "telemetry_rate_hz": 50})
    assert "phase_lock_lead_s is now timing.phase_lock_lead_s" in " ".join(errs.values())
    assert "telemetry_rate_hz is now timing.telemetry_rate_hz" in " ".join(errs.values())


def test_flight_log_goes_where_the_config_or_systemd_says_and_nowhere_else(tmp_path):
    log = parse_config(INLINE).config.flight_log
    assert log.root({}) is None                                          # no dir, not under systemd: no log
    assert log.root({"STATE_DIRECTORY": "/var/lib/ddsmc"}) == Path("/var/lib/ddsmc")
    assert log.root({"DDSMC_LOG_DIR": "/tmp/x"}) is None                  # no side channel
    spec = parse_config({**INLINE, "flight_log": {"dir": str(tmp_path)}}).config.flight_log
    assert spec.root({"STATE_DIRECTORY": "/var/lib/ddsmc"}) == tmp_path  # the config wins
    off = parse_config({**INLINE, "flight_log": {"dir": str(tmp_path), "enabled": False}}).config.flight_log
    assert off.root({}) is None
