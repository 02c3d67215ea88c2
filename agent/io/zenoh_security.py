"""Zenoh transport security for a field swarm: TLS with mutual authentication and access control.

Two layers, each doing what the other cannot:

* **Zenoh (this module)** — who may talk at all, and on which keys. Every node holds a certificate
  signed by the swarm's CA; with mTLS a node without one cannot open a link. The access-control list
  (ACL) then names each remote node by its certificate's common name (CN) and lets
  ``drone-<i>`` put only ``<swarm>/drone/<i>/state`` (``…/proximity``, ``…/diag``), and only ``leader``/``ground`` put
  ``<swarm>/command`` and ``<swarm>/leader/state``, only ``ground`` ``<swarm>/operator/formation``.
  Everything else is denied by default. Each node
  enforces the ACL on what it *receives* (ingress), so a compromised drone that disables its own ACL
  still cannot get forged keys into its neighbours.
* **The agent's decoder (agent/io/messages.py, the agent's receive path)** — whether one message is
  believable: the sender id inside the payload must match the key it came on, sequence numbers must
  go forward (no replay of an old, validly signed link's traffic), staleness by receive time. Zenoh
  cannot see inside payloads, and the decoder cannot authenticate peers; neither replaces the other.

Everything here is a pure function of its arguments (dicts in, dicts out; files only read). The
certificates themselves are made on the ground by `ddsmc certs` (agent/commands/certs.py), never on a
drone. Fragments are plain dicts so they can be merged into the agent's Zenoh config with
``zenoh.Config.insert_json5(path, json.dumps(value))`` (see ``zenoh_settings``), and are dumped as JSON,
which is valid JSON5.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agent.io.keys import SwarmKeys, formation_request_key

LEADER_CN = "leader"
GROUND_CN = "ground"
COMMANDER_CNS: tuple[str, ...] = (LEADER_CN, GROUND_CN)
"""Identities allowed to put commands and the leader's state (the ground station and the leader)."""

# Same rule as agent/config.py's swarm name: plain chunks separated by '/', no wildcards or '$'.
_SWARM_RE = re.compile(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$")
DEFAULT_TLS_DIR = Path("/etc/ddsmc/tls")

# Messages every member may exchange to *receive* data: declaring subscribers and liveliness so routes
# form. Without these, default-deny also blocks the route set-up and nothing is delivered to anyone.
_MEMBER_DECLARATIONS = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_token",
                        "liveliness_query"]


class SecurityConfigError(ValueError):
    """Arguments that cannot make a sound security config (bad swarm name, unknown ids, …)."""


def drone_cn(drone_id: int) -> str:
    return f"drone-{int(drone_id)}"


def check_swarm_name(swarm: str) -> str:
    # The swarm name is the first chunk of every key expression: wildcards or slashes in it would
    # silently widen the ACL rules built from it.
    if not _SWARM_RE.match(swarm):
        raise SecurityConfigError(f"swarm name {swarm!r}: use chunks of letters, digits, '-' and '_' joined by '/'")
    return swarm


# -- TLS ---------------------------------------------------------------------------------------------

def tls_config(ca_certificate: str | Path, certificate: str | Path, private_key: str | Path, *,
               mtls: bool = True, verify_name_on_connect: bool = True,
               close_link_on_expiration: bool = True) -> dict[str, Any]:
    """The `transport/link/tls` fragment: one cert/key per node, used both to listen and to connect.

    With `mtls` the listener demands the connecting node's certificate too; the ACL needs that to know
    the peer's common name. `close_link_on_expiration` drops links whose certificate expires mid-flight
    rather than keeping an identity alive past its validity.
    """
    ca, cert, key = (str(p) for p in (ca_certificate, certificate, private_key))
    return {
        "root_ca_certificate": ca,
        "listen_certificate": cert,
        "listen_private_key": key,
        "connect_certificate": cert,
        "connect_private_key": key,
        "enable_mtls": bool(mtls),
        "verify_name_on_connect": bool(verify_name_on_connect),
        "close_link_on_expiration": bool(close_link_on_expiration),
    }


def check_tls_endpoints(endpoints: Iterable[str]) -> list[str]:
    """Problems with endpoints of a TLS deployment: any non-`tls/` one would bypass authentication."""
    problems = []
    for ep in endpoints:
        if not ep.startswith("tls/"):
            problems.append(f"{ep}: not a tls/ endpoint (an unauthenticated link would bypass the ACL)")
    return problems


# -- access control ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Grant:
    """One ingress put permission of the ACL: `subjects` (certificate CNs) may put `keys`."""

    rule: str
    policy: str
    subjects: tuple[str, ...]
    keys: tuple[str, ...]


