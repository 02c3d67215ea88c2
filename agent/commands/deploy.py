"""`ddsmc config check FILE...`: the preflight checks (agent/preflight.py) of configs, printed."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from agent.preflight import check_files, check_swarm
from agent.swarm_check import expand, swarm_findings

# -- CLI -----------------------------------------------------------------------------------------------

config_app = typer.Typer(no_args_is_help=True, add_completion=False, help="Check configuration files.")


@config_app.command("check")
def config_check(
    files: Annotated[list[Path], typer.Argument(help="Drone configs, scenario and ground files, or folders of them "
                                                     "(their *.yaml); several drone configs are also checked "
                                                     "together as one swarm.")],
    tls_dir: Annotated[Path | None, typer.Option("--tls-dir", help="Also check each drone's TLS files here "
                                                                   "(e.g. /etc/ddsmc/tls on the drone).")] = None,
) -> None:
    """Validate configs before a flight; prints `file: field: problem` lines, exit code 1 on any."""
    files = expand(files)
    reports = check_files(files, tls_dir)
    errors, warnings = swarm_findings(reports)
    findings = [f for r in reports for f in r.findings] + check_swarm(reports) + errors
    for r in reports:
        if r.ok:
            what = f"drone {r.plan.drone_id}" if r.plan is not None else "ground node" if r.kind == "ground" \
                else f"scenario {r.scenario.name!r}" if r.scenario is not None else r.kind
            typer.echo(f"ok    {r.source} ({what})")
    for f in warnings:
        typer.echo(f"warn  {f}", err=True)
    for f in findings:
        typer.echo(f"error {f}", err=True)
    if findings:
        typer.echo(f"{len(findings)} problem(s) in {len(files)} file(s)", err=True)
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to `app`."""
    app.add_typer(config_app, name="config")
