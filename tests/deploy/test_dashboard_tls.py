"""The dashboard joins a TLS-only swarm as `ground` (from the ground node's config) and shows its drones.

A drone-1 session (mutual TLS, the swarm's ACL) publishes drone 1's state; `ddsmc dashboard --config
ground.yaml --save` must receive it. Without the `ground` identity (what main did) no link opens at all.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("cryptography")
pytest.importorskip("rerun")
zenoh = pytest.importorskip("zenoh")

from typer.testing import CliRunner  # noqa: E402

from agent.cli import app  # noqa: E402
from agent.commands import certs as minting  # noqa: E402
from agent.io import zenoh_security as zs  # noqa: E402
from agent.io.keys import state_key  # noqa: E402
from agent.io.messages import Phase, StateMsg, encode  # noqa: E402
from agent.observability.rrd import read_rrd  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SWARM = "field"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _drone1_publishing(certs: Path, port: int, stop: threading.Event, sent: list[int]) -> None:
    cfg = zs.node_config(swarm=SWARM, drone_ids=[1, 2, 3], ca_certificate=certs / "ca.pem",
                         certificate=certs / "drone-1.pem", private_key=certs / "drone-1-key.pem",
                         listen=[f"tls/127.0.0.1:{port}"])
    with zenoh.open(zenoh.Config.from_json5(json.dumps(cfg))) as s:
        pub = s.declare_publisher(state_key(SWARM, 1))
        seq = 0
        while not stop.is_set():
            seq += 1
            pub.put(encode(StateMsg(1, seq, time.time(), (1.0, 2.0, -5.0), (0.0, 0.0, 0.0), Phase.FORMATION, 1,
                                    True, False)))
            sent[0] = seq
            time.sleep(0.02)


def _ground_yaml(tmp: Path, certs: Path, port: int) -> Path:
    (tmp / "swarm.yaml").write_text((REPO / "configs/field/swarm.yaml").read_text())
    g = yaml.safe_load((REPO / "configs/field/ground.yaml").read_text())
    g["zenoh"]["connect"] = [f"tls/127.0.0.1:{port}"]
    g["zenoh"]["listen"] = []  # the drone publisher is up first here: dialling it is enough
    g["zenoh"]["tls_dir"] = str(certs)
    g["dashboard"]["bind"] = "127.0.0.1"
    p = tmp / "ground.yaml"
    p.write_text(yaml.safe_dump(g))
    return p


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("certs")
    minting.write_swarm_certificates(d, SWARM, [1, 2, 3],
                                     hosts={cn: ["127.0.0.1"] for cn in minting.swarm_common_names([1, 2, 3])})
    return d


@pytest.mark.parametrize("identity", [True, False])
def test_dashboard_joins_a_tls_swarm_as_ground(tmp_path: Path, certs: Path, identity: bool):
    port = _free_port()
    ground = _ground_yaml(tmp_path, certs, port)
    stop, sent = threading.Event(), [0]
    th = threading.Thread(target=_drone1_publishing, args=(certs, port, stop, sent))
    th.start()
    out = tmp_path / "live.rrd"
    try:
        if identity:
            args = ["dashboard", "--config", str(ground)]
        else:  # main's way: the swarm name and endpoint only, no identity or formation
            args = ["dashboard", "--swarm", SWARM, "--connect", f"tls/127.0.0.1:{port}"]
        res = CliRunner().invoke(app, [*args, "--save", str(out), "--duration", "3", "--flight-id", "g",
                                       "--web-port", str(_free_port()), "--grpc-port", str(_free_port())])
    finally:
        stop.set()
        th.join(10)
    if not identity:
        assert res.exit_code == 2 and "drone ids" in res.output
        return
    assert res.exit_code == 0, res.output
    received = int(res.output.strip().splitlines()[-1].split()[0])
    assert received >= 50 and sent[0] >= received
    assert "/series/velocity/1" in read_rrd(out)


def test_ground_config_check_and_refusals(tmp_path: Path, certs: Path):
    ground = _ground_yaml(tmp_path, certs, 7447)
    res = CliRunner().invoke(app, ["config", "check", str(ground), "--tls-dir", str(certs)])
    # The certs folder holds the CA key: the check says it must not be on a node.
    assert res.exit_code == 1 and "ca-key.pem" in res.output
    res = CliRunner().invoke(app, ["config", "check", str(REPO / "configs/field/ground.yaml")])
    assert res.exit_code == 0 and "ground node" in res.output
    bad = tmp_path / "bad.yaml"
    bad.write_text("swarm: field\ndashboard: {bind: tablet.local, web_port: 0}\n"
                   "zenoh: {connect: [tls/10.0.0.1:7447]}\n")
    res = CliRunner().invoke(app, ["config", "check", str(bad)])
    assert res.exit_code == 1
    for what in ("dashboard.web_port", "scenario"):
        assert what in res.output
    res = CliRunner().invoke(app, ["dashboard", "--config", str(bad)])
    assert res.exit_code == 2 and "dashboard.web_port" in res.output


def test_bind_and_advertised_url():
    from agent.observability.dashboard import DashboardOptions, grpc_url, web_url

    o = DashboardOptions(swarm="s", flight_id="f", web=True, bind="10.42.0.1", web_port=9090, grpc_port=9876)
    assert grpc_url(o) == "rerun+http://10.42.0.1:9876/proxy"
    assert web_url(o).startswith("http://10.42.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F10.42.0.1%3A9876")
    o = DashboardOptions(swarm="s", flight_id="f", bind="0.0.0.0", advertise="ground.local")
    assert grpc_url(o) == "rerun+http://ground.local:9876/proxy"


def test_a_bind_address_not_on_this_machine_is_refused_with_its_name():
    from agent.observability.dashboard import check_can_listen

    with pytest.raises(ValueError, match=r"cannot listen on 192\.0\.2\.1:9876"):
        check_can_listen("192.0.2.1", 9876)  # TEST-NET-1: never a local address
    check_can_listen("127.0.0.1", _free_port())
