"""A routed swarm: one Zenoh router per host, agents as its clients, routers linked between hosts.

    host a: drone-1, drone-2, leader --client--> router-a <==TLS==> router-b <--client-- drone-3, drone-4
                                                      \\\\==TLS==> router-c <--client-- drone-5, ...

Zenoh's access control names only the directly connected instance, so through a router the peer-mesh
ACL (agent/io/zenoh_security.py) would see every put as the router's. Authenticity survives routing by
checking it on every hop, each hop trusting exactly what its upstream may vouch for
(docs/decisions/0142):

* **a router** accepts from its own clients what the peer-mesh ACL allows them (drone-<i>: its own
  state and diagnostics; leader/ground: commands, the virtual leader, the flight id; ground: formation
  requests), and from another host's router only the keys of the nodes that host serves;
* **a client** (agent, leader, ground tool) accepts everything its own host's router forwards: the
  router has already checked each key against the identity it came from.

So drone i, wherever it is, cannot get drone j's state or a command into anyone: its router drops the
put, and a router that forwarded it anyway (a compromised host) would be dropped by the next router
unless drone j lives on that host too. A put that reaches a router through a third router (a broken
direct link, multi-hop) is refused, not trusted: routers form a full mesh.

Everything here is pure (dicts in, dicts out); `ddsmc router` (agent/commands/router.py) opens the
session.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from agent.io import zenoh_security as zs
from agent.io.keys import SwarmKeys

_NAME = re.compile(r"^[a-z0-9][a-z0-9-]{0,30}$")


def router_cn(host: str) -> str:
    """The certificate common name of host `host`'s router."""
    return f"router-{host}"


class HostSpec(BaseModel):
    """One host of a routed swarm: the nodes whose puts its router vouches for."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    drones: list[int] = []
    commanders: list[str] = []
    """`leader` and/or `ground` when the leader or the ground station are clients of this host's router."""


class RouterConfig(BaseModel):
    """`ddsmc router --config router.yaml`: one host's router (a Python Zenoh session in router mode)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    swarm: str
    host: str
    """This host's name (its router's certificate is `router-<host>.pem`)."""
    listen: list[str] = Field(min_length=1)
    """Where this host's clients and the other hosts' routers dial in."""
    connect: list[str] = []
    """The other hosts' routers this one dials (each pair of routers linked once: a full mesh)."""
    tls_dir: str = str(zs.DEFAULT_TLS_DIR)
    hosts: dict[str, HostSpec] = {}
    """Who lives where, for the per-hop ACL; needed with tls/ endpoints, ignored otherwise."""
    multicast: bool = False

    @model_validator(mode="after")
    def _check(self) -> RouterConfig:
        zs.check_swarm_name(self.swarm)
        for name in (self.host, *self.hosts):
            if not _NAME.match(name):
                raise ValueError(f"host name {name!r}: lower-case letters, digits and '-' (a certificate CN part)")
        if zs.uses_tls([*self.listen, *self.connect]):
            problems = zs.check_tls_endpoints([*self.listen, *self.connect])
            if problems:
                raise ValueError("; ".join(problems))
            if self.host not in self.hosts:
                raise ValueError(f"hosts: this router's own host {self.host!r} is not listed")
            seen: dict[int, str] = {}
            for name, spec in self.hosts.items():
                for i in spec.drones:
                    if i in seen:
                        raise ValueError(f"hosts: drone {i} on both {seen[i]!r} and {name!r}")
                    seen[i] = name
                zs.check_commanders(spec.commanders)
        return self


def host_grants(swarm: str, spec: HostSpec, subjects: tuple[str, ...], rule: str) -> list[zs.Grant]:
    """What `subjects` may put on behalf of one host's nodes: its drones' states, and commands if the
    leader or the ground station are there."""
    keys: list[str] = []
    for i in sorted(spec.drones):
        keys += list(zs.drone_grant(swarm, i).keys)
    if spec.commanders:
        keys += list(zs.commander_keys(swarm))
    if zs.GROUND_CN in spec.commanders:
        keys += list(zs.operator_grant(swarm).keys)
    return [zs.Grant(rule, rule, subjects, tuple(keys))] if keys else []


def router_access_control(swarm: str, hosts: dict[str, HostSpec], here: str) -> dict[str, Any]:
    """The ACL of host `here`'s router: its own clients by their identity, other routers by their host."""
    local = hosts[here]
    commanders = zs.check_commanders(local.commanders)
    grants: list[zs.Grant] = [zs.drone_grant(swarm, i) for i in sorted(local.drones)]
    if commanders:
        grants.append(zs.Grant("commander-put", "commanders", tuple(commanders), zs.commander_keys(swarm)))
    if zs.GROUND_CN in commanders:
        grants.append(zs.operator_grant(swarm))
    others = [h for h in sorted(hosts) if h != here]
    for h in others:
        grants += host_grants(swarm, hosts[h], (router_cn(h),), f"{router_cn(h)}-put")
    members = [zs.drone_cn(i) for i in sorted(local.drones)] + commanders + [router_cn(h) for h in others]
    return zs.grants_access_control(swarm, members, grants)


def client_access_control(swarm: str, router: str) -> dict[str, Any]:
    """The ACL of a client of host `router`'s router: that router, and nothing else, may deliver."""
    cn = router_cn(router)
    return zs.grants_access_control(swarm, [cn], [zs.Grant("router-put", "router", (cn,),
                                                           (SwarmKeys(swarm).everything,))])


def router_settings(cfg: RouterConfig) -> dict[str, Any]:
    """The whole Zenoh config of one host's router (for `zenoh.Config.from_json5`)."""
    out: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": list(cfg.listen)},
        "connect": {"endpoints": list(cfg.connect), "timeout_ms": -1},
        # Explicit links only: gossip would have routers dial addresses they learnt from each other,
        # which on a real network may bypass the links (and the ACL hop) the operator set up.
        "scouting": {"multicast": {"enabled": bool(cfg.multicast)}, "gossip": {"enabled": False}},
    }
    if zs.uses_tls([*cfg.listen, *cfg.connect]):
        ca, cert, key = zs.tls_files(router_cn(cfg.host), cfg.tls_dir)
        out["transport"] = {"link": {"tls": zs.tls_config(ca, cert, key)}}
        out["access_control"] = router_access_control(cfg.swarm, cfg.hosts, cfg.host)
    return out


def load_router_config(path: str | Path) -> RouterConfig:
    import yaml

    return RouterConfig.model_validate(yaml.safe_load(Path(path).read_text()) or {})


def dump_router_config(cfg: RouterConfig) -> str:
    import yaml

    return yaml.safe_dump(json.loads(cfg.model_dump_json()), sort_keys=False)

