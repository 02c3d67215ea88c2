"""A synthetic swarm on the wire: N drones circling in formation behind a leader, published with the
agents' codecs and keys. For the dashboard's tests and bench, and for trying the dashboard without
SITL. Pure message generation (`messages_at`) plus a small publisher loop."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agent.io.keys import command_key, diag_key, leader_key, state_key
from agent.io.messages import CommandKind, CommandMsg, DiagMsg, LeaderMsg, Phase, StateMsg, encode, encode_diag


def layout(n: int) -> tuple[dict[int, tuple[float, float, float]], dict[int, list[int]]]:
    """V formation offsets and a chain-like graph (drone k hears k-1 and k-2; 1 and 2 hear the leader)."""
    offs = {}
    for k in range(1, n + 1):
        side = 1 if k % 2 else -1
        rank = k // 2
        offs[k] = (-3.0 * rank, 3.0 * rank * side, 0.0)
    graph = {k: [j for j in (k - 1, k - 2) if j >= 1] for k in range(1, n + 1)}
    return offs, graph


def messages_at(n: int, t: float, wall: float, seq: int) -> list[tuple[str, bytes]]:
    """(key suffix, payload) of every message the swarm sends at formation time t."""
    offs, graph = layout(n)
    w = 0.05
    p0 = np.array([20 * math.cos(w * t), 20 * math.sin(w * t), -10.0])
    q0 = np.array([-20 * w * math.sin(w * t), 20 * w * math.cos(w * t), 0.0])
    out: list[tuple[str, bytes]] = [("leader", encode(LeaderMsg(seq, wall, t, tuple(p0), tuple(q0))))]
    decay = math.exp(-t / 4.0)
    for i in range(1, n + 1):
        err = 2.0 * decay * np.array([math.sin(i + t), math.cos(2 * i + t), 0.2 * math.sin(t)])
        p = p0 + np.array(offs[i]) + err
        out.append((f"state/{i}", encode(StateMsg(i, seq, wall, tuple(p), tuple(q0), Phase.FORMATION, 1, True,
                                                  False))))
        phi = tuple(1.0 + 0.1 * decay * math.sin(k + i) for k in range(6))
        dh = tuple(0.3 * (1 - decay) * math.cos(k + i) for k in range(6))
        s = tuple(float(x) for x in np.concatenate([err, 0.5 * err]))
        out.append((f"diag/{i}", encode_diag(DiagMsg(i, seq, wall, int(Phase.FORMATION), 0.2 * math.sin(7 * t + i),
                                                     phi, dh, s, tuple(0.01 * x for x in s), tuple(q0),
                                                     tuple((j, 20.0 + 5 * math.sin(t + j)) for j in graph[i]),
                                                     "synthetic", 1.5, "OFFBOARD", True, 16.2 - 0.01 * t,
                                                     max(0.0, 95.0 - 0.05 * t), 6, 14, True, 0, ""))))
    return out


def publish_swarm(session: Any, swarm: str, n: int, seconds: float, rate_hz: float = 50.0,
                  stop: threading.Event | None = None, diag_every: int = 5,
                  on_tick: Callable[[int], None] | None = None) -> int:
    """Publish in real time; diagnostics every `diag_every` ticks (the agents' 10 Hz). Returns ticks sent."""
    pubs: dict[str, Any] = {}

    def put(key: str, payload: bytes) -> None:
        pub = pubs.get(key)
        if pub is None:
            pub = pubs[key] = session.declare_publisher(key)
        pub.put(payload)

    offs, _ = layout(n)
    dt = 1.0 / rate_hz
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds and not (stop is not None and stop.is_set()):
        wall = time.time()
        if k % 25 == 0:  # the leader re-sends its level command and offsets periodically
            put(command_key(swarm), encode(CommandMsg(k + 1, wall, CommandKind.FORMATION, tuple(sorted(offs.items())))))
        for suffix, payload in messages_at(n, k * dt, wall, k + 1):
            if suffix == "leader":
                put(leader_key(swarm), payload)
            elif suffix.startswith("state/"):
                put(state_key(swarm, int(suffix[6:])), payload)
            elif k % diag_every == 0:
                put(diag_key(swarm, int(suffix[5:])), payload)
        k += 1
        if on_tick is not None:
            on_tick(k)
        time.sleep(max(0.0, t0 + k * dt - time.monotonic()))
    return k
