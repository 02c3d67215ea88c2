"""`ddsmc preflight --config drone-N.yaml`: the vehicle's PX4 parameters, battery, GPS, EKF and clock against
the drone's config (agent/px4_preflight.py), as a table; exit 1 on a blocking finding, 2 if it cannot look."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("preflight")
    def preflight_cmd(
        config: Path = typer.Option(..., "--config", "-c", help="The drone's config (its MAVLink URL, limits)."),
        url: str | None = typer.Option(None, "--url", help="Autopilot URL instead of the config's mavlink.url."),
        timeout: float = typer.Option(20.0, "--timeout", help="Seconds to wait for the autopilot."),
    ) -> None:
        """Check the autopilot before a flight (run it before starting the agent: it needs the link)."""
        from rich.console import Console
        from rich.table import Table

        from agent.config import ConfigError, load_config
        from agent.io.px4_probe import ProbeError, probe
        from agent.px4_preflight import evaluate
        from agent.version import version

        try:
            plan = load_config(config)
        except ConfigError as exc:
            print(exc, file=sys.stderr)
            raise typer.Exit(2) from None
        try:
            snap = asyncio.run(probe(url or plan.config.mavlink.url, connect_timeout_s=timeout))
        except ProbeError as exc:
            print(f"preflight: {exc}", file=sys.stderr)
            raise typer.Exit(2) from None
        rows = evaluate(snap, plan, version())
        tab = Table(title=f"preflight drone {plan.drone_id} ({url or plan.config.mavlink.url})")
        for c in ("check", "value", "expected", "result"):
            tab.add_column(c)
        colour = {"ok": "green", "warn": "yellow", "block": "red"}
        for r in rows:
            tab.add_row(r.check, r.value, r.expected, f"[{colour[r.level]}]{r.level.upper()}[/]")
        Console(width=160).print(tab)
        blocking = [r.check for r in rows if r.blocking]
        if blocking:
            print(f"preflight: {len(blocking)} blocking: {', '.join(blocking)}", file=sys.stderr)
            raise typer.Exit(1)
        print("preflight: ready", flush=True)