def grants_access_control(swarm: str, members: Sequence[str], grants: Sequence[Grant]) -> dict[str, Any]:
    """The `access_control` fragment: every member may declare, receive and serve/query logs under
    ``<swarm>/**``; each grant lets its subjects put its keys (ingress); all else is denied."""
    check_swarm_name(swarm)
    keys = SwarmKeys(swarm)
    members = list(dict.fromkeys(members))
    subjects = [{"id": f"subj-{cn}", "cert_common_names": [cn]} for cn in members]
    rules: list[dict[str, Any]] = [
        {"id": "member-declarations", "messages": list(_MEMBER_DECLARATIONS), "flows": ["ingress", "egress"],
         "permission": "allow", "key_exprs": [keys.everything]},
        {"id": "member-receive", "messages": ["put"], "flows": ["egress"], "permission": "allow",
         "key_exprs": [keys.everything]},
        # Flight logs (`ddsmc logs collect`): members may declare, query and answer the log queryables.
        {"id": "member-logs", "messages": ["declare_queryable", "query", "reply"], "flows": ["ingress", "egress"],
         "permission": "allow", "key_exprs": [keys.all_logs]},
    ]
    policies: list[dict[str, Any]] = [
        {"id": "members", "rules": ["member-declarations", "member-receive", "member-logs"],
         "subjects": [f"subj-{cn}" for cn in members]},
    ]
    for g in grants:
        unknown = sorted(set(g.subjects) - set(members))
        if unknown:
            raise SecurityConfigError(f"grant {g.rule}: {unknown} are not members")
        rules.append({"id": g.rule, "messages": ["put"], "flows": ["ingress"], "permission": "allow",
                      "key_exprs": list(g.keys)})
        policies.append({"id": g.policy, "rules": [g.rule], "subjects": [f"subj-{cn}" for cn in g.subjects]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def drone_grant(swarm: str, drone_id: int) -> Grant:
    """``drone-<i>`` may put its own state (both rates) and diagnostics, nothing else."""
    keys = SwarmKeys(swarm)
    return Grant(f"drone-{drone_id}-put-state", f"drone-{drone_id}", (drone_cn(drone_id),),
                 (keys.drone_state(drone_id), keys.drone_proximity(drone_id), keys.drone_diag(drone_id)))


def commander_keys(swarm: str) -> tuple[str, ...]:
    """What the leader and the ground station put: commands, the virtual leader, the flight id."""
    keys = SwarmKeys(swarm)
    return (keys.command, keys.leader_state, keys.flight)


def check_commanders(commanders: Sequence[str]) -> list[str]:
    commanders = list(dict.fromkeys(commanders))
    for cn in commanders:
        if cn.startswith("drone-"):
            raise SecurityConfigError(f"commander {cn!r}: a drone identity may not issue commands")
    return commanders


def access_control_config(swarm: str, drone_ids: Iterable[int], *,
                          commanders: Sequence[str] = COMMANDER_CNS) -> dict[str, Any]:
    """The `access_control` fragment for a peer-mesh swarm, identical on every node.

    Ingress (what a node accepts from a peer) is where trust is enforced:
      * ``drone-<i>`` may put ``<swarm>/drone/<i>/state``, ``…/<i>/proximity`` and ``…/<i>/diag`` only;
      * each of `commanders` may put ``<swarm>/command``, ``<swarm>/leader/state`` and the flight id;
      * the ground station (``ground``) may put ``<swarm>/operator/formation`` (formation requests);
      * every member may declare subscribers/liveliness under ``<swarm>/**`` so routes form.
    Egress (what a node forwards to a peer) is allowed to members only, for puts under ``<swarm>/**``
    — a CA-signed certificate with an unknown CN is a member of nothing and receives nothing.
    All else, including deletes, queries and any key outside the swarm, falls to the default deny.
    A routed swarm (routers between hosts) builds its ACLs in agent/io/zenoh_routing.py.
    """
    check_swarm_name(swarm)
    ids = sorted({int(i) for i in drone_ids})
    if not ids or ids[0] <= 0:
        raise SecurityConfigError(f"drone ids must be positive and non-empty, got {ids}")
    commanders = check_commanders(commanders)
    grants = [Grant("commander-put", "commanders", tuple(commanders), commander_keys(swarm))]
    if GROUND_CN in commanders:
        grants.append(operator_grant(swarm))
    grants += [drone_grant(swarm, i) for i in ids]
    return grants_access_control(swarm, [drone_cn(i) for i in ids] + commanders, grants)


def operator_grant(swarm: str, subjects: Sequence[str] = (GROUND_CN,)) -> Grant:
    """The ground station's operator tools may ask the leader for a formation (`ddsmc swarm formation`)."""
    return Grant("operator-put", "operators", tuple(subjects), (formation_request_key(swarm),))


def node_config(*, swarm: str, drone_ids: Iterable[int], ca_certificate: str | Path, certificate: str | Path,
                private_key: str | Path, listen: Sequence[str] = (), connect: Sequence[str] = (),
                mode: str = "peer", acl: bool = True, verify_name_on_connect: bool = True,
                commanders: Sequence[str] = COMMANDER_CNS) -> dict[str, Any]:
    """A whole Zenoh config for one node of a secured swarm (for `zenoh.Config.from_json5`).

    Multicast scouting is off: with explicit TLS endpoints it would only announce the swarm to anyone
    on the network. Gossip stays on so peers that know the hub learn of each other.
    """
    problems = check_tls_endpoints([*listen, *connect])
    if problems:
        raise SecurityConfigError("; ".join(problems))
    cfg: dict[str, Any] = {
        "mode": mode,
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": tls_config(ca_certificate, certificate, private_key,
                                                 verify_name_on_connect=verify_name_on_connect)}},
    }
    if acl:
        cfg["access_control"] = access_control_config(swarm, drone_ids, commanders=commanders)
    return cfg


