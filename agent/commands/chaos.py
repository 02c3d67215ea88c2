"""`ddsmc chaos [--only NAME]`: the fault catalogue, each fault a full-stack SITL flight, as a table."""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import typer

from agent.chaos.catalogue import catalogue, ci_programme
from agent.chaos.runner import MIN_SEPARATION_M, ChaosFlight, FaultResult


def _f(v: float | None, unit: str = "") -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.2f}{unit}"


def print_table(results: list[FaultResult]) -> None:
    from rich.console import Console
    from rich.table import Table

    tab = Table(title=f"fault catalogue (min separation {MIN_SEPARATION_M:.1f} m, stale setpoint <= COM_OF_LOSS_T)",
                show_lines=True)
    for col in ("fault", "expected", "observed", "detect (s)", "safe (s)", "healthy err mean/max (m)",
                "min sep (m)", "max sp age (s)", "result"):
        tab.add_column(col, overflow="fold")
    for r in results:
        tab.add_row(r.name, r.expected, r.observed, _f(r.detect_s), _f(r.safe_s),
                    f"{_f(r.healthy_error_mean_m)} / {_f(r.healthy_error_max_m)}", _f(r.min_separation_m),
                    _f(r.max_stale_setpoint_s),
                    "[green]pass[/]" if r.passed else f"[red]FAIL[/]: {'; '.join(r.reasons)}")
    Console(width=220).print(tab)


def register(app: typer.Typer) -> None:
    @app.command("chaos")
    def chaos_cmd(
        only: list[str] | None = typer.Option(None, "--only", help="Run only this fault (name, or a unique "
                                                                    "case-insensitive part of it); repeatable."),
        out: Path = typer.Option(Path("out/chaos"), "--out", help="One sub-directory per fault."),
        fast: bool = typer.Option(False, "--fast", help="The CI programme: 4 faults in one 3-drone flight."),
        list_: bool = typer.Option(False, "--list", help="List the faults and exit."),
    ) -> None:
        """Run each fault of the catalogue as a full-stack SITL flight; exit 1 if any row fails."""
        logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
        faults = catalogue()
        if list_:
            for f in faults:
                typer.echo(f"{f.name}: {f.expected}")
            return
        results: list[FaultResult] = []
        t0 = time.monotonic()
        if fast:
            results, _ = ChaosFlight(ci_programme(), drones=3, out=out / "fast").run()
        else:
            if only:
                picked = [f for f in faults if any(o.lower() == f.name.lower() or o.lower() in f.name.lower()
                                                   for o in only)]
                if not picked:
                    raise typer.BadParameter(f"no fault matches {only}; see --list")
                faults = picked
            for f in faults:
                slug = "".join(c if c.isalnum() else "-" for c in f.name.lower()).strip("-")
                typer.echo(f"-- {f.name}")
                res, _ = ChaosFlight([f], drones=5, out=out / slug).run()
                results += res
        print_table(results)
        (out / "table.json").parent.mkdir(parents=True, exist_ok=True)
        (out / "table.json").write_text(json.dumps([r.row() for r in results], indent=2, default=str))
        typer.echo(f"{sum(r.passed for r in results)}/{len(results)} passed in {time.monotonic() - t0:.0f} s")
        if not all(r.passed for r in results):
            raise typer.Exit(1)
