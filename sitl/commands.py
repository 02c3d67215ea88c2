"""The `ddsmc` commands that run the simulator: sitl, demo, chaos, experiment, identify.

Registered by the command table (agent/cli.py), the only place that knows both packages: the agent
never imports the simulator, the simulator builds on the agent (docs/decisions/0001).
Each command is a few lines that parse options and call the module that does the work.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import typer

from agent.control.factory import CONTROLLER_TYPES


def _logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def register(app: typer.Typer) -> None:
    """Add the simulation commands to `app`."""
    app.command("sitl")(sitl_cmd)
    app.command("demo")(demo_cmd)
    app.command("chaos")(chaos_cmd)
    app.command("experiment")(experiment_cmd)
    app.command("identify")(identify_cmd)


def flight_report(flight_dir: Path, report_dir: Path | None, scenario: Any) -> dict[str, Any]:
    """`ddsmc replay --report`'s writer (sitl/flight_report.py), imported when used: matplotlib is slow."""
    from sitl.flight_report import write_report

    return write_report(flight_dir, report_dir, scenario)


def sitl_cmd(
    count: int = typer.Option(3, "--count", "-n", min=1, max=64, help="Number of vehicles."),
    base_port: int = typer.Option(14540, "--base-port", help="Vehicle i sends MAVLink to 127.0.0.1:P+i-1."),
    scenario: str | None = typer.Option(None, "--scenario", help="Take vehicle starts, plant and wind from FILE."),
    seed: int = typer.Option(1, "--seed", help="Wind and noise seed."),
    physics_hz: float = typer.Option(200.0, "--physics-hz", help="Physics rate (>= 200 Hz)."),
    control_port: int | None = typer.Option(None, "--control-port", help="UDP port for the fault control channel."),
    stream_phases: str = typer.Option("random", "--stream-phases",
                                      help="random: each vehicle's telemetry on its own phase, as independent "
                                           "autopilots; aligned: all in the same physics step."),
) -> None:
    """Run N PX4-like MAVLink SITL vehicles in one process (Ctrl-C to stop)."""
    from sitl.cli import sitl_command

    raise typer.Exit(sitl_command(count=count, base_port=base_port, scenario=scenario, seed=seed,
                                  physics_hz=physics_hz, control_port=control_port, stream_phases=stream_phases))


def demo_cmd(
    drones: int = typer.Option(5, "--drones", "-n", min=1, max=32, help="Number of drones."),
    scenario: str | None = typer.Option(None, "--scenario", help="Default: configs/experiments/paper-gust-7.yaml"),
    out: str = typer.Option("out/demo", "--out", help="Output directory (metrics.json, logs, configs)."),
    duration: float | None = typer.Option(None, "--duration", help="Shorten the formation flight (s)."),
    no_batch: bool = typer.Option(False, "--no-batch", help="Skip the batch-simulator comparison."),
    tls: bool = typer.Option(False, "--tls", help="Zenoh over mutual TLS with the swarm ACL (certificates "
                             "made into OUT/tls, as `ddsmc certs` makes them)."),
    px4: Path | None = typer.Option(None, "--px4", help="Fly N real PX4 SITL (SIH) instances from this PX4 build "
                                    "folder instead of the stub (calm air; judged on SIH's ground truth)."),
    log_level: str = typer.Option("warning", "--log-level"),
) -> None:
    """Full stack: N SITL vehicles (or PX4 SITL), N agent processes, the leader; prints the error table."""
    from sitl.demo import run_demo

    _logging(log_level)
    res = run_demo(drones=drones, scenario=scenario, out=out, duration_s=duration, batch=not no_batch, tls=tls,
                   px4=px4)
    raise typer.Exit(0 if res.ok else 1)


