"""Real Zenoh sessions over loopback TLS with the swarm ACL: forged and unauthorised puts never arrive.

The senders under test run *without* an ACL of their own (as a compromised node would): every check
below is the receiving node's ingress/egress enforcement, which is what protects a real swarm.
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

from agent.commands import certs as minting
from agent.io import zenoh_security as zs

pytest.importorskip("cryptography")

SWARM = "sw"
DRONES = [1, 2, 3]
ROUTE_S = 1.0  # facts: puts in the first ~0.5 s after open() may be lost while routes come up
DELIVERY_S = 0.5


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("certs")
    loopback = {cn: ["127.0.0.1"] for cn in minting.swarm_common_names(DRONES)}
    minting.write_swarm_certificates(d, SWARM, DRONES, hosts=loopback)
    ca = minting.IssuedCert("ca", (d / "ca.pem").read_bytes(), (d / "ca-key.pem").read_bytes())
    # Signed by the swarm CA but with a CN the ACL does not know.
    stranger = minting.issue_node_cert(ca, "intruder", hosts=["127.0.0.1"])
    (d / "intruder.pem").write_bytes(stranger.cert_pem)
    (d / "intruder-key.pem").write_bytes(stranger.key_pem)
    # A well-named certificate from a CA the swarm does not trust.
    rogue_dir = d / "rogue"
    rogue_dir.mkdir()
    rogue_ca = minting.make_ca(SWARM)
    rogue = minting.issue_node_cert(rogue_ca, "drone-1", hosts=["127.0.0.1"])
    (rogue_dir / "drone-1.pem").write_bytes(rogue.cert_pem)
    (rogue_dir / "drone-1-key.pem").write_bytes(rogue.key_pem)
    (rogue_dir / "ca.pem").write_bytes(rogue_ca.cert_pem)
    return d


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Net:
    """Opens sessions for named identities and closes all of them (an open session hangs the exit)."""

    def __init__(self, certs: Path, stack: ExitStack) -> None:
        self.certs, self.stack = certs, stack

    def open(self, cn: str, *, listen: list[str] | None = None, connect: list[str] | None = None,
             acl: bool = False, cert_dir: Path | None = None) -> zenoh.Session:
        d = cert_dir or self.certs
        cfg = zs.node_config(swarm=SWARM, drone_ids=DRONES, ca_certificate=d / "ca.pem",
                             certificate=d / f"{cn}.pem", private_key=d / f"{cn}-key.pem",
                             listen=listen or [], connect=connect or [], acl=acl)
        session = zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
        self.stack.callback(session.close)
        return session

    def hub(self, listener: str, senders: list[str], key: str = f"{SWARM}/**"
            ) -> tuple[list[tuple[str, bytes]], list[zenoh.Session]]:
        """`listener` listens with the swarm ACL and collects `key`; each of `senders` dials it (no ACL)."""
        ep = f"tls/127.0.0.1:{_free_port()}"
        got = self.collect(self.open(listener, listen=[ep], acl=True), key)
        sessions = [self.open(cn, connect=[ep]) for cn in senders]
        time.sleep(ROUTE_S)
        return got, sessions

    def collect(self, session: zenoh.Session, key: str = f"{SWARM}/**") -> list[tuple[str, bytes]]:
        got: list[tuple[str, bytes]] = []
        sub = session.declare_subscriber(key, lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
        self.stack.callback(sub.undeclare)
        return got


@pytest.fixture
def net(certs) -> Iterator[Net]:
    with ExitStack() as stack:
        yield Net(certs, stack)


def _payloads(got: list[tuple[str, bytes]]) -> set[bytes]:
    return {p for _, p in got}


def _put_all(puts: list[tuple[zenoh.Session, str, str]]) -> None:
    for session, key, tag in puts:
        session.put(key, tag.encode())
    time.sleep(DELIVERY_S)


@pytest.mark.timeout(30)
def test_ground_accepts_only_authorised_puts(net: Net):
    got, (d1, intruder, leader) = net.hub("ground", ["drone-1", "intruder", "leader"])
    _put_all([
        (d1, "sw/drone/1/state", "ok: drone-1 own state"),
        (d1, "sw/drone/1/diag", "ok: drone-1 own diagnostics"),
        (d1, "sw/drone/1/proximity", "ok: drone-1 own proximity state"),
        (d1, "sw/drone/2/proximity", "bad: drone-1 forges drone-2 proximity state"),
        (d1, "sw/drone/2/diag", "bad: drone-1 forges drone-2 diagnostics"),
        (d1, "sw/drone/2/state", "bad: drone-1 forges drone-2"),
        (d1, "sw/command", "bad: drone-1 commands"),
        (d1, "sw/leader/state", "bad: drone-1 poses as leader"),
        (intruder, "sw/drone/1/state", "bad: unknown CN"),
        (intruder, "sw/command", "bad: unknown CN commands"),
        (leader, "sw/command", "ok: leader command"),
        (leader, "sw/leader/state", "ok: leader state"),
        (leader, "sw/drone/3/state", "bad: leader forges a drone"),
    ])
    assert _payloads(got) == {b"ok: drone-1 own state", b"ok: drone-1 own diagnostics",
                              b"ok: drone-1 own proximity state", b"ok: leader command", b"ok: leader state"}


@pytest.mark.timeout(30)
def test_only_the_ground_station_may_ask_for_a_formation(net: Net):
    """`ddsmc swarm formation` on a TLS swarm: the leader accepts the ground's request, no one else's."""
    got, (ground, d1, intruder) = net.hub("leader", ["ground", "drone-1", "intruder"], f"{SWARM}/operator/**")
    _put_all([
        (ground, "sw/operator/formation", "ok: ground asks"),
        (d1, "sw/operator/formation", "bad: a drone asks"),
        (intruder, "sw/operator/formation", "bad: unknown CN asks"),
    ])
    assert _payloads(got) == {b"ok: ground asks"}


@pytest.mark.timeout(30)
def test_drone_peer_rejects_forged_neighbour_state(net: Net):
    # Peer-to-peer as in the field mesh: drone-3 listens and enforces; drone-1 and drone-2 dial it.
    ep = f"tls/127.0.0.1:{_free_port()}"
    d3 = net.open("drone-3", listen=[ep], acl=True)
    got = net.collect(d3)
    d1 = net.open("drone-1", connect=[ep])
    d2 = net.open("drone-2", connect=[ep])
    time.sleep(ROUTE_S)
    _put_all([
        (d1, "sw/drone/1/state", "ok: 1"),
        (d2, "sw/drone/2/state", "ok: 2"),
        (d2, "sw/drone/1/state", "bad: 2 as 1"),
        (d1, "sw/drone/3/state", "bad: 1 as 3"),
        (d1, "sw/other", "bad: unlisted key"),
        (d2, "othersw/drone/2/state", "bad: other swarm"),
    ])
    assert _payloads(got) == {b"ok: 1", b"ok: 2"}


@pytest.mark.timeout(30)
def test_unknown_identity_receives_nothing(net: Net):
    ep = f"tls/127.0.0.1:{_free_port()}"
    ground = net.open("ground", listen=[ep], acl=True)
    d1 = net.open("drone-1", connect=[ep])
    intruder = net.open("intruder", connect=[ep])
    member_got = net.collect(d1)
    intruder_got = net.collect(intruder)
    time.sleep(ROUTE_S)
    _put_all([(ground, "sw/command", "cmd")])
    assert _payloads(member_got) == {b"cmd"}
    assert intruder_got == []


@pytest.mark.timeout(30)
def test_certificate_from_another_ca_cannot_connect(net: Net, certs: Path):
    ep = f"tls/127.0.0.1:{_free_port()}"
    ground = net.open("ground", listen=[ep], acl=True)
    got = net.collect(ground)
    rogue = net.open("drone-1", connect=[ep], cert_dir=certs / "rogue")
    d1 = net.open("drone-1", connect=[ep])
    time.sleep(ROUTE_S)
    _put_all([(rogue, "sw/drone/1/state", "bad: rogue CA"), (d1, "sw/drone/1/state", "ok: real drone-1")])
    assert _payloads(got) == {b"ok: real drone-1"}


def test_acl_fragment_shape():
    acl = zs.access_control_config("sw", [2, 1])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["drone-1-put-state"]["key_exprs"] == ["sw/drone/1/state", "sw/drone/1/proximity", "sw/drone/1/diag"]
    assert rules["drone-1-put-state"]["flows"] == ["ingress"]
    assert set(rules["commander-put"]["key_exprs"]) == {"sw/command", "sw/leader/state", "sw/flight"}
    assert rules["member-logs"]["key_exprs"] == ["sw/drone/*/logs/**"]
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {"subj-drone-1": ["drone-1"], "subj-drone-2": ["drone-2"],
                        "subj-leader": ["leader"], "subj-ground": ["ground"]}
    policy = {p["id"]: p for p in acl["policies"]}
    assert policy["commanders"]["subjects"] == ["subj-leader", "subj-ground"]
    assert policy["drone-2"]["rules"] == ["drone-2-put-state"]
    # Every rule and subject a policy names exists (zenoh refuses to open otherwise, but say which).
    for p in acl["policies"]:
        assert set(p["rules"]) <= set(rules) and set(p["subjects"]) <= set(subjects)


@pytest.mark.parametrize("bad", ["sw*", "", "sw/**", "a//b", "a/$*", "/sw"])
def test_swarm_name_with_key_syntax_is_refused(bad):
    with pytest.raises(zs.SecurityConfigError):
        zs.access_control_config(bad, [1])


def test_drone_may_not_be_commander():
    with pytest.raises(zs.SecurityConfigError):
        zs.access_control_config("sw", [1], commanders=["ground", "drone-1"])


def test_non_tls_endpoint_is_refused(tmp_path):
    with pytest.raises(zs.SecurityConfigError, match="tcp/"):
        zs.node_config(swarm="sw", drone_ids=[1], ca_certificate="ca", certificate="c", private_key="k",
                       listen=["tcp/0.0.0.0:7447"])


def test_settings_insert_into_a_zenoh_config(certs):
    frag = zs.node_config(swarm="sw", drone_ids=DRONES, ca_certificate=certs / "ca.pem",
                          certificate=certs / "drone-1.pem", private_key=certs / "drone-1-key.pem",
                          listen=["tls/127.0.0.1:0"])
    cfg = zenoh.Config()
    zs.apply_settings(cfg, frag)
    assert json.loads(cfg.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(cfg.get_json("access_control/default_permission")) == "deny"
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


def test_written_keys_are_private_and_ca_reused(tmp_path):
    out = minting.write_swarm_certificates(tmp_path, "sw", [1])
    assert (out["drone-1-key"].stat().st_mode & 0o777) == 0o600
    assert (out["ca-key"].stat().st_mode & 0o777) == 0o600
    ca_before = out["ca"].read_bytes()
    minting.write_swarm_certificates(tmp_path, "sw", [1, 2])
    assert out["ca"].read_bytes() == ca_before  # adding drone 2 keeps drone 1's chain valid
    assert (tmp_path / "drone-2.pem").exists()


def test_node_cert_names_and_usages(tmp_path):
    from cryptography import x509
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    ca = minting.make_ca("sw")
    node = minting.issue_node_cert(ca, "drone-7", hosts=["10.0.0.7", "drone-7.local"])
    cert = x509.load_pem_x509_certificate(node.cert_pem)
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "drone-7"
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["drone-7", "drone-7.local"]
    assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["10.0.0.7"]
    eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert ExtendedKeyUsageOID.SERVER_AUTH in eku and ExtendedKeyUsageOID.CLIENT_AUTH in eku
    ca_cert = x509.load_pem_x509_certificate(ca.cert_pem)
    cert.verify_directly_issued_by(ca_cert)


def test_nested_swarm_name_is_allowed():
    acl = zs.access_control_config("lab/field", [1])
    assert {"lab/field/drone/1/state", "lab/field/drone/1/proximity", "lab/field/drone/1/diag"} == {
        k for r in acl["rules"] for k in r["key_exprs"] if "drone/1" in k}


def test_node_security_uses_the_installed_layout(tmp_path):
    frag = zs.node_security("sw", "drone-2", [1, 2], tls_dir=tmp_path)
    tls = frag["transport"]["link"]["tls"]
    assert tls["listen_certificate"] == str(tmp_path / "drone-2.pem")
    assert tls["connect_private_key"] == str(tmp_path / "drone-2-key.pem")
    assert tls["root_ca_certificate"] == str(tmp_path / "ca.pem")
    assert frag["access_control"]["enabled"] is True


def test_tls_file_problems(tmp_path):
    assert len(zs.tls_file_problems("drone-1", tmp_path)) == 3
    minting.write_swarm_certificates(tmp_path, "sw", [1])
    problems = zs.tls_file_problems("drone-1", tmp_path)
    assert problems == [f"{tmp_path / 'ca-key.pem'}: the CA key must not be on a node (it can mint identities)"]
    (tmp_path / "ca-key.pem").unlink()
    (tmp_path / "drone-1-key.pem").chmod(0o644)
    assert "world-readable" in " ".join(zs.tls_file_problems("drone-1", tmp_path))


@pytest.mark.timeout(30)
def test_agent_config_builder_plus_security_flies_over_tls(certs: Path):
    """zenoh_bus.zenoh_config (the agent's own builder) + secure_if_tls -> authorised traffic flows."""
    zenoh_bus = pytest.importorskip("agent.io.zenoh_bus")
    from agent.config import ZenohSpec

    ep = f"tls/127.0.0.1:{_free_port()}"
    specs = {"drone-1": ZenohSpec(mode="peer", listen=[ep]), "drone-2": ZenohSpec(mode="peer", connect=[ep])}
    with ExitStack() as stack:
        sessions = {}
        for cn, spec in specs.items():
            cfg = zenoh_bus.zenoh_config(spec)
            assert zs.secure_if_tls(cfg, swarm=SWARM, common_name=cn, drone_ids=DRONES,
                                    endpoints=[*spec.listen, *spec.connect], tls_dir=certs)
            sessions[cn] = zenoh.open(cfg)
            stack.callback(sessions[cn].close)
        got: list[bytes] = []
        sub = sessions["drone-1"].declare_subscriber("sw/**", lambda s: got.append(s.payload.to_bytes()))
        stack.callback(sub.undeclare)
        time.sleep(ROUTE_S)
        sessions["drone-2"].put("sw/drone/2/state", b"ok")
        sessions["drone-2"].put("sw/drone/1/state", b"forged")
        time.sleep(DELIVERY_S)
        assert got == [b"ok"]
    plain = zenoh.Config()
    assert not zs.secure_if_tls(plain, swarm=SWARM, common_name="drone-1", drone_ids=DRONES,
                                endpoints=["tcp/127.0.0.1:7447"], tls_dir=certs)
    with pytest.raises(zs.SecurityConfigError):
        zs.secure_if_tls(plain, swarm=SWARM, common_name="drone-1", drone_ids=DRONES,
                         endpoints=["tls/127.0.0.1:7447", "tcp/127.0.0.1:7448"], tls_dir=certs)
