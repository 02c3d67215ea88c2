"""`ddsmc certs`: the swarm's CA and one certificate per node, made on the ground station.

The CA signs every node (drone-<i>, leader, ground: the ACL's identities, agent/io/zenoh_security.py);
its key never leaves the ground station. ECDSA P-256, SANs for every address a node is dialled at
(`--host drone-1=10.42.0.11`), keys written 0600 from the start (never world-readable, even briefly).
The full-stack harness (sitl/stack.py) makes a demo's certificates with the same functions.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from agent.io import zenoh_security as zs
from agent.io.zenoh_routing import router_cn
from agent.io.zenoh_security import GROUND_CN, LEADER_CN, SecurityConfigError, check_swarm_name, drone_cn


@dataclass(frozen=True)
class IssuedCert:
    common_name: str
    cert_pem: bytes
    key_pem: bytes


def _key_pem(key: Any) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def make_ca(swarm: str, *, days: int = 3650, now: dt.datetime | None = None) -> IssuedCert:
    """A self-signed ECDSA P-256 CA for one swarm. Its key signs every node: keep it off the drones."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    check_swarm_name(swarm)
    now = now or dt.datetime.now(dt.UTC)
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"ddsmc {swarm} CA"),
                      x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"ddsmc-swarm {swarm}")])
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                         crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    return IssuedCert(f"ddsmc {swarm} CA", cert.public_bytes(serialization.Encoding.PEM), _key_pem(key))


