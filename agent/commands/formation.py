"""`ddsmc swarm formation NAME | --scale S`: ask the leader for a formation change in flight.

The tool never commands the drones itself: it puts a FORMATION request on
`<swarm>/operator/formation` (agent/io/keys.py); the leader validates it (every drone named, the
graph still a spanning tree, no two slots closer than the guard's minimum plus margin anywhere
along the transition: agent/control/transition.py) and flies it from ACTIVATION_S after accepting,
blended over the transition. The tool then waits until the leader's own FORMATION commands carry
the requested table (the transition is complete) and says so; a refused request is explained in
the leader's log.

    ddsmc swarm formation wide --scenario configs/swarm-demo.yaml --swarm demo --connect tcp/127.0.0.1:7450
    ddsmc swarm formation --scale 1.5 --scenario ... --swarm ... --connect ...
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from pathlib import Path

import typer

from agent.config import ZenohSpec
from agent.io.keys import command_key, formation_request_key
from agent.io.messages import CommandKind, CommandMsg, CommandSender, new_epoch
from agent.io.zenoh_bus import NodeIdentity, ZenohBus
from agent.io.zenoh_security import DEFAULT_TLS_DIR, GROUND_CN
from agent.scenario import ScenarioError, load_scenario

REQUEST_REPEAT_S = 0.2
REQUEST_FOR_S = 1.5
"""Puts in the first ~0.5 s after a session opens may be lost (routes not up): repeat for a while."""


def same_table(a: dict[int, tuple[float, float, float]], b: dict[int, tuple[float, float, float]]) -> bool:
    return set(a) == set(b) and all(math.isclose(a[i][n], b[i][n], abs_tol=1e-9) for i in a for n in range(3))


async def request_formation(swarm: str, zenoh: ZenohSpec, offsets: dict[int, tuple[float, float, float]],
                            wait_s: float, identity: NodeIdentity | None = None) -> bool:
    """Put the request, then wait for the leader to command exactly that table; True once it does.

    On a TLS swarm `identity` is the ground station's (CN `ground`): the swarm's ACL lets only it put
    formation requests (agent/io/zenoh_security.py operator_grant)."""
    loop = asyncio.get_running_loop()
    reached = asyncio.Event()

    def on_command(msg: CommandMsg, _t: float) -> None:
        if msg.kind is CommandKind.FORMATION and same_table(msg.offsets_dict(), offsets):
            reached.set()

    seq = time.time_ns() // 1_000_000 % 2**32
    msg = CommandMsg(seq, time.time(), CommandKind.FORMATION, tuple(sorted(offsets.items())), epoch=new_epoch(),
                     sender=CommandSender.GROUND)
    with ZenohBus(zenoh, loop, identity) as bus:
        bus.subscribe(command_key(swarm), on_command, accept=lambda m: isinstance(m, CommandMsg), queue=True)
        t0 = time.monotonic()
        while time.monotonic() - t0 < wait_s and not reached.is_set():
            if time.monotonic() - t0 < REQUEST_FOR_S:
                bus.publish(formation_request_key(swarm), msg)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(reached.wait(), REQUEST_REPEAT_S)
    return reached.is_set()


def register(swarm_app: typer.Typer) -> None:
    @swarm_app.command("formation")
    def formation_cmd(
        name: str | None = typer.Argument(None, help="A formation named under `formations:` in the scenario "
                                                      "(omit: the configured offsets)."),
        scale: float = typer.Option(1.0, "--scale", help="Scale the offsets by S (about the leader).", min=0.05),
        scenario: Path = typer.Option(..., "--scenario", help="The swarm's scenario file (offsets, formations)."),
        swarm: str = typer.Option(..., "--swarm", help="The swarm's name (its Zenoh key prefix)."),
        connect: list[str] = typer.Option(..., "--connect", help="Zenoh endpoint of the leader or a router."),
        wait: float = typer.Option(8.0, "--wait", help="Seconds to wait for the leader to fly the change."),
        tls_dir: Path = typer.Option(DEFAULT_TLS_DIR, "--tls-dir", help="The ground station's ca.pem, ground.pem "
                                     "and ground-key.pem (used with tls/ endpoints)."),
    ) -> None:
        """Ask the leader to fly another formation (or a scaled one); exit 1 unless it does within --wait."""
        try:
            scn = load_scenario(scenario)
            offsets = scn.formation_offsets(name, scale)
        except (ScenarioError, KeyError) as exc:
            raise typer.BadParameter(str(exc)) from None
        identity = NodeIdentity(swarm, GROUND_CN, tuple(scn.ids))
        ok = asyncio.run(request_formation(swarm, ZenohSpec(connect=connect, tls_dir=str(tls_dir)), offsets, wait,
                                           identity))
        what = f"{name or 'configured'} formation x {scale:g}"
        if ok:
            typer.echo(f"{what}: flown (the leader commands it)")
            return
        typer.echo(f"{what}: not flown within {wait:.0f} s (refused, see the leader's log, or no leader at "
                   f"{', '.join(connect)})", err=True)
        raise typer.Exit(1)
