"""Swarm-wide checks of a folder of drone configs plus the swarm file: what `ddsmc config check DIR` adds.

agent/preflight.py checks each file and that drone configs given together agree (swarm name, formation,
ids). This module checks what only the whole swarm shows, all at once:
  * one origin: every drone's `origin` is the same point (a drone 11 km off flies its slot 11 km away);
  * unique addresses: no two drones listen on the same concrete Zenoh endpoint or share a MAVLink
    network address (on one machine, SITL, the second one would fail to bind or steal the first's traffic);
  * separation against the limit the runtime enforces, each drone config's `safety.min_separation_m`
    (plus its margin), in the base formation and every formation change;
  * the graph's single points of failure: a drone whose loss cuts others off from the leader.
Pure functions over already-parsed reports; nothing is opened or bound.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from agent.config import SwarmPlan
from agent.preflight import FileReport, Finding, formation_stages, separation_findings

ORIGIN_TOLERANCE_M = 1.0
"""Origins further apart than this are different origins (RTK puts the same point within centimetres)."""
_ANY_HOST = ("0.0.0.0", "[::]", "::")


def expand(paths: Iterable[Path]) -> list[Path]:
    """Files as given; a directory stands for its *.yaml files (sorted)."""
    out: list[Path] = []
    for p in paths:
        out += sorted(p.glob("*.yaml")) if p.is_dir() else [p]
    return out


def ground_distance_m(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    """Distance between two (lat, lon, alt) points, equirectangular (exact enough below a few 100 km)."""
    lat = math.radians((a[0] + b[0]) / 2)
    dn = math.radians(b[0] - a[0]) * 6_371_000.0
    de = math.radians(b[1] - a[1]) * 6_371_000.0 * math.cos(lat)
    return math.sqrt(dn * dn + de * de + (b[2] - a[2]) ** 2)


def origin_findings(drones: list[tuple[str, SwarmPlan]]) -> list[Finding]:
    if len(drones) < 2:
        return []
    ref_src, ref = drones[0]
    out = []
    for src, plan in drones[1:]:
        d = ground_distance_m(ref.config.origin.as_tuple(), plan.config.origin.as_tuple())
        if d > ORIGIN_TOLERANCE_M:
            out.append(Finding(src, "origin", f"{d:.0f} m from {ref_src}'s origin: every drone must use the same "
                                              "point, or its slot is that far off"))
    return out


def _host_port(endpoint: str) -> str:
    return endpoint.split("?", 1)[0].split("#", 1)[0]


def address_findings(drones: list[tuple[str, SwarmPlan]]) -> list[Finding]:
    out = []
    seen: dict[str, str] = {}
    for src, plan in drones:
        z, url = plan.config.zenoh, plan.config.mavlink.url
        keys = [("zenoh.listen", _host_port(ep)) for ep in z.listen
                if not any(_host_port(ep).split("/", 1)[-1].startswith(h + ":") for h in _ANY_HOST)]
        if not url.startswith("serial://"):
            keys.append(("mavlink.url", url))
        for fld, key in keys:
            other = seen.setdefault(key, src)
            if other != src:
                out.append(Finding(src, fld, f"{key} is also {other}'s: two drones cannot share one address"))
    return out


def runtime_separation_findings(drones: list[tuple[str, SwarmPlan]]) -> list[Finding]:
    """The formation against the limit the drones' separation guard enforces (min + margin), not the
    scenario's planning limit: slots closer than that make the guard hold a healthy formation apart."""
    out: list[Finding] = []
    limits: dict[float, str] = {}
    for src, plan in drones:
        s = plan.config.safety
        if s.guard:
            limits.setdefault(s.min_separation_m + s.separation_margin_m, src)
    if not drones or not limits:
        return out
    plan = drones[0][1]
    if plan.scenario is not None:
        stages = formation_stages(plan.scenario)
    else:
        import numpy as np

        stages = [("formation.drones", np.array([plan.offsets[i] for i in plan.ids], float))]
    for limit, src in sorted(limits.items()):
        for f in separation_findings(src, plan.ids, stages, limit):
            out.append(Finding(f.source, f"safety.min_separation_m+separation_margin_m ({f.field})",
                               f.message.replace("limits.min_separation_m", "the guard's min + margin")))
    return out


def single_points_of_failure(plan: SwarmPlan) -> dict[int, list[int]]:
    """{drone: [drones its loss cuts off from the leader]} for every drone whose loss cuts any."""
    g = plan.graph
    out = {}
    for k in g.ids:
        alive = [i for i in g.ids if i != k]
        cut = sorted(set(alive) - g.reachable_from_leader(alive))
        if cut:
            out[int(k)] = [int(i) for i in cut]
    return out


def spof_findings(drones: list[tuple[str, SwarmPlan]]) -> list[Finding]:
    if not drones:
        return []
    return [Finding("swarm", "formation graph", f"drone {k} is a single point of failure: its loss cuts drones "
                                                f"{cut} off from the leader (they hold, then land)")
            for k, cut in single_points_of_failure(drones[0][1]).items()]


def swarm_findings(reports: list[FileReport]) -> tuple[list[Finding], list[Finding]]:
    """(errors, warnings) over the valid drone configs; single points of failure are warnings (a chain
    formation has them by design; the operator should know which drones they are)."""
    def judged(*sections: str) -> list[tuple[str, SwarmPlan]]:
        """The drones whose `sections` stand as written (a refused field's default is not judged)."""
        return [(r.source, r.plan) for r in reports if r.kind == "drone" and r.plan is not None
                and not r.defaulted & set(sections)]

    errors = origin_findings(judged("origin")) + address_findings(judged("zenoh", "mavlink")) + \
        runtime_separation_findings(judged("safety", "formation"))
    return errors, spof_findings(judged("formation"))
