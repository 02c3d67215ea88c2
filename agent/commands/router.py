"""`ddsmc router --config router.yaml`: one host's Zenoh router, for a swarm spread over hosts.

No zenohd ships with the Python package: the router is a Zenoh session in router mode in this process,
configured from agent/io/zenoh_routing.py (listen, the other hosts' routers, with TLS the per-hop ACL).
It serves until SIGTERM/SIGINT. Under systemd (deploy/systemd/ddsmc-router.service, Type=notify) it says
READY=1 once its session is open and pings the watchdog from its wait loop; an invalid config exits 2.
"""

from __future__ import annotations

import json
import signal
import threading
from pathlib import Path

import typer


def serve(config: Path, ready: Path | None = None) -> None:
    import zenoh
    from pydantic import ValidationError

    from agent.io.notify import SystemdNotifier
    from agent.io.zenoh_routing import load_router_config, router_settings

    try:
        cfg = load_router_config(config)
    except (OSError, ValueError, ValidationError) as exc:
        typer.echo(f"{config}: invalid router config: {exc}", err=True)
        raise typer.Exit(2) from None
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    notifier = SystemdNotifier()
    every_s = min(0.5, notifier.min_ping_interval_s())
    with zenoh.open(zenoh.Config.from_json5(json.dumps(router_settings(cfg)))) as session:
        text = (f"router {cfg.host} of swarm {cfg.swarm}: zid {session.info.zid()}, listening on "
                f"{', '.join(cfg.listen)}, linked to {', '.join(cfg.connect) or 'no other router'}")
        typer.echo(text, err=True)
        if ready is not None:
            ready.write_text(str(session.info.zid()))
        notifier.ready(text)
        while not stop.wait(every_s):
            notifier.watchdog()
        notifier.stopping()


def register(app: typer.Typer) -> None:
    @app.command("router")
    def router_cmd(
        config: Path = typer.Option(..., "--config", help="The host router's YAML (agent/io/zenoh_routing.py)."),
        ready: Path | None = typer.Option(None, "--ready-file", help="Written with the router's zid once it "
                                                                     "listens (for harnesses)."),
    ) -> None:
        """Run this host's Zenoh router until SIGTERM (agents on the host are its clients)."""
        serve(config, ready)
