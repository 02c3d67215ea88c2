"""`ddsmc`: one command line for the whole product. Each subcommand is a few lines that wire pieces.

Subcommands live next to what they drive and register themselves here:
  experiment          agent/commands/experiment.py  (batch simulator, paper suite)
  agent, leader, demo agent/commands/flight.py      (the flight agent and the full-stack demo)
  sitl                sitl/cli.py                   (the MAVLink SITL stub launcher)
  config, certs       agent/commands/deploy.py      (field deployment)
  dashboard, replay   agent/commands/observe.py     (live Rerun dashboard, flight replay)
  chaos               agent/commands/chaos.py       (the fault catalogue in full-stack SITL)
  identify            agent/commands/identify.py    (fit a vehicle's velocity loop from a short flight)
"""

from __future__ import annotations

import typer

from agent.commands import chaos, deploy, experiment, flight, identify, observe

app = typer.Typer(no_args_is_help=True, add_completion=False,
                  help="ddsmc-swarm: quadrotor swarm formation flight with the DDSMC controller.")

for module in (experiment, flight, deploy, observe, chaos, identify):
    module.register(app)


@app.command("sitl")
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


def main() -> None:
    app()


if __name__ == "__main__":
    main()
