"""`ddsmc`: one command line for the whole product. Each subcommand is a few lines that wire pieces.

This table is the one module that knows both packages (the composition root): the agent never
imports the simulator, the simulator builds on the agent, and the simulation commands come from
sitl/commands.py.

  agent, leader                agent/commands/flight.py   (the flight agent, the virtual leader)
  config check                 agent/commands/deploy.py   (the preflight checks of agent/preflight.py)
  preflight                    agent/commands/preflight.py (the vehicle's PX4 parameters, battery, GPS, clock)
  swarm land|hold|start|status agent/commands/swarm.py    (ground commands, as the `ground` identity)
  certs                        agent/commands/certs.py    (the swarm CA and node certificates)
  router                       agent/commands/router.py   (one host's Zenoh router, a routed swarm)
  dashboard, replay            agent/commands/observe.py  (live Rerun dashboard, flight replay)
  logs collect                 agent/commands/logs.py     (every drone's logs of a flight, over Zenoh)
  swarm formation              agent/commands/formation.py (ask the leader for a formation change)
  sitl, demo, chaos,           sitl/commands.py           (the SITL stub, the full-stack demo, the fault
  experiment, identify                                     catalogue, the batch simulator, plant fits)
"""

from __future__ import annotations

import typer

import sitl.commands
from agent.commands import certs, deploy, flight, formation, logs, observe, preflight, router, swarm

app = typer.Typer(no_args_is_help=True, add_completion=False,
                  help="ddsmc-swarm: quadrotor swarm formation flight with the DDSMC controller.")


def _print_version(value: bool) -> None:
    if value:
        from agent.version import version

        typer.echo(f"ddsmc {version()}")
        raise typer.Exit()


@app.callback()
def _root(show_version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                             help="Print this build's version and exit.")) -> None:
    """ddsmc-swarm: quadrotor swarm formation flight with the DDSMC controller."""

flight.register(app)
deploy.register(app)
preflight.register(app)
logs.register(app)
certs.register(app)
router.register(app)
observe.register(app, report=sitl.commands.flight_report)
sitl.commands.register(app)
swarm_app = typer.Typer(no_args_is_help=True, help="Requests to a flying swarm, through its leader.")
formation.register(swarm_app)
swarm.register(swarm_app)
app.add_typer(swarm_app, name="swarm")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
