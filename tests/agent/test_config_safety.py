"""Configs that cannot be unsafe: every field finite, ranged and strictly typed, gains checked against
the law's fields, no YAML aliases; `config check` refuses exactly what the agent refuses; the MAVSDK
adapter never sends a non-finite setpoint (issue 17, item 5)."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from agent.app import Agent
from agent.cli import app
from agent.config import ConfigError, load_config, parse_config
from agent.io.mavsdk_link import MavsdkLink
from agent.preflight import check_drone
from agent.records.tick import TickInputs
from agent.runtime.core import AgentCore
from agent.runtime.state_machine import VehicleStatus

runner = CliRunner()
BASE: dict[str, Any] = {
    "swarm": "t1", "drone_id": 2,
    "mavlink": {"url": "udpin://0.0.0.0:14541"},
    "zenoh": {"listen": ["tcp/127.0.0.1:7502"], "connect": ["tcp/127.0.0.1:7501"]},
    "formation": {"drones": [{"id": 1, "offset_m": [0, 0, 0], "sees_leader": True},
                             {"id": 2, "offset_m": [0, 2, 0], "neighbours": [1]}],
                  "controller": {"type": "ddsmc", "gains": {}}},
}
INF, NAN = float("inf"), float("nan")


def _with(path: str, value: Any) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    *head, last = path.split(".")
    node = d
    for k in head:
        node = node.setdefault(k, {})
    node[last] = value
    return d


def _check_cli(tmp_path: Path, data: dict[str, Any] | str) -> tuple[int, str]:
    p = tmp_path / "drone.yaml"
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    res = runner.invoke(app, ["config", "check", str(p)])
    return res.exit_code, res.output


# The unsafe configs of issue 17 item 5, each with the field `config check` must name.
UNSAFE = [
    ("timeouts.own_state_s", INF), ("timeouts.neighbour_s", INF), ("timeouts.hold_before_land_s", INF),
    ("timeouts.loop_stall_s", INF), ("timeouts.leader_s", NAN), ("timeouts.healthy_s", 1e9),
    ("limits.max_speed_mps", 1e6), ("limits.max_vertical_speed_mps", 1e6),
    ("safety.min_separation_m", 1e9), ("safety.land_battery_pct", 0), ("safety.guard_gain_per_s", INF),
    ("rate_hz", True), ("takeoff_altitude_m", True), ("timing.telemetry_rate_hz", False),
    ("safety.geofence.north_m", [-10, INF]),
    ("formation.controller.gains.k1p", NAN), ("formation.controller.gains.k1p", -1e308),
    ("formation.controller.gains.k1p", True), ("formation.controller.gains.k1p", "fast"),
    ("formation.controller.gains.phi_bounds", [2.0, 0.5]), ("formation.controller.gains.phi_bounds", [0, 1]),
    ("formation.controller.gains.learn_gate_m", INF),
    ("formation.controller.gains.no_such_gain", 1.0),
]


@pytest.mark.parametrize(("path", "value"), UNSAFE, ids=[f"{p}={v!r}" for p, v in UNSAFE])
def test_config_check_refuses_unsafe_fields_by_name(tmp_path, path, value):
    code, out = _check_cli(tmp_path, _with(path, value))
    assert code == 1, out
    named = path if not path.startswith("formation.controller.gains.no_such") else "formation.controller.gains"
    if path.startswith("safety.geofence"):
        named = "safety.geofence.north_m"
    assert f": {named}" in out, out
    with pytest.raises(ConfigError):
        parse_config(_with(path, value))


def test_baseline_gains_are_checked_against_the_baseline_law(tmp_path):
    d = _with("formation.controller", {"type": "baseline", "gains": {"kp": INF}})
    code, out = _check_cli(tmp_path, d)
    assert code == 1 and "formation.controller.gains.kp" in out, out
    d = _with("formation.controller", {"type": "baseline", "gains": {"k1p": 1.0}})  # a DDSMC name
    code, out = _check_cli(tmp_path, d)
    assert code == 1 and "unknown baseline gains ['k1p']" in out, out


def test_yaml_alias_bomb_is_refused_at_once(tmp_path):
    lol = ["a: &a [x, x, x, x, x, x, x, x, x]"]
    for k in range(1, 9):
        prev, cur = chr(ord("a") + k - 1), chr(ord("a") + k)
        lol.append(f"{cur}: &{cur} [*{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}]")
    base = yaml.safe_dump({k: v for k, v in BASE.items() if k != "formation"})
    text = base + "formation:\n  drones: [{id: 1, offset_m: [0, 0, 0], sees_leader: true}, " \
                  "{id: 2, offset_m: [0, 2, 0], neighbours: [1]}]\n  controller:\n    gains:\n      k1p: *i\n"
    text = "\n".join(lol) + "\n" + text.replace("swarm:", "swarm:", 1)
    # Top-level keys a..i are unknown to the config anyway; the alias must be refused before that.
    code, out = _check_cli(tmp_path, text)
    assert code == 1 and "YAML alias" in out, out
    p = tmp_path / "drone.yaml"
    with pytest.raises(ConfigError, match="YAML alias"):
        load_config(p)


def test_shipped_configs_still_pass():
    root = Path(__file__).resolve().parents[2] / "configs"
    for n in range(1, 6):
        load_config(root / f"drone-{n}.yaml")


# -- the property: what config check accepts, the agent starts with -------------------------------

FIELDS = [
    "rate_hz", "takeoff_altitude_m", "auto_takeoff", "on_shutdown", "transit_compensation_max_s",
    "timeouts.neighbour_s", "timeouts.own_state_s", "timeouts.leader_s", "timeouts.loop_stall_s",
    "timeouts.hold_before_land_s", "timeouts.recover_s", "limits.max_speed_mps", "limits.max_vertical_speed_mps",
    "safety.min_separation_m", "safety.separation_margin_m", "safety.guard_gain_per_s", "safety.land_battery_pct",
    "safety.geofence.down_m", "timing.telemetry_rate_hz", "timing.phase_lock_lead_s", "flight_log.diag_rate_hz",
    "formation.controller.gains.k1p", "formation.controller.gains.k1q", "formation.controller.gains.eta",
    "formation.controller.gains.phi_bounds", "formation.controller.gains.learn_gate_m",
    "formation.controller.gains.eso_lag_s", "formation.controller.gains.gamma1", "formation.controller.type",
]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6), st.booleans(), st.none(),
    st.sampled_from(["ddsmc", "baseline", "mfac", "land", "hold", "x", ""]),
    st.lists(st.floats(-1e3, 1e3) | st.booleans(), min_size=0, max_size=3),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(FIELDS), VALUES), min_size=1, max_size=4))
def test_whatever_config_check_accepts_the_agent_starts_with(tmp_path_factory, changes):
    d = copy.deepcopy(BASE)
    for path, value in changes:
        d = _with_into(d, path, value)
    report = check_drone(d, "<drawn>", Path("."))
    if not report.ok:
        assert all(f.field and f.message for f in report.findings)
        return
    plan = report.plan
    assert plan is not None
    agent = Agent(plan, environ={})
    core: AgentCore = agent.core
    s = core.s
    for name in ("rate_hz", "neighbour_timeout_s", "own_timeout_s", "leader_timeout_s", "hold_before_land_s",
                 "land_battery_pct"):
        assert math.isfinite(getattr(s, name)), name
    assert math.isfinite(plan.config.timeouts.loop_stall_s) and plan.config.timeouts.loop_stall_s <= 5
    assert 0 < s.limits.max_speed_mps <= 20 and math.isfinite(s.guard.gain)
    # It ticks: a hovering drone with a fresh own state gets no non-finite anything.
    core.on_position(np.array([0.0, 2.0, -10.0]), 0.0)
    core.on_velocity(np.zeros(3), 0.0)
    rec = core.tick(TickInputs(0.01, 0.0, VehicleStatus(True, True, False, False), 0.0, 80.0))
    assert rec.setpoint is None or all(math.isfinite(v) for v in rec.setpoint)


def _with_into(d: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    d = copy.deepcopy(d)
    *head, last = path.split(".")
    node = d
    for k in head:
        nxt = node.get(k)
        if not isinstance(nxt, dict):
            nxt = node[k] = {}
        node = nxt
    node[last] = value
    return d


# -- the last line: the MAVSDK adapter ------------------------------------------------------------

class _Plugin:
    def __init__(self) -> None:
        self.sent: list[tuple[float, float, float]] = []

    def set_velocity_ned(self, v: Any) -> None:
        self.sent.append((v.north_m_s, v.east_m_s, v.down_m_s))


class _Offboard:
    def __init__(self) -> None:
        self._plugin = _Plugin()


@pytest.mark.parametrize("bad", [(NAN, 0.0, 0.0), (0.0, INF, 0.0), (0.0, 0.0, -INF)])
def test_mavsdk_adapter_never_sends_a_non_finite_setpoint(bad, caplog):
    link = MavsdkLink("udpin://0.0.0.0:14999", (47.0, 8.0, 400.0))
    off = _Offboard()
    link.offboard = off  # type: ignore[assignment]
    link.set_velocity_now(np.array([1.0, 2.0, 0.5]))
    with caplog.at_level("ERROR"):
        link.set_velocity_now(np.array(bad))
    assert off._plugin.sent == [(1.0, 2.0, 0.5), (0.0, 0.0, 0.0)]
    assert link.nonfinite_setpoints == 1 and "non-finite setpoint" in caplog.text


def test_a_field_config_needs_a_geofence(tmp_path):
    d = _with("mavlink.url", "serial:///dev/ttyTHS1:921600")
    code, out = _check_cli(tmp_path, d)
    assert code == 1 and "safety.geofence: a field config" in out, out
    d = _with("safety.geofence", {"north_m": [-50, 50], "east_m": [-50, 50], "down_m": [-30, -2]})
    d["mavlink"]["url"] = "serial:///dev/ttyTHS1:921600"
    code, out = _check_cli(tmp_path, d)
    assert code == 0, out


def test_a_config_reaching_off_this_host_is_a_field_config(tmp_path):
    d = _with("zenoh.connect", ["tls/10.42.0.1:7447"])
    code, out = _check_cli(tmp_path, d)
    assert code == 1 and "safety.geofence: a field config" in out, out
