"""`ddsmc agent`, `ddsmc leader`: thin wrappers over agent.app and agent.leader."""

from __future__ import annotations

import asyncio
import logging
import signal
import sys
import time
from typing import Annotated

import typer


def _logging(level: str) -> None:
    from agent.io.journal_log import configure_logging
    from agent.version import version

    configure_logging(level)  # `<N>` priorities under systemd's journal, plain lines elsewhere
    logging.getLogger("ddsmc").info("ddsmc %s", version())  # which build wrote this journal


def register(app: typer.Typer) -> None:
    @app.command("agent")
    def agent_cmd(
        config: str = typer.Option(..., "--config", "-c", help="Drone config (configs/drone-N.yaml)."),
        stats: str | None = typer.Option(None, "--stats", help="Write loop/latency statistics (JSON) at exit."),
        flight_id: str | None = typer.Option(None, "--flight-id", help="This flight's id: its log folder "
                                             "(flight_log.dir/flights/ID); default a new <swarm>-<UTC time> id."),
        log_level: str = typer.Option("info", "--log-level"),
        profile: str | None = typer.Option(None, "--profile", help="cProfile the event-loop thread; stats to FILE "
                                           "at exit (a directory: FILE/agent-<id>.prof). For development."),
        chaos_file: str | None = typer.Option(None, "--chaos-file", hidden=True,
                                              help="Fault injection for `ddsmc chaos` (loopback endpoints only)."),
    ) -> None:
        """Fly one drone: MAVSDK to its autopilot, Zenoh to its neighbours, formation control."""
        from agent.app import run_agent
        from agent.config import ConfigError, load_config

        _logging(log_level)
        try:
            plan = load_config(config)
        except ConfigError as exc:
            print(f"{exc}\nrefusing to connect or arm with an invalid config", file=sys.stderr)
            raise typer.Exit(2) from None
        from agent.io.notify import SystemdNotifier

        # Under systemd (Type=notify) READY/WATCHDOG/STATUS/STOPPING go to NOTIFY_SOCKET; elsewhere a no-op.
        main = run_agent(plan, notifier=SystemdNotifier(), stats_path=stats, flight_id=flight_id,
                         chaos_file=chaos_file)
        if not profile:
            raise typer.Exit(asyncio.run(main))
        import cProfile
        from pathlib import Path

        out = Path(profile)
        if out.is_dir():
            out = out / f"agent-{plan.drone_id}.prof"
        prof = cProfile.Profile(time.thread_time)  # CPU, not wall: what the agent costs the board
        try:
            code = prof.runcall(asyncio.run, main)
        finally:
            prof.dump_stats(str(out))
        raise typer.Exit(code)

    @app.command("leader")
    def leader_cmd(
        scenario: str = typer.Option(..., "--scenario", help="Scenario file (trajectory, formation)."),
        swarm: str = typer.Option("demo", "--swarm", help="Key prefix of the swarm."),
        listen: Annotated[list[str] | None, typer.Option("--listen", help="Zenoh listen endpoint.")] = None,
        connect: Annotated[list[str] | None, typer.Option("--connect", help="Zenoh connect endpoint.")] = None,
        duration: float | None = typer.Option(None, "--duration", help="Seconds of formation flight."),
        flight_id: str | None = typer.Option(None, "--flight-id", help="This mission's id, handed to every drone "
                                             "for its log folder (default a new <swarm>-<UTC time> id)."),
        log_level: str = typer.Option("info", "--log-level"),
    ) -> None:
        """Virtual leader: TAKEOFF, START when all hover, trajectory + formation offsets, LAND."""
        from agent.config import ConfigError, ZenohSpec, zenoh_errors
        from agent.leader import run_leader
        from agent.scenario import ScenarioError, load_scenario

        _logging(log_level)
        try:
            scn = load_scenario(scenario)
        except ScenarioError as exc:
            print(exc, file=sys.stderr)
            raise typer.Exit(2) from None
        spec = ZenohSpec(listen=listen or ["tcp/127.0.0.1:7450"], connect=connect or [])
        errs = zenoh_errors(spec)
        if errs:
            print(ConfigError("leader", errs), file=sys.stderr)
            raise typer.Exit(2)
        from agent.io.realtime import freeze_startup_objects

        freeze_startup_objects()  # as the agent: the 50 Hz publisher must not stall in a full GC
        from agent.io.notify import SystemdNotifier

        async def lead() -> dict[str, object]:
            # SIGTERM/SIGINT stop the leader through its own path: it sends LAND before exiting.
            stop = asyncio.Event()
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, stop.set)
            return await run_leader(scn, swarm, spec, duration_s=duration, stop=stop, notifier=SystemdNotifier(),
                                    flight_id=flight_id)

        summary = asyncio.run(lead())
        print(summary)
        if summary.get("refused"):
            print(f"leader refused: {summary['refused']}", file=sys.stderr)
        raise typer.Exit(0 if summary["landed"] else 1)
