"""Field deployment commands: `ddsmc config check FILE...` and `ddsmc certs`.

`config check` recognises each file by its keys (a drone config has `drone_id`; a scenario has
`drones` and `duration_s`) and checks what the agent itself would refuse (agent/config.py,
agent/scenario.py), plus what only makes sense on the ground before a flight:
  * formation offsets keep every pair at least `limits.min_separation_m` apart, at the base formation,
    after every formation change and along each linear transition between them;
  * several drone configs given together form one swarm: same swarm name and formation, no drone id
    twice, every drone of the formation has a config, TLS either everywhere or nowhere;
  * with --tls-dir, each drone's certificate, key and CA are in place.
The checks are pure functions returning findings; the typer commands only print them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import typer
import yaml

from agent.scenario import LimitsSpec, Scenario, ScenarioError, parse_scenario

Kind = Literal["drone", "scenario", "unknown"]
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
    plan: Any = None
    """agent.config.SwarmPlan for a valid drone config."""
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
    report = FileReport(source, "drone")
    try:
        from agent.config import ConfigError, parse_config
    except ImportError:  # agent/config.py is written in parallel; never crash the check on its absence
        report.findings.append(Finding(source, "(file)", "drone configs cannot be checked: agent.config missing"))
        return report
    try:
        plan = parse_config(data, base_dir, source)
    except ConfigError as exc:
        report.findings += [Finding(source, loc, msg) for loc, msg in exc.errors]
        return report
    report.plan = plan
    sc = plan.scenario
    min_sep = sc.limits.min_separation_m if sc is not None else DEFAULT_MIN_SEPARATION_M
    if sc is not None:
        stages = formation_stages(sc)
    else:
        stages = [("formation.drones", np.array([plan.offsets[i] for i in plan.ids], float))]
    report.findings += separation_findings(source, plan.ids, stages, min_sep)
    z = plan.config.zenoh
    endpoints = [*z.listen, *z.connect]
    from agent.io import zenoh_security as zs

    if zs.uses_tls(endpoints):
        report.findings += [Finding(source, "zenoh", p) for p in zs.check_tls_endpoints(endpoints)]
        if z.multicast:
            report.findings.append(Finding(source, "zenoh.multicast", "multicast scouting announces a TLS swarm to "
                                                                      "anyone on the network: turn it off"))
        if tls_dir is not None:
            cn = zs.drone_cn(plan.drone_id)
            report.findings += [Finding(source, "tls", p) for p in zs.tls_file_problems(cn, tls_dir)]
    return report


def check_swarm(reports: list[FileReport]) -> list[Finding]:
    """Cross-file checks over the valid drone configs given together."""
    drones = [r for r in reports if r.kind == "drone" and r.plan is not None]
    if len(drones) < 2:
        return []
    out: list[Finding] = []
    by_id: dict[int, list[str]] = {}
    for r in drones:
        by_id.setdefault(r.plan.drone_id, []).append(r.source)
    for i, sources in sorted(by_id.items()):
        if len(sources) > 1:
            out.append(Finding("swarm", "drone_id", f"drone {i} is configured twice: {', '.join(sources)}"))
    ref = drones[0]
    for r in drones[1:]:
        if r.plan.config.swarm != ref.plan.config.swarm:
            out.append(Finding(r.source, "swarm", f"{r.plan.config.swarm!r} differs from {ref.source}'s "
                                                  f"{ref.plan.config.swarm!r}: they would never hear each other"))
        same = r.plan.ids == ref.plan.ids and all(np.allclose(r.plan.offsets[i], ref.plan.offsets[i])
                                                  for i in ref.plan.ids)
        same = same and np.array_equal(r.plan.graph.adjacency, ref.plan.graph.adjacency) and \
            np.array_equal(r.plan.graph.leader_links, ref.plan.graph.leader_links)
        if not same:
            out.append(Finding(r.source, "formation", f"differs from {ref.source}'s formation "
                                                      "(ids, offsets or graph): every drone must fly the same one"))
        if r.plan.controller != ref.plan.controller:
            out.append(Finding(r.source, "formation.controller", f"{r.plan.controller} but {ref.source} flies "
                                                                 f"{ref.plan.controller}"))
    missing = sorted(set(ref.plan.ids) - set(by_id))
    if missing:
        out.append(Finding("swarm", "drones", f"no config given for drones {missing} of the formation"))
    tls = {r.source: any(ep.startswith("tls/") for ep in [*r.plan.config.zenoh.listen, *r.plan.config.zenoh.connect])
           for r in drones}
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
            data = yaml.safe_load(p.read_text())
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
        else:
            msg = "neither a drone config (drone_id) nor a scenario (name, duration_s, drones)"
            reports.append(FileReport(src, "unknown", [Finding(src, "(top level)", msg)]))
    return reports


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


# -- CLI -----------------------------------------------------------------------------------------------

config_app = typer.Typer(no_args_is_help=True, add_completion=False, help="Check configuration files.")


@config_app.command("check")
def config_check(
    files: Annotated[list[Path], typer.Argument(help="Drone configs and/or scenario files; several drone configs "
                                                     "are also checked together as one swarm.")],
    tls_dir: Annotated[Path | None, typer.Option("--tls-dir", help="Also check each drone's TLS files here "
                                                                   "(e.g. /etc/ddsmc/tls on the drone).")] = None,
) -> None:
    """Validate configs before a flight; prints `file: field: problem` lines, exit code 1 on any."""
    reports = check_files(files, tls_dir)
    findings = [f for r in reports for f in r.findings] + check_swarm(reports)
    for r in reports:
        if r.ok:
            what = f"drone {r.plan.drone_id}" if r.scenario is None else f"scenario {r.scenario.name!r}"
            typer.echo(f"ok    {r.source} ({what})")
    for f in findings:
        typer.echo(f"error {f}", err=True)
    if findings:
        typer.echo(f"{len(findings)} problem(s) in {len(files)} file(s)", err=True)
        raise typer.Exit(1)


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
) -> None:
    """Make the swarm CA and a certificate per node (CN drone-<i>, leader, ground) for Zenoh mTLS + ACL."""
    from agent.io import zenoh_security as zs

    try:
        ids = parse_ids(drones)
        hosts = parse_hosts(host or [])
        written = zs.write_swarm_certificates(out, swarm, ids, hosts=hosts, force=new_ca, days=days)
        acl = zs.access_control_config(swarm, ids)
    except (ValueError, zs.SecurityConfigError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    # For reference and for a zenohd router: the same ACL every agent builds from its own config.
    (out / "access_control.json5").write_text(zs.to_json5({"access_control": acl}))
    for cn in zs.swarm_common_names(ids):
        typer.echo(f"{cn:10s} {written[cn]}  {written[cn + '-key']}")
    typer.echo(f"CA         {written['ca']}  (key {written['ca-key']}: never copy it to a drone)")


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to `app`."""
    app.add_typer(config_app, name="config")
    app.command("certs")(certs_cmd)
