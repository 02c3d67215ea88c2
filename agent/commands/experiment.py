"""`ddsmc experiment`: batch-simulate one scenario, or the whole paper suite (`--paper`)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from agent.control.factory import CONTROLLER_TYPES


def register(app: typer.Typer) -> None:
    @app.command("experiment")
    def experiment(
        scenario: Path | None = typer.Argument(None, help="Scenario YAML (omit with --paper)."),
        out: Path = typer.Option(Path("out/experiment"), "--out", "-o", help="Output folder."),
        controller: str | None = typer.Option(
            None, "--controller", "-c", help=f"Override the scenario's controller: {'|'.join(CONTROLLER_TYPES)}."),
        paper: bool = typer.Option(False, "--paper", help="Run the whole paper suite and write report.md."),
        suite_dir: Path = typer.Option(Path("configs/experiments"), "--suite", help="Where the suite lives."),
        quick: bool = typer.Option(False, "--quick", help="Paper suite with 2 seeds and a reduced sweep."),
    ) -> None:
        """Fly a scenario (all its seeds) in the batch simulator; write metrics.json and PNG plots."""
        from rich.console import Console

        from agent.scenario import ScenarioError, load_scenario
        from sitl.experiment import run_paper_suite, run_scenario

        console = Console()
        if paper:
            report = run_paper_suite(suite_dir, out, console=console, quick=quick)
            console.print(report.markdown)
            console.print(f"\n[bold]report:[/bold] {report.path}")
            raise typer.Exit(0 if report.passed else 1)
        if scenario is None:
            console.print("[red]give a SCENARIO file or --paper[/red]")
            raise typer.Exit(2)
        if controller is not None and controller not in CONTROLLER_TYPES:
            console.print(f"[red]--controller must be one of {CONTROLLER_TYPES}[/red]")
            raise typer.Exit(2)
        try:
            sc = load_scenario(scenario)
        except ScenarioError as exc:
            console.print(f"[red]{exc}[/red]")
            raise typer.Exit(2) from None
        metrics = run_scenario(sc, out, controller=controller, console=console)
        console.print_json(json.dumps({k: metrics[k] for k in ("error_at_s", "settle_time_s", "steady_error_m",
                                                               "peak_gust_error_m", "reconverge_time_s",
                                                               "diverged")}))
        console.print(f"wrote {out / 'metrics.json'} and plots in {out}")
        raise typer.Exit(1 if metrics["diverged"] else 0)
