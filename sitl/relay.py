"""A userspace TCP relay that delays and loses, standing in for a network link between two hosts.

    router a --tcp/tls--> relay (LISTEN) --tcp--> router b (TARGET)      python -m sitl.relay --link L=T ...

This kernel has no netem qdisc, so the links between the namespaces of sitl/netns.py carry their
impairment here. The relay moves bytes, never reads them: TLS goes end to end through it (the routers'
handshake, certificates and ACL are untouched), and everything Zenoh sends on the link is impaired alike
(data, declarations, keep-alives), which the agents' own fault wrapper (agent/io/chaos_bus.py, per
message, inside one agent) cannot do.

The model, per direction of each connection, per chunk the relay reads (Zenoh writes one batch per
chunk at these rates):
* delay: uniform in [delay - jitter, delay + jitter];
* loss: with probability `loss` the chunk's first transmission is lost and TCP recovers it `recovery`
  later (default one round trip, 2 x delay: fast retransmit after duplicate ACKs; `--recovery-ms 200`
  is Linux's minimum RTO, the worst case of a sparse flow);
* order: TCP delivers in order, so a chunk never overtakes the one before it (a lost chunk holds up
  everything behind it: head-of-line blocking, the real cost of loss on a TCP link).
Seeded: the same seed gives the same draws. On SIGTERM each link's figures go to `--stats` as JSON.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import random
import signal
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Impairment:
    delay_s: float = 0.020
    jitter_s: float = 0.005
    loss: float = 0.01
    recovery_s: float | None = None
    """Extra delay of a lost chunk (None: one round trip, 2 x delay_s)."""

    def __post_init__(self) -> None:
        if not (0 <= self.jitter_s <= self.delay_s and 0 <= self.loss < 1):
            raise ValueError("need 0 <= jitter <= delay and 0 <= loss < 1")

    @property
    def recovery(self) -> float:
        return 2 * self.delay_s if self.recovery_s is None else self.recovery_s


class Schedule:
    """When each chunk of one direction is delivered (pure: the clock and the random draws passed in)."""

    def __init__(self, imp: Impairment, rng: random.Random) -> None:
        self.imp, self.rng = imp, rng
        self.last_due = -np.inf
        self.lost = 0

    def due(self, now: float) -> float:
        imp = self.imp
        d = imp.delay_s + self.rng.uniform(-imp.jitter_s, imp.jitter_s)
        if self.rng.random() < imp.loss:
            self.lost += 1
            d += imp.recovery
        self.last_due = max(self.last_due, now + d)
        return self.last_due


@dataclass
class LinkStats:
    chunks: int = 0
    bytes: int = 0
    lost: int = 0
    added_s: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, float | int | None]:
        a = np.array(self.added_s) if self.added_s else None
        return {"chunks": self.chunks, "bytes": self.bytes, "lost": self.lost,
                "added_p50_ms": None if a is None else float(np.percentile(a, 50) * 1e3),
                "added_p99_ms": None if a is None else float(np.percentile(a, 99) * 1e3),
                "added_max_ms": None if a is None else float(a.max() * 1e3)}


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, sched: Schedule,
                stats: LinkStats) -> None:
    queue: asyncio.Queue[tuple[float, bytes] | None] = asyncio.Queue()

    async def deliver() -> None:
        while (item := await queue.get()) is not None:
            due, data = item
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            writer.write(data)
            await writer.drain()

    sender = asyncio.create_task(deliver())
    try:
        while data := await reader.read(65536):
            now = time.monotonic()
            lost = sched.lost
            due = sched.due(now)
            stats.chunks += 1
            stats.bytes += len(data)
            stats.lost += sched.lost - lost
            if len(stats.added_s) < 200_000:
                stats.added_s.append(due - now)
            queue.put_nowait((due, data))
    except (ConnectionError, OSError):
        pass
    finally:
        queue.put_nowait(None)
        with contextlib.suppress(ConnectionError, OSError):
            await sender
        writer.close()


async def relay_link(listen: tuple[str, int], target: tuple[str, int], imp: Impairment, seed: int,
                     stats: LinkStats) -> asyncio.Server:
    counter = [0]

    async def on_client(c_reader: asyncio.StreamReader, c_writer: asyncio.StreamWriter) -> None:
        try:
            u_reader, u_writer = await asyncio.open_connection(*target)
        except OSError:
            c_writer.close()
            return
        counter[0] += 1
        base = seed * 1000 + counter[0] * 2
        await asyncio.gather(_pump(c_reader, u_writer, Schedule(imp, random.Random(base)), stats),
                             _pump(u_reader, c_writer, Schedule(imp, random.Random(base + 1)), stats))

    return await asyncio.start_server(on_client, *listen)


def _hostport(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host, int(port)


async def run(links: Sequence[tuple[tuple[str, int], tuple[str, int]]], imp: Impairment, seed: int,
              stats_path: Path | None, ready: Path | None) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    stats = {f"{lh}:{lp}->{th}:{tp}": LinkStats() for (lh, lp), (th, tp) in links}
    servers = [await relay_link(lst, tgt, imp, seed + n, s)
               for n, ((lst, tgt), s) in enumerate(zip(links, stats.values(), strict=True))]
    if ready is not None:
        ready.write_text("ready")
    await stop.wait()
    for s in servers:
        s.close()
    if stats_path is not None:
        stats_path.write_text(json.dumps({k: v.as_dict() for k, v in stats.items()}, indent=2))
    # The connections' pumps: cancelled and awaited here, so the exit is quiet.
    tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--link", action="append", required=True, help="LISTEN_HOST:PORT=TARGET_HOST:PORT (repeat)")
    ap.add_argument("--delay-ms", type=float, default=20.0)
    ap.add_argument("--jitter-ms", type=float, default=5.0)
    ap.add_argument("--loss", type=float, default=0.01)
    ap.add_argument("--recovery-ms", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stats", type=Path, default=None)
    ap.add_argument("--ready-file", type=Path, default=None)
    a = ap.parse_args(argv)
    links = [(_hostport(x.split("=")[0]), _hostport(x.split("=")[1])) for x in a.link]
    recovery = None if a.recovery_ms is None else a.recovery_ms / 1e3
    imp = Impairment(a.delay_ms / 1e3, a.jitter_ms / 1e3, a.loss, recovery)
    asyncio.run(run(links, imp, a.seed, a.stats, a.ready_file))


if __name__ == "__main__":
    main()
