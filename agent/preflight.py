"""Preflight checks of configuration files: what `ddsmc config check FILE...` reports.

Each file is recognised by its keys (a drone config has `drone_id`; a scenario has
`drones` and `duration_s`) and checks what the agent itself would refuse (agent/config.py,
agent/scenario.py), plus what only makes sense on the ground before a flight:
  * formation offsets keep every pair at least `limits.min_separation_m` apart, at the base formation,
    after every formation change and along each linear transition between them;
  * several drone configs given together form one swarm: same swarm name and formation, no drone id
    twice, every drone of the formation has a config, TLS either everywhere or nowhere;
  * with --tls-dir, each drone's certificate, key and CA are in place.
The checks are pure functions returning findings (files are only read); the command
(agent/commands/deploy.py) only prints them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from agent.config import ConfigError, SwarmPlan, ZenohSpec
from agent.config_types import read_yaml
from agent.groundstation import is_ground_config, parse_ground_config
from agent.io import zenoh_security as zs
from agent.partial_config import parse_partially
from agent.scenario import LimitsSpec, Scenario, ScenarioError, parse_scenario

Kind = Literal["drone", "scenario", "ground", "unknown"]
DEFAULT_MIN_SEPARATION_M = LimitsSpec().min_separation_m


@dataclass(frozen=True)
class Finding:
    source: str
    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.source}: {self.field}: {self.message}"


@dataclass
class FileReport:
    source: str
    kind: Kind
    findings: list[Finding] = field(default_factory=list)
    plan: SwarmPlan | None = None
    """The resolved plan of a drone config: of its valid part when some fields were refused."""
    defaulted: set[str] = field(default_factory=set)
    """Top-level sections where refused fields left defaults standing in (agent/partial_config.py)."""
    scenario: Scenario | None = None

    @property
    def ok(self) -> bool:
        return not self.findings


# -- pure checks ---------------------------------------------------------------------------------------

def classify(data: Any) -> Kind:
    """What a parsed YAML document is, by its keys."""
    if not isinstance(data, dict):
        return "unknown"
    if "drone_id" in data:
        return "drone"
    if is_ground_config(data):
        return "ground"
    if "drones" in data and ("duration_s" in data or "name" in data):
        return "scenario"
    return "unknown"


def min_distance_on_segment(r0: np.ndarray, r1: np.ndarray) -> float:
    """Smallest |r0 + w (r1 - r0)| for w in [0, 1]: two drones blending linearly between offsets."""
    d = r1 - r0
    dd = float(d @ d)
    w = 0.0 if dd == 0 else min(1.0, max(0.0, -float(r0 @ d) / dd))
    return float(np.linalg.norm(r0 + w * d))


def formation_stages(scenario: Scenario) -> list[tuple[str, np.ndarray]]:
    """(label, offsets) for the base formation and the target of each formation change, in order."""
    sched = scenario.formation()
    stages = [("offset_m", sched.base)]
    for k, change in enumerate(sched.changes):
        base = sched.base if change.offsets is None else np.asarray(change.offsets, float)
        stages.append((f"formation_changes.{k}", base * (1.0 if change.scale is None else change.scale)))
    return stages


def separation_findings(source: str, ids: tuple[int, ...], stages: list[tuple[str, np.ndarray]],
                        min_sep: float, transitions: bool = True) -> list[Finding]:
    """Pairs of drones closer than min_sep in any stage, or while blending from one stage to the next.

    Offsets are relative to the same leader point, so the distance between drones i and j in formation
    is |d_i - d_j| whatever the leader does.
    """
    out: list[Finding] = []
    for s, (label, offs) in enumerate(stages):
        for a, b in itertools.combinations(range(len(ids)), 2):
            dist = float(np.linalg.norm(offs[a] - offs[b]))
            if dist < min_sep:
                out.append(Finding(source, label, f"drones {ids[a]} and {ids[b]} are {dist:.2f} m apart "
                                                  f"(limits.min_separation_m = {min_sep} m)"))
            elif transitions and s > 0:
                prev = stages[s - 1][1]
                during = min_distance_on_segment(prev[a] - prev[b], offs[a] - offs[b])
                if during < min_sep:
                    out.append(Finding(source, label, f"drones {ids[a]} and {ids[b]} pass {during:.2f} m apart "
                                                      f"while changing formation (min {min_sep} m)"))
    return out


def start_findings(source: str, scenario: Scenario) -> list[Finding]:
    """SITL/simulator start positions closer than the separation limit (they would start in a collision)."""
    starts = np.array([d.start_m for d in scenario.drones], float)
    if not np.any(starts):
        return []  # all at the default [0, 0, 0]: start positions unused (field flight)
    return [Finding(f.source, "start_m", f.message)
            for f in separation_findings(source, scenario.ids, [("start_m", starts)],
                                         scenario.limits.min_separation_m, transitions=False)]


def check_scenario(data: Any, source: str) -> FileReport:
    report = FileReport(source, "scenario")
    try:
        sc = parse_scenario(data, source)
    except ScenarioError as exc:
        report.findings += _split_error(source, str(exc))
        return report
    report.scenario = sc
    report.findings += separation_findings(source, sc.ids, formation_stages(sc), sc.limits.min_separation_m)
    report.findings += start_findings(source, sc)
    return report


def _split_error(source: str, text: str) -> list[Finding]:
    """ScenarioError text ('src: invalid scenario\\n  field: msg ...') as one finding per field."""
    lines = [ln.strip() for ln in text.splitlines()[1:] if ln.strip()]
    if not lines:
        return [Finding(source, "(file)", text.removeprefix(f"{source}: "))]
    out = []
    for ln in lines:
        loc, _, msg = ln.partition(": ")
        out.append(Finding(source, loc, msg) if msg else Finding(source, "(top level)", ln))
    return out


def check_drone(data: Any, source: str, base_dir: Path, tls_dir: Path | None = None) -> FileReport:
    """Every refused field, then the semantic checks on the rest of the config (agent/partial_config.py)."""
    report = FileReport(source, "drone")
    part = parse_partially(data, base_dir, source)
    report.findings += [Finding(source, loc, msg) for loc, msg in part.errors]
    report.defaulted = part.defaulted
    if part.plan is None:
        return report
    plan = report.plan = part.plan
    sc = plan.scenario
    min_sep = sc.limits.min_separation_m if sc is not None else DEFAULT_MIN_SEPARATION_M
    if sc is not None:
        stages = formation_stages(sc)
    else:
        stages = [("formation.drones", np.array([plan.offsets[i] for i in plan.ids], float))]
    report.findings += separation_findings(source, plan.ids, stages, min_sep)
    if "zenoh" not in part.defaulted:
        report.findings += tls_findings(source, plan.config.zenoh, zs.drone_cn(plan.drone_id), tls_dir)
    return report


def tls_findings(source: str, z: ZenohSpec, common_name: str, tls_dir: Path | None) -> list[Finding]:
    """A TLS node's endpoints all tls/, no multicast, and (with tls_dir) its identity's files in place."""
    endpoints = [*z.listen, *z.connect]
    if not zs.uses_tls(endpoints):
        return []
    out = [Finding(source, "zenoh", p) for p in zs.check_tls_endpoints(endpoints)]
    if z.multicast:
        out.append(Finding(source, "zenoh.multicast", "multicast scouting announces a TLS swarm to anyone on the "
                                                      "network: turn it off"))
    if tls_dir is not None:
        out += [Finding(source, "tls", p) for p in zs.tls_file_problems(common_name, tls_dir)]
    return out


def check_ground(data: Any, source: str, base_dir: Path, tls_dir: Path | None = None) -> FileReport:
    """The ground node's config (agent/groundstation.py); with --tls-dir, the `ground` identity's files."""
    report = FileReport(source, "ground")
    try:
        plan = parse_ground_config(data, base_dir, source)
    except ConfigError as exc:
        report.findings += [Finding(source, loc, msg) for loc, msg in exc.errors]
        return report
    report.scenario = plan.scenario
    report.findings += tls_findings(source, plan.config.zenoh, zs.GROUND_CN, tls_dir)
    return report


def check_swarm(reports: list[FileReport]) -> list[Finding]:
    """Cross-file checks over the valid drone configs given together."""
    drones = [(r.source, r.plan) for r in reports if r.kind == "drone" and r.plan is not None]
    if len(drones) < 2:
        return []
    out: list[Finding] = []
    by_id: dict[int, list[str]] = {}
    for source, plan in drones:
        by_id.setdefault(plan.drone_id, []).append(source)
    for i, sources in sorted(by_id.items()):
        if len(sources) > 1:
            out.append(Finding("swarm", "drone_id", f"drone {i} is configured twice: {', '.join(sources)}"))
    ref_source, ref = drones[0]
    for source, plan in drones[1:]:
        if plan.config.swarm != ref.config.swarm:
            out.append(Finding(source, "swarm", f"{plan.config.swarm!r} differs from {ref_source}'s "
                                                f"{ref.config.swarm!r}: they would never hear each other"))
        same = plan.ids == ref.ids and all(np.allclose(plan.offsets[i], ref.offsets[i]) for i in ref.ids)
        same = same and np.array_equal(plan.graph.adjacency, ref.graph.adjacency) and \
            np.array_equal(plan.graph.leader_links, ref.graph.leader_links)
        if not same:
            out.append(Finding(source, "formation", f"differs from {ref_source}'s formation "
                                                    "(ids, offsets or graph): every drone must fly the same one"))
        if plan.controller != ref.controller:
            out.append(Finding(source, "formation.controller", f"{plan.controller} but {ref_source} flies "
                                                               f"{ref.controller}"))
    missing = sorted(set(ref.ids) - set(by_id))
    if missing:
        out.append(Finding("swarm", "drones", f"no config given for drones {missing} of the formation"))
    tls = {r.source: zs.uses_tls([*r.plan.config.zenoh.listen, *r.plan.config.zenoh.connect]) for r in reports
           if r.kind == "drone" and r.plan is not None and "zenoh" not in r.defaulted}
    if len(set(tls.values())) > 1:
        plain = sorted(s for s, t in tls.items() if not t)
        out.append(Finding("swarm", "zenoh", f"TLS on some drones only ({', '.join(plain)} without): "
                                             "mTLS nodes cannot talk to plain ones"))
    return out


def check_files(paths: list[Path], tls_dir: Path | None = None) -> list[FileReport]:
    reports = []
    for p in paths:
        src = str(p)
        try:
            data = read_yaml(p)
        except OSError as exc:
            reports.append(FileReport(src, "unknown", [Finding(src, "(file)", f"cannot read: {exc.strerror}")]))
            continue
        except yaml.YAMLError as exc:
            reports.append(FileReport(src, "unknown", [Finding(src, "(file)", f"not valid YAML: {exc}")]))
            continue
        kind = classify(data)
        if kind == "drone":
            reports.append(check_drone(data, src, p.parent, tls_dir))
        elif kind == "scenario":
            reports.append(check_scenario(data, src))
        elif kind == "ground":
            reports.append(check_ground(data, src, p.parent, tls_dir))
        else:
            msg = "neither a drone config (drone_id) nor a scenario (name, duration_s, drones)"
            reports.append(FileReport(src, "unknown", [Finding(src, "(top level)", msg)]))
    return reports
