"""Zenoh adapter: session from config, publishers, and subscribers bridged into asyncio.

Zenoh calls subscriber callbacks on its own threads. The callback here only decodes (a few µs;
malformed payloads are counted and dropped) and stores the message in a latest-value slot per
key (state streams) or appends it to a bounded queue (commands: two different commands on one key
within a tick must both arrive). It never waits on the loop: if the loop is slow, newer samples
overwrite older ones in the slot instead of queuing up, so a stalled agent catches up with the
freshest state, not a backlog. The receive time is taken on the Zenoh thread (time.monotonic),
the closest we get to the wire.

Two ways to hand messages to the loop:
* default: the first sample after a drain schedules one drain with `loop.call_soon_threadsafe`
  (the leader and the dashboard, which have no tick of their own to drain on);
* `polled=True`: nothing is scheduled; the owner calls `drain()` (the agent does, at the top of
  each control tick). A 9-drone swarm delivers ~450 state samples a second to every agent; each
  wake-up of the event loop costs tens of µs of Python, for data the tick reads once anyway.

`downsample={key: hz}` limits a key's ingress rate inside Zenoh (its downsampling interceptor, in
Rust, before any Python runs). The agent does not need it: non-neighbour drones reach its separation
guard on their proximity keys, which their senders put at 10 Hz, so the 50 Hz samples are never sent
to it in the first place (docs/decisions/0144).

Always `close()` the bus (the app and test fixtures do, also on errors): a session left open with
a subscriber at interpreter exit hangs the process (see /work/shared/library-facts.md).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from agent.config import ZenohSpec
from agent.io.messages import Message, MessageError, decode, encode
from agent.io.zenoh_routing import client_access_control
from agent.io.zenoh_security import secure_if_tls

log = logging.getLogger("ddsmc.zenoh")

Handler = Callable[[Any, float], object]
"""handler(message, receive_time_monotonic), called on the event loop thread (its result is ignored)."""


@dataclass(frozen=True)
class NodeIdentity:
    """Who this node is on a secured swarm: TLS certificate common name and the ACL it enforces."""

    swarm: str
    common_name: str
    drone_ids: tuple[int, ...]


def zenoh_config(spec: ZenohSpec, identity: NodeIdentity | None = None,
                 downsample: dict[str, float] | None = None) -> zenoh.Config:
    """Explicit endpoints, multicast scouting only when opted in (so test swarms never cross-talk).

    With `tls/…` endpoints and an identity, mutual TLS and the swarm's access control are added
    (agent/io/zenoh_security.py; a client of a host router: agent/io/zenoh_routing.py); plain tcp
    endpoints (SITL, demo, tests) get neither.
    """
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(spec.mode))
    c.insert_json5("scouting/multicast/enabled", json.dumps(spec.multicast))
    if spec.listen:
        c.insert_json5("listen/endpoints", json.dumps(list(spec.listen)))
    if spec.connect:
        c.insert_json5("connect/endpoints", json.dumps(list(spec.connect)))
    # Keep retrying endpoints whose peer or router is not up yet (nodes start in any order).
    c.insert_json5("connect/timeout_ms", "-1")
    if downsample:
        rules = [{"key_expr": k, "freq": float(hz)} for k, hz in sorted(downsample.items()) if hz > 0]
        if rules:
            c.insert_json5("downsampling", json.dumps([{"flows": ["ingress"], "messages": ["put"], "rules": rules}]))
    if identity is not None:
        # A client of a host's router trusts that router for every key (it checked each hop).
        acl = client_access_control(identity.swarm, spec.router) if spec.mode == "client" and spec.router else None
        secure_if_tls(c, swarm=identity.swarm, common_name=identity.common_name, drone_ids=identity.drone_ids,
                      endpoints=[*spec.listen, *spec.connect], tls_dir=spec.tls_dir, access_control=acl)
    return c


QUEUE_MAX = 256
"""Queued (command) messages kept between two drains; older ones are dropped and counted."""


class ZenohBus:
    def __init__(self, spec: ZenohSpec, loop: asyncio.AbstractEventLoop, identity: NodeIdentity | None = None,
                 *, polled: bool = False, downsample: dict[str, float] | None = None) -> None:
        self.loop = loop
        self.polled = polled
        self.session = zenoh.open(zenoh_config(spec, identity, downsample))
        self._publishers: dict[str, Any] = {}
        self._subscribers: list[Any] = []
        self._slots: dict[str, tuple[Message, float, Handler]] = {}
        self._queue: collections.deque[tuple[Message, float, Handler]] = collections.deque()
        self.queue_dropped = 0
        self.stale_dropped = 0
        self._lock = threading.Lock()
        self._drain_scheduled = False
        self.malformed = 0
        self.received = 0
        self.closed = False

    # -- outgoing --------------------------------------------------------------------------
    def publish(self, key: str, msg: Message) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.REAL_TIME)
        pub.put(encode(msg))

    # -- incoming --------------------------------------------------------------------------
    def subscribe(self, key_expr: str, handler: Handler, accept: Callable[[Message], bool] | None = None,
                  queue: bool = False, newer: Callable[[Message, Message], bool] | None = None) -> None:
        """Deliver key_expr's messages to handler on the loop: the latest per key, or (queue=True) all.

        `newer(new, held)`: a sample that is not newer than the one already waiting in the slot is
        dropped instead of replacing it. Without it, a replayed old message arriving after a fresh
        one in the same tick overwrote it, and a replayer at >= the tick rate could hide a live
        neighbour (the chaos run's foreign-publisher row). The core still judges every message.
        """

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread: never block here
            recv_t = time.monotonic()
            try:
                msg = decode(sample.payload.to_bytes())
            except MessageError as exc:
                self.malformed += 1
                log.debug("dropped malformed sample on %s: %s", sample.key_expr, exc)
                return
            if accept is not None and not accept(msg):
                self.malformed += 1
                return
            with self._lock:
                self.received += 1
                if queue:
                    if len(self._queue) >= QUEUE_MAX:
                        self._queue.popleft()
                        self.queue_dropped += 1
                    self._queue.append((msg, recv_t, handler))
                else:
                    key = str(sample.key_expr)
                    held = self._slots.get(key)
                    if newer is not None and held is not None and not newer(msg, held[0]):
                        self.stale_dropped += 1
                        return
                    self._slots[key] = (msg, recv_t, handler)
                if self.polled or self._drain_scheduled:
                    return
                self._drain_scheduled = True
            with contextlib.suppress(RuntimeError):  # the loop closed during shutdown
                self.loop.call_soon_threadsafe(self.drain)

        self._subscribers.append(self.session.declare_subscriber(key_expr, on_sample))

    def drain(self) -> int:
        """Hand every pending message to its handler (on the caller's thread); returns how many."""
        with self._lock:
            if not self._slots and not self._queue:
                self._drain_scheduled = False
                return 0
            slots, self._slots = self._slots, {}
            queued, self._queue = self._queue, collections.deque()
            self._drain_scheduled = False
        for msg, recv_t, handler in queued:
            handler(msg, recv_t)
        for msg, recv_t, handler in slots.values():
            handler(msg, recv_t)
        return len(queued) + len(slots)


    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for s in self._subscribers:
            with contextlib.suppress(Exception):  # closing goes on whatever one entity says
                s.undeclare()
        self.session.close()

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