def issue_node_cert(ca: IssuedCert, common_name: str, *, hosts: Sequence[str] = (), days: int = 730,
                    now: dt.datetime | None = None) -> IssuedCert:
    """A node certificate signed by `ca`, CN = the ACL identity, usable as TLS server and client.

    The subject alternative names are the CN itself (as a DNS name) plus `hosts` (DNS names or IP
    addresses): with verify_name_on_connect, a node checks that the address it dialled is in the
    listener's SAN list, so every name or IP used in a `tls/…` connect endpoint must be listed here.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = now or dt.datetime.now(dt.UTC)
    ca_cert = x509.load_pem_x509_certificate(ca.cert_pem)
    ca_key = serialization.load_pem_private_key(ca.key_pem, password=None)
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey):
        raise SecurityConfigError("the swarm CA key is not an ECDSA key (`ddsmc certs --new-ca` makes one)")
    key = ec.generate_private_key(ec.SECP256R1())
    sans: list[Any] = [x509.DNSName(common_name)]
    for host in dict.fromkeys(hosts):
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            sans.append(x509.DNSName(host))
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
            .issuer_name(ca_cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=True, key_cert_sign=False,
                                         crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName(sans), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return IssuedCert(common_name, cert.public_bytes(serialization.Encoding.PEM), _key_pem(key))


def swarm_common_names(drone_ids: Iterable[int]) -> list[str]:
    return [drone_cn(i) for i in sorted({int(i) for i in drone_ids})] + [LEADER_CN, GROUND_CN]


def _write(path: Path, data: bytes, mode: int) -> None:
    # Create with the final mode so a private key is never world-readable, even for a moment.
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(tmp, mode)
    os.replace(tmp, path)


def write_swarm_certificates(out_dir: str | Path, swarm: str, drone_ids: Iterable[int], *,
                             hosts: Mapping[str, Sequence[str]] | None = None, force: bool = False,
                             days: int = 730, routers: Sequence[str] = ()) -> dict[str, Path]:
    """Write `ca.pem`, `ca-key.pem` and `<cn>.pem`/`<cn>-key.pem` for every node into `out_dir`.

    `routers`: host names of a routed swarm (agent/io/zenoh_routing.py); each gets `router-<host>`.

    An existing CA in `out_dir` is reused (unless `force`), so adding a drone later does not invalidate
    the certificates already installed on the others. Node certificates are always re-issued.
    Returns {name: path} of everything written.
    """
    check_swarm_name(swarm)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ca_path, ca_key_path = out / "ca.pem", out / "ca-key.pem"
    if ca_path.exists() and ca_key_path.exists() and not force:
        ca = IssuedCert(f"ddsmc {swarm} CA", ca_path.read_bytes(), ca_key_path.read_bytes())
    else:
        ca = make_ca(swarm)
        _write(ca_key_path, ca.key_pem, 0o600)
        _write(ca_path, ca.cert_pem, 0o644)
    written = {"ca": ca_path, "ca-key": ca_key_path}
    hosts = hosts or {}
    names = swarm_common_names(drone_ids) + [router_cn(r) for r in dict.fromkeys(routers)]
    unknown = sorted(set(hosts) - set(names))
    if unknown:
        raise SecurityConfigError(f"--host given for unknown nodes {unknown}")
    for cn in names:
        node = issue_node_cert(ca, cn, hosts=hosts.get(cn, ()), days=days)
        _write(out / f"{cn}-key.pem", node.key_pem, 0o600)
        _write(out / f"{cn}.pem", node.cert_pem, 0o644)
        written[cn] = out / f"{cn}.pem"
        written[f"{cn}-key"] = out / f"{cn}-key.pem"
    return written


def parse_ids(text: str) -> list[int]:
    """'1,2,3' or '1-5' or '1-3,7' -> sorted unique positive ids."""
    ids: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            rng = range(int(lo), int(hi) + 1) if sep else range(int(lo), int(lo) + 1)
        except ValueError:
            raise ValueError(f"{part!r} is not an id or a range like 1-3") from None
        ids.update(rng)
    if not ids or min(ids) <= 0:
        raise ValueError(f"drone ids must be positive integers, got {text!r}")
    return sorted(ids)


def parse_hosts(items: list[str]) -> dict[str, list[str]]:
    """['drone-1=10.0.0.11', 'drone-1=drone-1.local'] -> {'drone-1': ['10.0.0.11', 'drone-1.local']}."""
    out: dict[str, list[str]] = {}
    for item in items:
        cn, sep, host = item.partition("=")
        if not sep or not cn or not host:
            raise ValueError(f"--host {item!r}: expected NODE=HOST, e.g. drone-1=10.42.0.11")
        out.setdefault(cn, []).append(host)
    return out


def certs_cmd(
    swarm: Annotated[str, typer.Option("--swarm", help="Swarm name (the Zenoh key prefix).")],
    drones: Annotated[str, typer.Option("--drones", help="Drone ids, e.g. 1,2,3 or 1-5.")],
    out: Annotated[Path, typer.Option("--out", help="Output directory (keep it on the ground station).")],
    host: Annotated[list[str] | None, typer.Option("--host", help="NODE=HOST (DNS name or IP) to add to NODE's "
                                                   "certificate; repeat. Every address in a tls/ connect endpoint.")]
    = None,
    days: Annotated[int, typer.Option("--days", min=1, help="Node certificate validity.")] = 730,
    new_ca: Annotated[bool, typer.Option("--new-ca", help="Replace an existing CA in --out (re-issue every node).")]
    = False,
    router: Annotated[list[str] | None, typer.Option("--router", help="HOST of a routed swarm: also issue "
                                                     "router-HOST (`ddsmc router`); repeat.")] = None,
) -> None:
    """Make the swarm CA and a certificate per node (CN drone-<i>, leader, ground) for Zenoh mTLS + ACL."""
    try:
        ids = parse_ids(drones)
        hosts = parse_hosts(host or [])
        written = write_swarm_certificates(out, swarm, ids, hosts=hosts, force=new_ca, days=days,
                                           routers=router or [])
        acl = zs.access_control_config(swarm, ids)
    except (ValueError, zs.SecurityConfigError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    # For reference and for a zenohd router: the same ACL every agent builds from its own config.
    (out / "access_control.json5").write_text(zs.to_json5({"access_control": acl}))
    for cn in swarm_common_names(ids) + [router_cn(r) for r in router or []]:
        typer.echo(f"{cn:10s} {written[cn]}  {written[cn + '-key']}")
    typer.echo(f"CA         {written['ca']}  (key {written['ca-key']}: never copy it to a drone)")


def register(app: typer.Typer) -> None:
    app.command("certs")(certs_cmd)
