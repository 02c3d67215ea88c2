"""`ddsmc config check FOLDER`: the swarm-wide mistakes a per-file check cannot see, all reported at once."""

from __future__ import annotations

import shutil
from pathlib import Path

import yaml
from typer.testing import CliRunner

from agent.cli import app
from agent.config import load_config
from agent.io.zenoh_endpoints import endpoint_problem
from agent.partial_config import remove_field
from agent.swarm_check import ground_distance_m, single_points_of_failure

REPO = Path(__file__).resolve().parents[2]
FIELD = REPO / "configs" / "field"


def _field_copy(tmp_path: Path) -> Path:
    d = tmp_path / "field"
    shutil.copytree(FIELD, d)
    return d


def _edit(path: Path, fn) -> None:
    data = yaml.safe_load(path.read_text())
    fn(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def _check(*args: str):
    return CliRunner().invoke(app, ["config", "check", *args])


def test_the_shipped_field_folder_passes_and_names_its_single_point_of_failure():
    res = _check(str(FIELD))
    assert res.exit_code == 0, res.output
    assert "drone 1 is a single point of failure: its loss cuts drones [2, 3]" in res.output
    assert res.output.count("ok    ") == 5


def test_every_swarm_wide_mistake_at_once(tmp_path: Path):
    d = _field_copy(tmp_path)
    _edit(d / "drone-2.yaml", lambda c: c["origin"].update(lat_deg=c["origin"]["lat_deg"] + 0.1))  # ~11 km north
    _edit(d / "drone-3.yaml", lambda c: c.update(safety={**c.get("safety", {}), "min_separation_m": 3.0}))
    res = _check(str(d))
    assert res.exit_code == 1
    out = res.output
    assert "drone-2.yaml: origin: 11119 m from" in out
    # The runtime's guard (drone 3's safety section) against slots 2.33 m apart: main read the scenario's 1.5 m.
    assert "drone-3.yaml: safety.min_separation_m+separation_margin_m" in out and "2.33 m apart" in out
    assert "4 problem(s) in 5 file(s)" in out  # origin + three pairs under the 3.5 m guard limit


def test_swarm_wide_checks_run_past_a_field_pydantic_refuses(tmp_path: Path):
    """A bad field elsewhere in a drone config no longer hides the swarm's mistakes: every one at once."""
    d = _field_copy(tmp_path)
    _edit(d / "drone-2.yaml", lambda c: c["origin"].update(lat_deg=c["origin"]["lat_deg"] + 0.1)  # ~11 km north
          or c["timeouts"].update(neighbour_s=100))                                              # above 10 s
    _edit(d / "drone-3.yaml", lambda c: c.update(rate_hz="fast",
                                                 safety={**c.get("safety", {}), "min_separation_m": 3.0}))
    res = _check(str(d))
    assert res.exit_code == 1
    out = res.output
    assert "drone-2.yaml: timeouts.neighbour_s:" in out and "drone-3.yaml: rate_hz:" in out
    assert "drone-2.yaml: origin: 11119 m from" in out
    assert "drone-3.yaml: safety.min_separation_m+separation_margin_m" in out and "2.33 m apart" in out


def test_a_refused_section_is_not_judged_by_its_defaults(tmp_path: Path):
    """Drone 2's refused MAVLink URL stands in as the default udpin://0.0.0.0:14540: that default is not
    "also drone 1's address" (drone 1 sets the same one); the refusal itself is reported."""
    d = _field_copy(tmp_path)
    for n in (1, 2):
        _edit(d / f"drone-{n}.yaml", lambda c, n=n: c.update(
            mavlink={"url": "udpin://0.0.0.0:14540" if n == 1 else "udpin://0.0.0.0:99999"}))
    res = _check(str(d))
    assert "drone-2.yaml: mavlink.url:" in res.output
    assert "is also" not in res.output


def test_remove_field_takes_the_named_field_or_its_section():
    data = {"a": {"b": 1, "c": 2}, "z": {"listen": ["x", "y"]}, "t": 3}
    assert remove_field(data, "a.b") == "a" and data["a"] == {"c": 2}
    assert remove_field(data, "z.listen.1") == "z" and data["z"] == {}
    assert remove_field(data, "t") == "t" and "t" not in data
    assert remove_field(data, "(top level)") is None
    assert remove_field(data, "a.missing.deep") == "a" and "a" not in data


def test_a_shared_address_on_one_machine(tmp_path: Path):
    d = _field_copy(tmp_path)
    for n in (1, 2):
        _edit(d / f"drone-{n}.yaml", lambda c: c.update(mavlink={"url": "udpin://0.0.0.0:14540"}) or
              c["zenoh"].update(listen=["tcp/127.0.0.1:7447"], connect=[]))
    res = _check(str(d / "drone-1.yaml"), str(d / "drone-2.yaml"), str(d / "drone-3.yaml"), str(d / "swarm.yaml"))
    assert res.exit_code == 1
    assert "drone-2.yaml: zenoh.listen: tcp/127.0.0.1:7447 is also" in res.output
    assert "drone-2.yaml: mavlink.url: udpin://0.0.0.0:14540 is also" in res.output


def test_bad_baud_and_zenohs_own_endpoint_grammar(tmp_path: Path):
    d = _field_copy(tmp_path)
    _edit(d / "drone-1.yaml", lambda c: c["mavlink"].update(url="serial:///dev/ttyTHS1:12"))
    _edit(d / "drone-2.yaml", lambda c: c["zenoh"].update(listen=["tls/0.0.0.0:7447#iface=wlan0"]))
    res = _check(str(d / "drone-1.yaml"), str(d / "drone-2.yaml"))
    assert "drone-1.yaml: mavlink.url: baud 12" in res.output
    assert "drone-2.yaml (drone 2)" in res.output  # Zenoh's interface-bound endpoint is valid
    assert load_config(d / "drone-2.yaml").config.zenoh.listen == ["tls/0.0.0.0:7447#iface=wlan0"]
    assert endpoint_problem("tls/0.0.0.0:7447#iface=wlan0") is None
    assert endpoint_problem("tcp/127.0.0.1:7447?prio=1") is None
    assert "<protocol>/<address>" in (endpoint_problem("nonsense") or "")
    assert "port" in (endpoint_problem("tcp/127.0.0.1:99999") or "")
    assert "protocol" in (endpoint_problem("foo/1.2.3.4:7") or "")


def test_pure_pieces():
    assert abs(ground_distance_m((47.0, 8.0, 0.0), (47.1, 8.0, 0.0)) - 11_120) < 5
    plan = load_config(FIELD / "drone-1.yaml")
    assert single_points_of_failure(plan) == {1: [2, 3]}
