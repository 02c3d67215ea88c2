"""The routed swarm's pieces without a flight: relay schedule, host namespaces, router configs and ACLs."""

from __future__ import annotations

import itertools
import os
import random
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from agent.io.zenoh_routing import HostSpec, RouterConfig, router_access_control, router_settings
from sitl import netns
from sitl.relay import Impairment, Schedule
from sitl.routed import host_blocks


def test_relay_delays_within_jitter_keeps_order_and_loses_at_its_rate() -> None:
    imp = Impairment(0.020, 0.005, 0.01)
    sched = Schedule(imp, random.Random(3))
    now, dues, at = 0.0, [], []
    for _ in range(20000):
        now += 0.02                                          # one chunk per 50 Hz tick
        at.append(sched.due(now))
        dues.append(at[-1] - now)
    assert all(b >= a for a, b in itertools.pairwise(at))       # a chunk never overtakes the one before
    assert min(dues) >= 0.015 - 1e-9
    assert 0.008 < sched.lost / 20000 < 0.012
    clean = [d for d in dues if d <= 0.025 + 1e-9]
    assert len(clean) > 0.97 * len(dues)                      # the rest: a recovery or held behind one
    assert max(dues) <= 0.025 + imp.recovery + 1e-9


def test_a_lossless_relay_adds_only_its_delay() -> None:
    sched = Schedule(Impairment(0.010, 0.0, 0.0), random.Random(0))
    assert {round(sched.due(t) - t, 9) for t in (0.0, 1.0, 2.0)} == {0.01}


def test_host_blocks_keep_consecutive_ids_together() -> None:
    assert host_blocks((1, 2, 3, 4, 5, 6, 7, 8, 9), 3) == {i: 1 + (i - 1) // 3 for i in range(1, 10)}
    assert sorted(set(host_blocks((1, 2, 3, 4, 5), 3).values())) == [1, 2, 3]


HOSTS = {"a": HostSpec(drones=[1, 2], commanders=["leader", "ground"]), "b": HostSpec(drones=[3])}


def test_router_acl_vouches_per_hop() -> None:
    acl = router_access_control("sw", HOSTS, "b")
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["drone-3-put-state"]["key_exprs"] == ["sw/drone/3/state", "sw/drone/3/proximity", "sw/drone/3/diag"]
    assert set(rules["router-a-put"]["key_exprs"]) == {
        "sw/drone/1/state", "sw/drone/1/proximity", "sw/drone/1/diag", "sw/drone/2/state", "sw/drone/2/proximity",
        "sw/drone/2/diag", "sw/command",
        "sw/leader/state", "sw/flight", "sw/operator/formation"}
    assert "commander-put" not in rules                       # no leader or ground station on host b
    assert {s["cert_common_names"][0] for s in acl["subjects"]} == {"drone-3", "router-a"}


def test_router_config_refuses_what_cannot_be_sound(tmp_path) -> None:
    with pytest.raises(ValueError, match="drone 1 on both"):
        RouterConfig(swarm="sw", host="a", listen=["tls/0.0.0.0:7447"],
                     hosts={"a": HostSpec(drones=[1]), "b": HostSpec(drones=[1])})
    with pytest.raises(ValueError, match="not a tls/ endpoint"):
        RouterConfig(swarm="sw", host="a", listen=["tls/0.0.0.0:7447"], connect=["tcp/10.0.0.2:7447"], hosts=HOSTS)
    with pytest.raises(ValueError, match="own host 'c'"):
        RouterConfig(swarm="sw", host="c", listen=["tls/0.0.0.0:7447"], hosts=HOSTS)
    plain = router_settings(RouterConfig(swarm="sw", host="a", listen=["tcp/0.0.0.0:7447"]))
    assert plain["mode"] == "router" and "access_control" not in plain
    tls = router_settings(RouterConfig(swarm="sw", host="a", listen=["tls/0.0.0.0:7447"], hosts=HOSTS,
                                       tls_dir=str(tmp_path)))
    assert tls["transport"]["link"]["tls"]["listen_certificate"] == str(tmp_path / "router-a.pem")
    assert tls["access_control"]["default_permission"] == "deny"


@pytest.mark.skipif(netns.unavailable() is not None, reason=f"network namespaces: {netns.unavailable()}")
def test_hosts_reach_the_root_side_but_not_each_other() -> None:
    with netns.HostNetwork(2) as net:
        server = socket.socket()
        server.bind((net.root_address(1), 0))
        server.listen()
        port = server.getsockname()[1]
        with net.inside(1):
            c1 = socket.create_connection((net.root_address(1), port), timeout=2)
        c1.close()
        with net.inside(2):
            other = socket.socket()
            other.settimeout(2)
            with pytest.raises(OSError):
                other.connect((net.address(1), port))          # no route from host 2 to host 1
            other.close()
        server.close()
        tag = net.tag
    assert netns.leftover(tag) == []


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.timeout(30)
def test_router_under_a_fake_systemd_says_ready_pings_and_stops(tmp_path: Path) -> None:
    """`ddsmc router` as deploy/systemd/ddsmc-router.service runs it: READY=1 once listening, WATCHDOG=1
    from its wait loop, STOPPING=1 and exit 0 on SIGTERM; an invalid config exits 2 (no restart loop)."""
    cfg = tmp_path / "router.yaml"
    cfg.write_text(f"swarm: sw\nhost: a\nlisten: [tcp/127.0.0.1:{_free_port()}]\n")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(tmp_path / "notify"))
    sock.settimeout(10)
    env = {**os.environ, "NOTIFY_SOCKET": str(tmp_path / "notify"), "WATCHDOG_USEC": "1000000"}
    p = subprocess.Popen([sys.executable, "-m", "agent.cli", "router", "--config", str(cfg)], env=env,
                         stderr=subprocess.DEVNULL)
    try:
        got = [sock.recv(4096).decode().strip() for _ in range(3)]
        assert got[0].startswith("READY=1") and "router a of swarm sw" in got[0]
        assert got[1:] == ["WATCHDOG=1", "WATCHDOG=1"]
        p.send_signal(signal.SIGTERM)
        while (msg := sock.recv(4096).decode().strip()) == "WATCHDOG=1":
            pass
        assert msg == "STOPPING=1" and p.wait(10) == 0
    finally:
        p.kill()
        sock.close()
    cfg.write_text("swarm: sw\nhost: a\nlisten: []\n")
    res = subprocess.run([sys.executable, "-m", "agent.cli", "router", "--config", str(cfg)], capture_output=True,
                         text=True, timeout=20)
    assert res.returncode == 2 and "invalid router config" in res.stderr
