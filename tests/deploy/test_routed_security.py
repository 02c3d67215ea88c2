"""Authenticity through routers (agent/io/zenoh_routing.py, docs/decisions/0142): real Zenoh routers and
clients over loopback mutual TLS, built by the product's own config builders.

    drone-1, drone-2, leader --client--> router h1 <==TLS==> router h2 <--client-- drone-3

A compromised node runs without an ACL of its own; every check is a router's or a client's ingress.
The control case (a router without its ACL lets the same forgery through) shows the test can fail.
"""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import pytest
import zenoh

from agent.commands.certs import write_swarm_certificates
from agent.config import ZenohSpec
from agent.io import zenoh_security as zs
from agent.io.zenoh_bus import NodeIdentity, zenoh_config
from agent.io.zenoh_routing import HostSpec, RouterConfig, router_settings

SWARM = "rt"
DRONES = (1, 2, 3)
HOSTS = {"h1": HostSpec(drones=[1, 2], commanders=["leader", "ground"]), "h2": HostSpec(drones=[3])}
ROUTE_S = 1.5
DELIVERY_S = 0.6


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("routed-certs")
    write_swarm_certificates(d, SWARM, DRONES, routers=["h1", "h2"],
                             hosts={"router-h1": ["127.0.0.1"], "router-h2": ["127.0.0.1"]})
    return d


class Routed:
    def __init__(self, certs: Path, stack: ExitStack) -> None:
        self.certs, self.stack = certs, stack
        self.ports = {"h1": _port(), "h2": _port()}

    def _open(self, cfg: zenoh.Config) -> zenoh.Session:
        s = zenoh.open(cfg)
        self.stack.callback(s.close)
        return s

    def router(self, host: str, *, acl: bool = True, connect: tuple[str, ...] = ()) -> zenoh.Session:
        cfg = RouterConfig(swarm=SWARM, host=host, listen=[f"tls/127.0.0.1:{self.ports[host]}"],
                           connect=[f"tls/127.0.0.1:{self.ports[h]}" for h in connect], tls_dir=str(self.certs),
                           hosts=HOSTS)
        settings = router_settings(cfg)
        if not acl:
            settings.pop("access_control")
        return self._open(zenoh.Config.from_json5(json.dumps(settings)))

    def client(self, cn: str, host: str) -> zenoh.Session:
        """A node as the agent opens it (zenoh_bus.zenoh_config): a client of `host`'s router."""
        spec = ZenohSpec(mode="client", connect=[f"tls/127.0.0.1:{self.ports[host]}"], router=host,
                         tls_dir=str(self.certs))
        return self._open(zenoh_config(spec, NodeIdentity(SWARM, cn, DRONES)))

    def attacker(self, cn: str, host: str, mode: str = "client") -> zenoh.Session:
        """`cn`'s certificate and key, no ACL of its own (a compromised node)."""
        cfg = zs.node_config(swarm=SWARM, drone_ids=DRONES, ca_certificate=self.certs / "ca.pem",
                             certificate=self.certs / f"{cn}.pem", private_key=self.certs / f"{cn}-key.pem",
                             connect=[f"tls/127.0.0.1:{self.ports[host]}"], mode=mode, acl=False)
        return self._open(zenoh.Config.from_json5(json.dumps(cfg)))

    def collect(self, session: zenoh.Session) -> list[bytes]:
        got: list[bytes] = []
        sub = session.declare_subscriber(f"{SWARM}/**", lambda s: got.append(s.payload.to_bytes()))
        self.stack.callback(sub.undeclare)
        return got


@pytest.fixture
def routed(certs) -> Iterator[Routed]:
    with ExitStack() as stack:
        yield Routed(certs, stack)


def _put(puts: list[tuple[zenoh.Session, str, str]]) -> None:
    for _ in range(3):
        for session, key, tag in puts:
            session.put(f"{SWARM}/{key}", tag.encode())
        time.sleep(0.05)
    time.sleep(DELIVERY_S)


@pytest.mark.timeout(60)
def test_drone_i_cannot_publish_drone_js_state_nor_a_command_through_a_router(routed: Routed):
    routed.router("h1")
    routed.router("h2", connect=("h1",))
    remote = routed.collect(routed.client("drone-3", "h2"))     # across the router link
    local = routed.collect(routed.client("drone-1", "h1"))      # on the forger's own router
    d2 = routed.attacker("drone-2", "h1")
    leader = routed.client("leader", "h1")
    time.sleep(ROUTE_S)
    _put([
        (d2, "drone/2/state", "ok: drone-2 own state"),
        (d2, "drone/1/state", "bad: drone-2 as drone-1 (same host)"),
        (d2, "drone/3/state", "bad: drone-2 as drone-3 (other host)"),
        (d2, "command", "bad: drone-2 commands"),
        (d2, "leader/state", "bad: drone-2 as the leader"),
        (d2, "operator/formation", "bad: drone-2 asks for a formation"),
        (leader, "command", "ok: leader command"),
    ])
    assert set(remote) == {b"ok: drone-2 own state", b"ok: leader command"}
    assert set(local) == {b"ok: drone-2 own state", b"ok: leader command"}


@pytest.mark.timeout(60)
def test_a_compromised_host_forges_only_its_own_drones(routed: Routed):
    """Host h2 taken over: its 'router' (router-h2's key, no ACL) puts whatever it likes into h1. Router h1
    takes from it only what h2's drones may put; drone 1's state and commands never reach drone-1."""
    routed.router("h1")
    local = routed.collect(routed.client("drone-1", "h1"))
    rogue = routed.attacker("router-h2", "h1", mode="router")
    time.sleep(ROUTE_S)
    _put([
        (rogue, "drone/3/state", "accepted: h2 vouches for its own drone 3"),
        (rogue, "drone/1/state", "bad: h2 as drone-1"),
        (rogue, "command", "bad: h2 commands"),
        (rogue, "leader/state", "bad: h2 as the leader"),
    ])
    assert set(local) == {b"accepted: h2 vouches for its own drone 3"}


@pytest.mark.timeout(60)
def test_control_a_router_without_its_acl_lets_the_forgery_through(routed: Routed):
    routed.router("h1", acl=False)
    routed.router("h2", connect=("h1",))
    remote = routed.collect(routed.client("drone-3", "h2"))
    d2 = routed.attacker("drone-2", "h1")
    time.sleep(ROUTE_S)
    _put([(d2, "drone/1/state", "forged: drone-2 as drone-1")])
    # Router h2 takes drone 1's state from router-h1 (h1 vouches for drone 1): the forgery arrives.
    assert b"forged: drone-2 as drone-1" in remote