def chaos_cmd(
    only: list[str] | None = typer.Option(None, "--only", help="Run only this fault (name, or a unique "
                                                                "case-insensitive part of it); repeatable."),
    out: Path = typer.Option(Path("out/chaos"), "--out", help="One sub-directory per fault."),
    fast: bool = typer.Option(False, "--fast", help="The CI programme: 4 faults in one 3-drone flight."),
    list_: bool = typer.Option(False, "--list", help="List the faults and exit."),
) -> None:
    """Run each fault of the catalogue as a full-stack SITL flight; exit 1 if any row fails."""
    from sitl.chaos.catalogue import catalogue, ci_programme
    from sitl.chaos.plan import FaultResult, print_results
    from sitl.chaos.runner import ChaosFlight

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
    print_results(results)
    (out / "table.json").parent.mkdir(parents=True, exist_ok=True)
    (out / "table.json").write_text(json.dumps([r.row() for r in results], indent=2, default=str))
    skipped = [r for r in results if r.skipped]
    typer.echo(f"{sum(r.passed for r in results)}/{len(results)} passed"
               f"{f', {len(skipped)} skipped (not passed)' if skipped else ''} in {time.monotonic() - t0:.0f} s")
    if not all(r.passed or r.skipped for r in results):
        raise typer.Exit(1)


def experiment_cmd(
    scenario: Path | None = typer.Argument(None, help="Scenario YAML (omit with --paper)."),
    out: Path = typer.Option(Path("out/experiment"), "--out", "-o", help="Output folder."),
    controller: str | None = typer.Option(None, "--controller", "-c",
                                          help=f"Override the scenario's controller: {'|'.join(CONTROLLER_TYPES)}."),
    paper: bool = typer.Option(False, "--paper", help="Run the whole paper suite and write report.md."),
    suite_dir: Path = typer.Option(Path("configs/experiments"), "--suite", help="Where the suite lives."),
    quick: bool = typer.Option(False, "--quick", help="Paper suite with 2 seeds and a reduced sweep."),
) -> None:
    """Fly a scenario (all its seeds) in the batch simulator; write metrics.json and PNG plots."""
    from rich.console import Console

    from sitl.experiment import run_scenario
    from sitl.paper_suite import run_paper_suite
    from sitl.scenario import ScenarioError, load_scenario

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
                                                           "peak_gust_error_m", "reconverge_time_s", "diverged")}))
    console.print(f"wrote {out / 'metrics.json'} and plots in {out}")
    raise typer.Exit(1 if metrics["diverged"] else 0)


def identify_cmd(
    url: str = typer.Argument(..., help="MAVSDK URL of the vehicle, e.g. udpin://0.0.0.0:14540."),
    out: Path = typer.Option(Path("out/identify.json"), "--out", help="Recorded samples and the fit (JSON)."),
    altitude_m: float = typer.Option(8.0, "--altitude", min=3.0, help="Takeoff altitude above home (m)."),
    truth_port: int | None = typer.Option(None, "--truth-port",
                                          help="PX4 SITL (SIH) only: its ground-truth link, 19410 + instance; "
                                               "also fits the estimate-error model."),
) -> None:
    """Fly the identification schedule (steps on both horizontal axes, a multisine, vertical steps;
    76 s, up to 3 m/s) and fit the airframe under PX4's velocity controller.

    Prints the plant keys to paste into a scenario's `plant:` block (and, with --truth-port, its
    `estimate:` block); tune gains on it with `python -m sitl.tuning` (docs/controller.md).
    """
    from rich.console import Console

    from sitl.identify_flight import identify

    fit, est, rec = identify(url, out, altitude_m, truth_port)
    c = Console()
    c.print(f"{len(rec.t_sp)} setpoints, {len(rec.t_v)} velocity samples; residual {fit.rms_mps:.3f} m/s "
            f"horizontal, {fit.rms_vertical_mps:.3f} m/s vertical (PX4's default airframe: "
            f"{fit.rms_start_mps:.3f} m/s)")
    c.print("plant: {" + ", ".join(f"{k}: {v}" for k, v in fit.as_dict().items()) + "}")
    if est is not None:
        c.print(f"estimate: {{velocity_sigma_mps: {list(est.velocity_sigma_mps)}, velocity_time_s: "
                f"{est.velocity_time_s}, position_from_velocity: {list(est.position_from_velocity)}, "
                f"position_pullback_s: {est.position_pullback_s}, position_sigma_m: {list(est.position_sigma_m)}, "
                f"position_time_s: {est.position_time_s}}}")
    c.print(f"samples and fit: {out}")
