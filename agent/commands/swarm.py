"""`ddsmc swarm land|hold|start|status [--drone N]`: the ground station's commands, as the `ground` identity.

A command is a level (agent/runtime/core.py, on_command): it is published every REPEAT_S for
`--repeat` seconds with this process's epoch, so a lost packet costs nothing and a restarted
leader's counter cannot hide it. Meanwhile every drone's state is heard, and the tool prints what
each drone did with the command (its phase before and after) and exits 1 if a targeted drone did
not reach the phase the command asks for. `status` only listens. On an mTLS swarm the tool's
certificate is `ground` (ddsmc certs), which the swarm's ACL allows to command.

`GroundSession` is the pure part (what to send, what each drone did); the CLI wires Zenoh to it.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Annotated

import typer

from agent.runtime.types import CommandKind, CommandMsg, CommandSender, Phase, StateMsg

REPEAT_S = 0.25
ROUTES_UP_S = 0.6
"""Zenoh may drop what is put in the first ~0.5 s after open() (docs: library-facts)."""

EXPECTED: dict[CommandKind, frozenset[Phase]] = {
    CommandKind.LAND: frozenset({Phase.LANDING, Phase.LANDED}),
    CommandKind.HOLD: frozenset({Phase.HOLD, Phase.LANDING, Phase.LANDED, Phase.READY}),
    CommandKind.START: frozenset({Phase.FORMATION}),
}
"""Phases that show a drone acted on each command (a drone on the ground has nothing to hold)."""


@dataclass
class GroundSession:
    """What the ground tool sends and what it heard back; clock and wall time passed in."""

    kind: CommandKind | None
    """None: status only."""
    epoch: int
    target: int = 0
    seq: int = 0
    before: dict[int, Phase] = field(default_factory=dict)
    """Each drone's phase when the first command went out."""
    latest: dict[int, StateMsg] = field(default_factory=dict)
    heard_t: dict[int, float] = field(default_factory=dict)
    acted_t: dict[int, float] = field(default_factory=dict)
    """When each targeted drone was first heard in an EXPECTED phase (monotonic)."""
    sent_t: float | None = None

    def on_state(self, msg: StateMsg, now: float) -> None:
        self.latest[msg.drone_id] = msg
        self.heard_t[msg.drone_id] = now
        if self.sent_t is not None and self.kind in EXPECTED and self._targeted(msg.drone_id) \
                and msg.flight_state in EXPECTED[self.kind]:
            self.acted_t.setdefault(msg.drone_id, now)

    def _targeted(self, drone_id: int) -> bool:
        return self.target in (0, drone_id)

    def command(self, now: float, wall: float) -> CommandMsg | None:
        if self.kind is None:
            return None
        if self.sent_t is None:
            self.sent_t = now
            self.before = {i: m.flight_state for i, m in self.latest.items()}
        self.seq += 1
        return CommandMsg(self.seq, wall, self.kind, epoch=self.epoch, sender=CommandSender.GROUND, target=self.target)

    def missing(self) -> list[int]:
        """Targeted drones heard that have not (yet) shown the expected phase."""
        if self.kind not in EXPECTED:
            return []
        return sorted(i for i in self.latest if self._targeted(i) and i not in self.acted_t)

    def table(self, now: float) -> list[str]:
        rows = [f"{'drone':>5}  {'before':<13} {'now':<13} {'after':>7}  {'heard':>7}  {'hops':>4}"]
        for i in sorted(self.latest):
            m = self.latest[i]
            before = self.before.get(i)
            acted = self.acted_t.get(i)
            after = "-" if acted is None or self.sent_t is None else f"{acted - self.sent_t:.2f} s"
            rows.append(f"{i:>5}  {before.name if before is not None else '-':<13} {m.flight_state.name:<13} "
                        f"{after:>7}  {now - self.heard_t[i]:>5.1f} s  {m.hops_to_leader:>4}")
        return rows


