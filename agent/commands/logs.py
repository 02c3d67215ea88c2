"""`ddsmc logs collect`: pull every drone's folder of one flight over Zenoh (as the `ground` identity) into a
folder `ddsmc replay` reads (agent/io/flight_logs_zenoh.py serves them on each agent)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

logs_app = typer.Typer(no_args_is_help=True, add_completion=False, help="Flight logs of the swarm.")


@logs_app.command("collect")
def collect_cmd(
    flight: str = typer.Option(..., "--flight", help="The flight id (the leader prints it; the folder name)."),
    out: Path = typer.Option(..., "--out", help="Folder to write drone-<id>/ into (replay it with ddsmc replay)."),
    config: Path | None = typer.Option(None, "--config", help="The ground node's config (swarm, endpoints, TLS)."),
    swarm: str | None = typer.Option(None, "--swarm", help="Key prefix (default: the ground config's)."),
    connect: Annotated[list[str] | None, typer.Option("--connect", help="Zenoh endpoint to dial.")] = None,
    tls_dir: str | None = typer.Option(None, "--tls-dir", help="ground.pem, ground-key.pem, ca.pem (tls/ endpoints)."),
    scenario: str | None = typer.Option(None, "--scenario", help="The formation (drone ids for the TLS ACL)."),
    expect: int | None = typer.Option(None, "--expect", help="Fail (exit 1) unless this many drones answered "
                                      "(default: every drone of the formation, when it is known)."),
    timeout: float = typer.Option(15.0, "--timeout", help="Seconds to wait for the drones' answers."),
) -> None:
    """Fetch each drone's flight folder of FLIGHT into OUT (exit 1 if none, or fewer than --expect, answered)."""
    import time

    import zenoh

    from agent.config import ZenohSpec
    from agent.io.flight_logs_zenoh import QUERY_ROUND_S, collect
    from agent.io.zenoh_bus import NodeIdentity, zenoh_config
    from agent.io.zenoh_security import GROUND_CN

    spec_kw: dict[str, object] = {}
    ids: tuple[int, ...] = ()
    if config is not None:
        from agent.groundstation import ground_zenoh_fields, load_or_exit

        plan = load_or_exit(config)
        swarm = swarm or plan.config.swarm
        spec_kw = ground_zenoh_fields(plan)
        spec_kw["listen"] = []  # the dashboard holds the ground's listen port; the drones are all up by now
        ids = plan.drone_ids
    if connect:
        spec_kw["connect"] = connect
    if tls_dir:
        spec_kw["tls_dir"] = tls_dir
    if scenario:
        from agent.scenario import load_scenario

        ids = tuple(load_scenario(scenario).ids)
    if not swarm:
        print("give --swarm NAME or --config ground.yaml", file=sys.stderr)
        raise typer.Exit(2)
    expect = expect if expect is not None else (len(ids) or None)
    spec = ZenohSpec(**spec_kw)
    identity = NodeIdentity(swarm, GROUND_CN, ids) if ids else None
    got: dict[int, list[str]] = {}
    deadline = time.monotonic() + timeout
    while True:
        # One round per session: in about one session in six a drone's log queryable never reached it
        # (its link up), for as long as that session lived; a new session had it (docs/decisions/0124).
        with zenoh.open(zenoh_config(spec, identity)) as session:
            time.sleep(1.0)  # links and routes come up (library facts: ~0.5 s)
            collect(session, swarm, flight, out, timeout_s=min(QUERY_ROUND_S, max(0.1, deadline - time.monotonic())),
                    expect=None, drones=ids, got=got,
                    on_file=lambda d, name, n: print(f"drone {d}: {name} ({n} bytes)", flush=True))
        if expect is None or len(got) >= expect or time.monotonic() >= deadline:
            break
    print(f"{sum(len(v) for v in got.values())} files from drones {sorted(got)} into {out}")
    if not got or (expect is not None and len(got) < expect):
        print(f"logs collect: {len(got)} drone(s) answered" + (f", expected {expect}" if expect else ""),
              file=sys.stderr)
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.add_typer(logs_app, name="logs")