def tls_files(common_name: str, tls_dir: str | Path = DEFAULT_TLS_DIR) -> tuple[Path, Path, Path]:
    """(CA certificate, node certificate, node key) in the layout `ddsmc certs` and install.sh use."""
    d = Path(tls_dir)
    return d / "ca.pem", d / f"{common_name}.pem", d / f"{common_name}-key.pem"


def tls_file_problems(common_name: str, tls_dir: str | Path = DEFAULT_TLS_DIR) -> list[str]:
    """What is missing or unsafe about a node's TLS files (empty: ready to fly)."""
    problems = []
    for path in tls_files(common_name, tls_dir):
        if not path.is_file():
            problems.append(f"{path}: missing")
    key = tls_files(common_name, tls_dir)[2]
    if key.is_file() and key.stat().st_mode & 0o004:
        problems.append(f"{key}: private key is world-readable (chmod 0640, group ddsmc)")
    if (Path(tls_dir) / "ca-key.pem").exists():
        problems.append(f"{Path(tls_dir) / 'ca-key.pem'}: the CA key must not be on a node (it can mint identities)")
    return problems


def uses_tls(endpoints: Iterable[str]) -> bool:
    return any(ep.startswith("tls/") for ep in endpoints)


def node_security(swarm: str, common_name: str, drone_ids: Iterable[int], *,
                  tls_dir: str | Path = DEFAULT_TLS_DIR, acl: bool = True,
                  verify_name_on_connect: bool = True,
                  access_control: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Only the security sections for one node, to merge into a config the caller already built.

    This is the agent's integration point: agent/io/zenoh_bus.py, when its endpoints are `tls/…`, calls
    ``apply_settings(config, node_security(cfg.swarm, drone_cn(cfg.drone_id), plan.ids))``.
    """
    ca, cert, key = tls_files(common_name, tls_dir)
    frag: dict[str, Any] = {"transport": {"link": {"tls": tls_config(ca, cert, key,
                                                                       verify_name_on_connect=verify_name_on_connect)}}}
    if acl:
        frag["access_control"] = (dict(access_control) if access_control is not None
                                  else access_control_config(swarm, drone_ids))
    return frag


def secure_if_tls(config: Any, *, swarm: str, common_name: str, drone_ids: Iterable[int],
                  endpoints: Iterable[str], tls_dir: str | Path = DEFAULT_TLS_DIR, acl: bool = True,
                  access_control: Mapping[str, Any] | None = None) -> bool:
    """Add TLS + ACL to `config` (a zenoh.Config) when the node's endpoints are `tls/…`; True if it did.

    The one call the agent, the leader and the dashboard need after building their own config:
        secure_if_tls(c, swarm=cfg.swarm, common_name=drone_cn(cfg.drone_id), drone_ids=plan.ids,
                      endpoints=[*spec.listen, *spec.connect])
    Plain tcp/udp endpoints (SITL, the demo, tests) get nothing, so one code path serves both.
    `access_control`: another ACL than the peer mesh's (a router's client: agent/io/zenoh_routing.py).
    """
    eps = list(endpoints)
    if not uses_tls(eps):
        return False
    problems = check_tls_endpoints(eps)
    if problems:
        raise SecurityConfigError("; ".join(problems))
    apply_settings(config, node_security(swarm, common_name, drone_ids, tls_dir=tls_dir, acl=acl,
                                         access_control=access_control))
    return True


def zenoh_settings(fragment: Mapping[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    """(path, JSON5 text) pairs for `zenoh.Config.insert_json5`, one per leaf section.

    `transport/link/tls` and `access_control` are inserted whole; other sections are walked so that
    inserting them does not wipe sibling keys the agent set (e.g. `transport/link/tx`).
    """
    out: list[tuple[str, str]] = []
    for key, value in fragment.items():
        path = f"{prefix}/{key}" if prefix else key
        if isinstance(value, Mapping) and path not in ("transport/link/tls", "access_control"):
            out.extend(zenoh_settings(value, path))
        else:
            out.append((path, json.dumps(value)))
    return out


def apply_settings(config: Any, fragment: Mapping[str, Any]) -> Any:
    """Insert a fragment into a `zenoh.Config` (duck-typed: anything with insert_json5) and return it."""
    for path, text in zenoh_settings(fragment):
        config.insert_json5(path, text)
    return config


def to_json5(fragment: Mapping[str, Any]) -> str:
    return json.dumps(fragment, indent=2) + "\n"
