"""`ddsmc logs collect` over mutual TLS with the swarm's ACL: the ground pulls a drone's flight folder.

A drone-1 session serves its folder with the agent's own queryable (agent/io/flight_logs_zenoh.py);
the CLI joins as `ground` from a ground config and writes the files where `ddsmc replay` reads them.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest
import yaml

pytest.importorskip("cryptography")
zenoh = pytest.importorskip("zenoh")

from typer.testing import CliRunner  # noqa: E402

from agent.cli import app  # noqa: E402
from agent.commands import certs as minting  # noqa: E402
from agent.io import zenoh_security as zs  # noqa: E402
from agent.io.flight_logs_zenoh import decode_flight_id, encode_flight_id, serve_logs  # noqa: E402
from agent.io.keys import logs_key  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SWARM = "field"
FLIGHT = "field-20261218T120000Z"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_collect_a_drones_flight_folder_as_ground(tmp_path: Path):
    certs = tmp_path / "certs"
    minting.write_swarm_certificates(certs, SWARM, [1, 2, 3],
                                     hosts={cn: ["127.0.0.1"] for cn in minting.swarm_common_names([1, 2, 3])})
    root = tmp_path / "drone1-state" / "flights"
    src = root / FLIGHT / "drone-1"
    src.mkdir(parents=True)
    (src / "replay-00000.jsonl").write_text('{"k":"header"}\n' * 1000)
    (src / "flight-00000.rrd").write_bytes(bytes(range(256)) * 400)
    (src / "notes.txt").write_text("not a log file: never served")
    (root / "other-flight" / "drone-1").mkdir(parents=True)
    (root / "other-flight" / "drone-1" / "replay-00000.jsonl").write_text("{}\n")
    port = _free_port()
    cfg = zs.node_config(swarm=SWARM, drone_ids=[1, 2, 3], ca_certificate=certs / "ca.pem",
                         certificate=certs / "drone-1.pem", private_key=certs / "drone-1-key.pem",
                         listen=[f"tls/127.0.0.1:{port}"])
    (tmp_path / "swarm.yaml").write_text((REPO / "configs/field/swarm.yaml").read_text())
    g = yaml.safe_load((REPO / "configs/field/ground.yaml").read_text())
    g["zenoh"].update(connect=[f"tls/127.0.0.1:{port}"], tls_dir=str(certs))
    (tmp_path / "ground.yaml").write_text(yaml.safe_dump(g))
    out = tmp_path / "collected"
    with zenoh.open(zenoh.Config.from_json5(json.dumps(cfg))) as drone:
        q = serve_logs(drone, SWARM, 1, root)
        asked: list[str] = []  # every query that reaches drone 1 (a second queryable on the same key)
        counter = drone.declare_queryable(logs_key(SWARM, 1), lambda query: asked.append(str(query.key_expr)))
        try:
            res = CliRunner().invoke(app, ["logs", "collect", "--config", str(tmp_path / "ground.yaml"),
                                           "--flight", FLIGHT, "--out", str(out), "--timeout", "5", "--expect", "1"])
            # By default every drone of the formation must answer: drones 2 and 3 are not there.
            asked.clear()
            bad = CliRunner().invoke(app, ["logs", "collect", "--config", str(tmp_path / "ground.yaml"),
                                           "--flight", FLIGHT, "--out", str(tmp_path / "x"), "--timeout", "3"])
        finally:
            counter.undeclare()
            q.undeclare()
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (out / "drone-1").iterdir()) == ["flight-00000.rrd", "replay-00000.jsonl"]
    for name in ("flight-00000.rrd", "replay-00000.jsonl"):
        assert (out / "drone-1" / name).read_bytes() == (src / name).read_bytes()
    assert bad.exit_code == 1 and "expected 3" in bad.output  # drones 2 and 3 did not answer
    # Drone 1 answered the first round; the rounds after it ask for drones 2 and 3 only, at most every
    # QUERY_ROUND_S. Before, the query was repeated at once and drone 1 re-sent its files ~100 times a second.
    assert len(asked) == 1, asked


def test_flight_id_wire_refuses_paths():
    assert decode_flight_id(encode_flight_id(FLIGHT)) == FLIGHT
    for bad in ("../etc", "a/b", "..", "", "x y"):
        assert decode_flight_id(encode_flight_id(bad)) is None
    assert decode_flight_id(b"not json") is None and decode_flight_id(b"[1]") is None


def test_agent_adopts_the_leaders_flight_id_only_on_the_ground(tmp_path: Path):
    from agent.app import Agent
    from agent.config import load_config

    plan = load_config(REPO / "configs/field/drone-1.yaml")
    a = Agent(plan, environ={"STATE_DIRECTORY": str(tmp_path)})
    pinned = Agent(plan, flight_id="given", environ={"STATE_DIRECTORY": str(tmp_path)})
    assert a.log_root is not None
    opened: list[str] = []
    a._open_flight_log = lambda: opened.append(a.flight_id)  # type: ignore[method-assign]
    a._on_flight_id(FLIGHT)
    assert a.flight_id == FLIGHT and opened == [FLIGHT]
    a._on_flight_id(FLIGHT)  # repeated every second: nothing to do
    assert opened == [FLIGHT]
    pinned._on_flight_id(FLIGHT)
    assert pinned.flight_id == "given"