async def run_ground(session: GroundSession, swarm: str, listen: list[str], connect: list[str], tls_dir: str,
                     repeat_s: float, wait_s: float) -> GroundSession:
    """Open Zenoh as `ground`, listen to every drone, send the command for repeat_s, wait up to wait_s
    for every targeted drone to act."""
    from agent.config import ZenohSpec
    from agent.io.keys import SwarmKeys, command_key
    from agent.io.messages import StateMsg as WireState
    from agent.io.zenoh_bus import NodeIdentity, ZenohBus
    from agent.io.zenoh_security import GROUND_CN

    loop = asyncio.get_running_loop()
    spec = ZenohSpec(listen=listen, connect=connect, tls_dir=tls_dir)
    bus = ZenohBus(spec, loop, NodeIdentity(swarm, GROUND_CN, ()))
    try:
        bus.subscribe(SwarmKeys(swarm).all_states, session.on_state, accept=lambda m: isinstance(m, WireState))
        await asyncio.sleep(ROUTES_UP_S)
        start = time.monotonic()
        while True:
            now = time.monotonic()
            elapsed = now - start
            if session.kind is None:
                if elapsed >= wait_s:
                    break
            elif elapsed <= repeat_s:
                msg = session.command(now, time.time())
                if msg is not None:
                    bus.publish(command_key(swarm), msg)
            elif not session.missing() or elapsed > max(wait_s, repeat_s):
                break
            await asyncio.sleep(REPEAT_S)
    finally:
        bus.close()
    return session


Swarm = Annotated[str, typer.Option("--swarm", help="Key prefix of the swarm (the agents' `swarm:`).")]
Drone = Annotated[int, typer.Option("--drone", help="Only this drone (0: every drone).")]
Connect = Annotated[list[str] | None, typer.Option("--connect", help="Zenoh endpoint (default the leader's "
                                                                    "tcp/127.0.0.1:7450).")]
Listen = Annotated[list[str] | None, typer.Option("--listen", help="Zenoh endpoint to listen on.")]
Tls = Annotated[str, typer.Option("--tls-dir", help="ground.pem, ground.key and ca.pem (tls/ endpoints).")]
Repeat = Annotated[float, typer.Option("--repeat", help="Seconds to keep re-sending the command.")]
Wait = Annotated[float, typer.Option("--wait", help="Seconds to wait for every drone to act.")]



def register(swarm_app: typer.Typer) -> None:
    """Add land, hold, start and status to the `ddsmc swarm` group (agent/cli.py)."""

    def _run(kind: CommandKind | None, swarm: str, drone: int, connect: list[str] | None, listen: list[str] | None,
             tls_dir: str, repeat: float, wait: float) -> None:
        from agent.io.messages import new_epoch

        session = GroundSession(kind, new_epoch(), target=drone)
        asyncio.run(run_ground(session, swarm, listen or [], connect or ["tcp/127.0.0.1:7450"], tls_dir,
                               0.0 if kind is None else repeat, wait))
        what = "status" if kind is None else f"{kind.name}{'' if drone == 0 else f' to drone {drone}'}"
        typer.echo(f"{swarm}: {what}")
        for row in session.table(time.monotonic()):
            typer.echo(row)
        if not session.latest:
            typer.echo("no drone heard", err=True)
            raise typer.Exit(1)
        missing = session.missing()
        if missing:
            typer.echo(f"drones {missing} did not act on {kind.name if kind else ''}", err=True)
            raise typer.Exit(1)

    def _mode(kind: CommandKind, doc: str) -> None:
        def cmd(swarm: Swarm = "demo", drone: Drone = 0, connect: Connect = None, listen: Listen = None,
                tls_dir: Tls = "/etc/ddsmc/tls", repeat: Repeat = 2.0, wait: Wait = 4.0) -> None:
            _run(kind, swarm, drone, connect, listen, tls_dir, repeat, wait)

        cmd.__doc__ = doc
        swarm_app.command(kind.name.lower())(cmd)

    _mode(CommandKind.LAND, "Land every drone (or --drone N) where it is.")
    _mode(CommandKind.HOLD, "Hold every drone (or --drone N) in position.")
    _mode(CommandKind.START, "Start (or resume) formation flight.")

    @swarm_app.command("status")
    def status_cmd(swarm: Swarm = "demo", connect: Connect = None, listen: Listen = None,
                   tls_dir: Tls = "/etc/ddsmc/tls", wait: Wait = 1.0) -> None:
        """Every drone's phase and hops to the leader, as heard for --wait seconds."""
        _run(None, swarm, 0, connect, listen, tls_dir, 0.0, wait)
