"""`ddsmc config check` and `ddsmc certs` through the real CLI, plus the pure separation geometry."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from agent.cli import app
from agent.commands.certs import parse_hosts, parse_ids
from agent.preflight import classify, min_distance_on_segment

REPO = Path(__file__).resolve().parents[2]
FIELD = REPO / "configs" / "field"
runner = CliRunner()


def _check(*paths: Path | str, extra: tuple[str, ...] = ()):
    return runner.invoke(app, ["config", "check", *map(str, paths), *extra])


def _scenario(**over) -> dict:
    base = {"name": "t", "duration_s": 10,
            "drones": [{"id": 1, "offset_m": [0, 0, 0], "sees_leader": True},
                       {"id": 2, "offset_m": [-2, -2, 0], "neighbours": [1]},
                       {"id": 3, "offset_m": [2, -2, 0], "neighbours": [1]}]}
    base.update(over)
    return base


def _write(tmp_path: Path, name: str, data) -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_field_example_is_valid():
    res = _check(*sorted(FIELD.glob("*.yaml")))
    assert res.exit_code == 0, res.output
    assert res.output.count("ok ") == 5  # 3 drones, the swarm file, the ground node


def test_experiment_scenarios_are_valid():
    res = _check(*sorted((REPO / "configs" / "experiments").glob("*.yaml")))
    assert res.exit_code == 0, res.output


def test_duplicate_ids_are_a_field_error(tmp_path):
    d = _scenario()
    d["drones"][2]["id"] = 2
    res = _check(_write(tmp_path, "s.yaml", d))
    assert res.exit_code == 1
    assert "s.yaml: drones: duplicate drone ids [2]" in res.output


def test_graph_without_spanning_tree_is_refused(tmp_path):
    d = _scenario()
    d["drones"][0]["sees_leader"] = False
    res = _check(_write(tmp_path, "s.yaml", d))
    assert res.exit_code == 1
    assert "leader" in res.output.lower()


def test_offsets_closer_than_min_separation(tmp_path):
    d = _scenario(limits={"min_separation_m": 3.0})
    res = _check(_write(tmp_path, "s.yaml", d))
    assert res.exit_code == 1
    # 1-2 and 1-3 are 2.83 m apart, 2-3 are 4 m apart.
    assert "offset_m: drones 1 and 2 are 2.83 m apart" in res.output
    assert "offset_m: drones 1 and 3 are 2.83 m apart" in res.output
    assert "drones 2 and 3" not in res.output


def test_default_min_separation_applies(tmp_path):
    d = _scenario()
    d["drones"][1]["offset_m"] = [0.2, 0.2, 0.0]
    res = _check(_write(tmp_path, "s.yaml", d))
    assert res.exit_code == 1 and "(limits.min_separation_m = 0.5 m)" in res.output


def test_formation_change_that_swaps_drones_passes_too_close(tmp_path):
    # Drones 2 and 3 swap sides: both end formations are fine, but they meet half-way.
    d = _scenario(formation_changes=[{"t_s": 5, "offsets": {2: [2, -2, 0], 3: [-2, -2, 0]}}])
    res = _check(_write(tmp_path, "s.yaml", d))
    assert res.exit_code == 1
    assert "formation_changes.0: drones 2 and 3 pass 0.00 m apart while changing formation" in res.output


def test_contraction_below_limit(tmp_path):
    d = _scenario(formation_changes=[{"t_s": 5, "scale": 0.1}])
    res = _check(_write(tmp_path, "s.yaml", d))
    assert res.exit_code == 1 and "formation_changes.0: drones 1 and 2 are 0.28 m apart" in res.output


def test_sitl_starts_in_collision(tmp_path):
    d = _scenario()
    d["drones"][0]["start_m"] = [1, 1, 0]
    d["drones"][1]["start_m"] = [1, 1.1, 0]
    res = _check(_write(tmp_path, "s.yaml", d))
    assert res.exit_code == 1 and "start_m: drones 1 and 2" in res.output


def _field_copy(tmp_path: Path) -> Path:
    dest = tmp_path / "field"
    shutil.copytree(FIELD, dest)
    return dest


def _edit(path: Path, fn) -> None:
    data = yaml.safe_load(path.read_text())
    fn(data)
    path.write_text(yaml.safe_dump(data))


def test_drone_config_bad_endpoint_names_field(tmp_path):
    f = _field_copy(tmp_path)
    _edit(f / "drone-2.yaml", lambda d: d["zenoh"]["connect"].__setitem__(0, "tls/10.42.0.1"))
    res = _check(f / "drone-2.yaml")
    assert res.exit_code == 1
    assert "drone-2.yaml: zenoh.connect.0: bad endpoint 'tls/10.42.0.1'" in res.output


def test_drone_config_pydantic_error_names_field(tmp_path):
    f = _field_copy(tmp_path)
    _edit(f / "drone-1.yaml", lambda d: d.__setitem__("rate_hz", -1))
    res = _check(f / "drone-1.yaml")
    assert res.exit_code == 1 and "drone-1.yaml: rate_hz:" in res.output


def test_same_drone_id_twice_in_a_swarm(tmp_path):
    f = _field_copy(tmp_path)
    _edit(f / "drone-3.yaml", lambda d: d.__setitem__("drone_id", 2))
    res = _check(f / "drone-1.yaml", f / "drone-2.yaml", f / "drone-3.yaml")
    assert res.exit_code == 1
    assert "swarm: drone_id: drone 2 is configured twice" in res.output
    assert "no config given for drones [3]" in res.output


def test_mixed_tls_and_swarm_names(tmp_path):
    f = _field_copy(tmp_path)

    def plain(d):
        d["zenoh"]["listen"] = ["tcp/0.0.0.0:7447"]
        d["zenoh"]["connect"] = ["tcp/10.42.0.1:7447"]
        d["swarm"] = "other"

    _edit(f / "drone-3.yaml", plain)
    res = _check(f / "drone-1.yaml", f / "drone-2.yaml", f / "drone-3.yaml")
    assert res.exit_code == 1
    assert "TLS on some drones only" in res.output
    assert "drone-3.yaml: swarm: 'other' differs" in res.output


def test_tls_endpoint_mixed_within_one_drone(tmp_path):
    f = _field_copy(tmp_path)
    _edit(f / "drone-1.yaml", lambda d: d["zenoh"]["connect"].append("tcp/10.42.0.9:7447"))
    res = _check(f / "drone-1.yaml")
    assert res.exit_code == 1 and "not a tls/ endpoint" in res.output


def test_different_formations_are_refused(tmp_path):
    f = _field_copy(tmp_path)
    other = yaml.safe_load((f / "swarm.yaml").read_text())
    other["drones"][2]["offset_m"] = [3.0, -2.0, 0.0]
    (f / "swarm-b.yaml").write_text(yaml.safe_dump(other))
    _edit(f / "drone-3.yaml", lambda d: d["formation"].__setitem__("scenario", "swarm-b.yaml"))
    res = _check(f / "drone-1.yaml", f / "drone-2.yaml", f / "drone-3.yaml")
    assert res.exit_code == 1 and "drone-3.yaml: formation: differs" in res.output


def test_tls_dir_files_checked(tmp_path):
    tls = tmp_path / "tls"
    res = runner.invoke(app, ["certs", "--swarm", "field", "--drones", "1-3", "--out", str(tls),
                              "--host", "drone-1=10.42.0.11"])
    assert res.exit_code == 0, res.output
    res = _check(FIELD / "drone-1.yaml", extra=("--tls-dir", str(tls)))
    assert res.exit_code == 1 and "the CA key must not be on a node" in res.output
    (tls / "ca-key.pem").unlink()
    assert _check(FIELD / "drone-1.yaml", extra=("--tls-dir", str(tls))).exit_code == 0
    (tls / "drone-1.pem").unlink()
    res = _check(FIELD / "drone-1.yaml", extra=("--tls-dir", str(tls)))
    assert res.exit_code == 1 and "drone-1.pem: missing" in res.output


def test_unknown_and_unreadable_files(tmp_path):
    res = _check(_write(tmp_path, "x.yaml", {"hello": 1}), tmp_path / "missing.yaml")
    assert res.exit_code == 1
    assert "x.yaml: (top level): neither a drone config" in res.output
    assert "missing.yaml: (file): cannot read" in res.output


def test_certs_command_writes_every_node(tmp_path):
    res = runner.invoke(app, ["certs", "--swarm", "field", "--drones", "1,2,3", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    names = {p.name for p in tmp_path.iterdir()}
    for cn in ("drone-1", "drone-2", "drone-3", "leader", "ground"):
        assert {f"{cn}.pem", f"{cn}-key.pem"} <= names
    assert {"ca.pem", "ca-key.pem", "access_control.json5"} <= names
    bad = runner.invoke(app, ["certs", "--swarm", "field", "--drones", "1", "--out", str(tmp_path),
                              "--host", "drone-9=1.2.3.4"])
    assert bad.exit_code == 2 and "unknown nodes ['drone-9']" in bad.output


def test_parse_helpers():
    assert parse_ids("1,2,3") == [1, 2, 3]
    assert parse_ids("3-5,1") == [1, 3, 4, 5]
    for bad in ("0", "a", "", "2-x"):
        with pytest.raises(ValueError):
            parse_ids(bad)
    assert parse_hosts(["drone-1=10.0.0.1", "drone-1=d1.local"]) == {"drone-1": ["10.0.0.1", "d1.local"]}
    with pytest.raises(ValueError):
        parse_hosts(["drone-1"])
    assert classify({"drone_id": 1}) == "drone"
    assert classify({"name": "x", "drones": []}) == "scenario"
    assert classify([1, 2]) == "unknown"


vec = st.lists(st.floats(-50, 50, allow_nan=False), min_size=3, max_size=3).map(np.array)


@given(vec, vec)
def test_min_distance_on_segment_is_the_minimum(r0, r1):
    got = min_distance_on_segment(r0, r1)
    ws = np.linspace(0.0, 1.0, 201)
    sampled = min(float(np.linalg.norm(r0 + w * (r1 - r0))) for w in ws)
    assert got <= sampled + 1e-9
    assert got <= min(np.linalg.norm(r0), np.linalg.norm(r1)) + 1e-9
    assert got >= sampled - np.linalg.norm(r1 - r0) / 200 - 1e-9
