"""`ddsmc dashboard` (live Rerun view of a swarm) and `ddsmc replay` (flight logs: view, verify, report).

The report's figures and plots are the simulator's (sitl/flight_report.py): the command table hands
its writer in (`register(app, report=...)`), so this module never imports the simulator.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

ReportWriter = Callable[[Path, "Path | None", Any], dict[str, Any]]
"""write_report(flight_dir, report_dir or None, scenario or None) -> metrics (with "table", "report_dir")."""


def _scenario_layout(path: str | None) -> tuple[dict[int, Any], dict[int, list[int]]]:
    if path is None:
        return {}, {}
    from agent.scenario import load_scenario

    scn = load_scenario(path)
    return ({d.id: tuple(d.offset_m) for d in scn.drones}, {d.id: list(d.neighbours) for d in scn.drones})


def _dashboard_options(config: Path | None, scenario: str | None) -> dict[str, Any]:
    """DashboardOptions fields from the ground config (if any) and a formation file; exit 2 if invalid."""
    opts: dict[str, Any] = {}
    if config is not None:
        from agent.groundstation import ground_zenoh_fields, load_or_exit

        plan = load_or_exit(config)
        g, d = plan.config, plan.config.dashboard
        zf = ground_zenoh_fields(plan)
        opts.update(swarm=g.swarm, listen=zf["listen"], connect=zf["connect"], tls_dir=zf["tls_dir"], bind=d.bind,
                    advertise=d.advertise, web=d.web, web_port=d.web_port, grpc_port=d.grpc_port, save=d.save,
                    origin=g.origin.as_tuple())
        if plan.scenario is not None and scenario is None:
            scenario = str(Path(config).parent / str(g.scenario))
    offsets, graph = _scenario_layout(scenario)
    drone_ids: tuple[int, ...] = tuple(sorted(offsets))
    opts.update(offsets=offsets, graph=graph, drone_ids=drone_ids)
    return opts


def register(app: typer.Typer, report: ReportWriter | None = None) -> None:
    """Add `dashboard` and `replay` to `app`; `report` writes `replay --report` (none: the flag is refused)."""
    write_report = report

    @app.command("dashboard")
    def dashboard_cmd(
        config: Path | None = typer.Option(None, "--config", help="The ground node's config (ground.yaml): swarm, "
                                           "Zenoh endpoints, TLS directory, formation, web viewer; the "
                                           "options below override it."),
        swarm: str | None = typer.Option(None, "--swarm", help="Key prefix of the swarm (the agents' `swarm:`)."),
        connect: Annotated[list[str] | None, typer.Option("--connect", help="Zenoh endpoint to connect to.")] = None,
        listen: Annotated[list[str] | None, typer.Option("--listen", help="Zenoh endpoint to listen on.")] = None,
        tls_dir: str | None = typer.Option(None, "--tls-dir", help="ca.pem, ground.pem, ground-key.pem (tls/ "
                                           "endpoints: joins as `ground`)."),
        spawn: bool = typer.Option(False, "--spawn", help="Spawn a local Rerun viewer."),
        connect_grpc: str | None = typer.Option(None, "--connect-grpc", help="Stream to a running viewer's URL "
                                                "(rerun+http://HOST:9876/proxy)."),
        web: bool = typer.Option(False, "--web", help="Serve the Rerun web viewer."),
        bind: str | None = typer.Option(None, "--bind", help="Address the web viewer's data listens on "
                                        "(default 127.0.0.1; 0.0.0.0 or the field address for a tablet)."),
        advertise: str | None = typer.Option(None, "--advertise", help="Host name tablets reach this machine at."),
        web_port: int | None = typer.Option(None, "--web-port"),
        grpc_port: int | None = typer.Option(None, "--grpc-port"),
        save: str | None = typer.Option(None, "--save", help="Also (or only: headless) write FILE.rrd."),
        duration: float | None = typer.Option(None, "--duration", help="Stop after this many seconds."),
        flight_id: str | None = typer.Option(None, "--flight-id", help="Recording id (default: a new "
                                             "<swarm>-<UTC time> id)."),
        scenario: str | None = typer.Option(None, "--scenario", help="Offsets and graph until the leader sends them."),
    ) -> None:
        """Live dashboard: 3D swarm, per-drone time series and transitions, from the swarm's Zenoh keys."""
        from agent.io.log_format import new_flight_id
        from agent.observability.dashboard import DashboardOptions, run_dashboard, web_url

        opts = _dashboard_options(config, scenario)
        overrides = {"swarm": swarm, "listen": listen, "connect": connect, "tls_dir": tls_dir, "bind": bind,
                     "advertise": advertise, "web_port": web_port, "grpc_port": grpc_port, "save": save,
                     "connect_grpc": connect_grpc}
        opts.update({k: v for k, v in overrides.items() if v is not None})
        opts["web"] = opts.get("web", False) or web
        opts["spawn"] = spawn
        if not opts.get("swarm"):
            print("give --swarm NAME or --config ground.yaml", file=sys.stderr)
            raise typer.Exit(2)
        dopts = DashboardOptions(flight_id=flight_id or new_flight_id(opts["swarm"]), duration_s=duration, **opts)
        if not (dopts.spawn or dopts.connect_grpc or dopts.web or dopts.save):
            print("give at least one of --spawn, --connect-grpc URL, --web, --save FILE.rrd", file=sys.stderr)
            raise typer.Exit(2)
        if dopts.web:
            print(f"web viewer: {web_url(dopts)}", flush=True)
        try:
            dash = run_dashboard(dopts)
        except ValueError as exc:  # a TLS swarm without its formation, or TLS files Zenoh refuses
            print(f"dashboard: {exc}", file=sys.stderr)
            raise typer.Exit(2) from None
        print(f"{dash.received} samples ({dash.malformed} malformed, {dash.dropped} dropped)")

    @app.command("replay")
    def replay_cmd(
        flight_dir: Path = typer.Argument(..., help="FLIGHT_DIR with drone-<id>/replay-*.jsonl logs."),
        verify: bool = typer.Option(False, "--verify", help="Re-run each controller from its logged inputs."),
        report: bool = typer.Option(False, "--report", help="Write metrics.json, report.md and PNG plots."),
        report_dir: Path | None = typer.Option(None, "--report-dir", help="Default FLIGHT_DIR/report."),
        save: Path | None = typer.Option(None, "--save", help="Write the merged recording here (no viewer)."),
        screenshot: Path | None = typer.Option(None, "--screenshot", help="Render the merged recording to a PNG."),
        spawn: bool = typer.Option(False, "--spawn", help="Open the merged recording in a local viewer."),
        scenario: str | None = typer.Option(None, "--scenario", help="Events (gusts, changes) for the report."),
    ) -> None:
        """Merge all drones' logs onto one timeline (view/save/screenshot), verify, or report a flight."""
        from rich.console import Console
        from rich.table import Table

        from agent.observability import replay as rp

        console = Console()
        code = 0
        try:
            if verify:
                res = rp.verify_flight(flight_dir)
                tab = Table(title=f"replay --verify {flight_dir}")
                for c in ("drone", "steps", "verified", "resets", "mismatches", "max |diff|", "unverifiable", "first"):
                    tab.add_column(c)
                for i, r in res.items():
                    tab.add_row(str(i), str(r.steps), str(r.verified), str(r.resets), str(r.mismatches),
                                f"{r.max_abs_diff:.3g}", str(r.unverifiable), r.first_mismatch or "-")
                console.print(tab)
                for i, r in res.items():
                    for note in r.notes:
                        console.print(f"drone {i}: {note}")
                ok = all(r.ok for r in res.values())
                console.print("[green]bit-exact[/]" if ok else "[red]MISMATCH[/]: recomputed commands differ")
                code = code or (0 if ok else 1)
            if report:
                if write_report is None:
                    console.print("[red]--report: no report writer in this command table[/red]")
                    raise typer.Exit(2)
                scn = None
                if scenario:
                    from agent.scenario import load_scenario

                    scn = load_scenario(scenario)
                m = write_report(flight_dir, report_dir, scn)
                console.print(m["table"])
                console.print(f"wrote {m['report_dir']}")
            plain = not (verify or report or save is not None or screenshot is not None)
            if spawn or plain or save is not None or screenshot is not None:
                out = save or flight_dir / "merged.rrd"
                # Plain `ddsmc replay DIR` opens a viewer; with --save/--screenshot it stays headless.
                rp.build_recording(flight_dir, out, spawn=spawn or plain)
                console.print(f"merged recording: {out}")
                if screenshot is not None:
                    window = rp.formation_window(rp.load_flight(flight_dir))
                    rp.screenshot(out, screenshot, at=None if window is None else window[1] - rp.FRAME_PAD_S)
                    console.print(f"screenshot: {screenshot}")
        except rp.ReplayError as exc:
            console.print(f"[red]{exc}[/red]")
            raise typer.Exit(2) from None
        raise typer.Exit(code)
