"""Foreign Zenoh publishers the catalogue's rows start (sitl/chaos/catalogue.py): well-formed messages
no agent may accept, malformed bursts, a bogus sequence number. Loopback only."""

from __future__ import annotations

import random
import struct
import threading
import time
import zlib
from collections.abc import Callable

import zenoh

from agent.config import ZenohSpec
from agent.io.keys import command_key, leader_key, state_key
from agent.io.messages import LeaderMsg, StateMsg, encode
from agent.io.zenoh_bus import zenoh_config
from agent.runtime.types import Phase
from sitl.chaos.plan import Flight


class BackgroundPublisher(threading.Thread):
    """A foreign Zenoh session on loopback that puts `make(k)` -> [(key, bytes)] at `rate_hz`."""

    def __init__(self, endpoint: str, make: Callable[[int], list[tuple[str, bytes]]], rate_hz: float) -> None:
        super().__init__(name="chaos-publisher", daemon=True)
        if not endpoint.startswith("tcp/127.0.0.1:"):
            raise ValueError("chaos publishers connect to loopback only")
        self.endpoint, self.make, self.period = endpoint, make, 1.0 / rate_hz
        self._halt = threading.Event()
        self.sent = 0

    def run(self) -> None:
        with zenoh.open(zenoh_config(ZenohSpec(connect=[self.endpoint]))) as session:
            pubs: dict[str, zenoh.Publisher] = {}
            k = 0
            while not self._halt.wait(self.period):
                for key, data in self.make(k):
                    pub = pubs.get(key) or pubs.setdefault(key, session.declare_publisher(key))
                    pub.put(data)
                    self.sent += 1
                k += 1

    def stop(self) -> None:
        self._halt.set()
        self.join(5)


def start_bg(fl: Flight, make: Callable[[int], list[tuple[str, bytes]]], rate_hz: float) -> None:
    bg = BackgroundPublisher(fl.leader_endpoint, make, rate_hz)
    fl.background.append(bg)
    bg.start()


def stop_bg(fl: Flight) -> None:
    while fl.background:
        fl.background.pop().stop()


def foreign_messages(fl: Flight) -> Callable[[int], list[tuple[str, bytes]]]:
    """Well-formed messages no agent may accept: wrong id for the key, wrong type for the key,
    a replay (sequence 1, an old timestamp) of every drone, and an unknown drone's state."""
    ids = fl.scenario.ids

    def make(k: int) -> list[tuple[str, bytes]]:
        now = time.time()
        out = []
        for i in ids:
            other = ids[(ids.index(i) + 1) % len(ids)]
            far = (1e3, 1e3, -50.0)
            out.append((state_key(fl.swarm, i), encode(StateMsg(other, 10**9 + k, now, far, (9.0, 0, 0),
                                                                Phase.FORMATION, 1, True, False))))
            out.append((state_key(fl.swarm, i), encode(LeaderMsg(10**9 + k, now, 0.0, far, (0.0, 0.0, 0.0)))))
            out.append((state_key(fl.swarm, i), encode(StateMsg(i, 1, now - 100.0, far, (0, 0, 0),
                                                                Phase.FORMATION, 1, True, False))))
        out.append((state_key(fl.swarm, 200), encode(StateMsg(200, k + 1, now, far, (0, 0, 0), Phase.FORMATION, 1,
                                                              True, False))))
        return out

    return make


def malformed_messages(fl: Flight, seed: int = 11) -> Callable[[int], list[tuple[str, bytes]]]:
    """Random bytes, truncations, bit flips (bad CRC), a wrong version, oversized lengths, NaN
    positions with a valid CRC: on every swarm key."""
    rng = random.Random(seed)
    keys = [state_key(fl.swarm, i) for i in fl.scenario.ids] + [leader_key(fl.swarm), command_key(fl.swarm)]
    good = encode(StateMsg(1, 5, time.time(), (0, 0, -10.0), (0, 0, 0), Phase.FORMATION, 1, True, False))

    def nan_state() -> bytes:
        body = bytearray(good[:-4])
        struct.pack_into("<d", body, 6 + 2 + 4 + 8, float("nan"))
        return bytes(body) + struct.pack("<I", zlib.crc32(bytes(body)))

    def one() -> bytes:
        kind = rng.randrange(6)
        if kind == 0:
            return rng.randbytes(rng.randrange(0, 200))
        if kind == 1:
            return good[: rng.randrange(len(good))]
        if kind == 2:
            b = bytearray(good)
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            return bytes(b)
        if kind == 3:
            return good[:2] + b"\x09" + good[3:]
        if kind == 4:
            return good[:4] + struct.pack("<H", 65535) + good[6:]
        return nan_state()

    return lambda k: [(key, one()) for key in keys]


def bogus_seq(fl: Flight) -> Callable[[int], list[tuple[str, bytes]]]:
    """A few well-formed states on drone 1's key with sequence number 2^32 - 1 (in drone 1's
    epoch-less form, as an intruder without the epoch would send): they must not silence drone 1."""
    def make(k: int) -> list[tuple[str, bytes]]:
        if k >= 3:
            return []
        m = StateMsg(1, 2**32 - 1, time.time(), (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), Phase.FORMATION, 1, True, False)
        return [(state_key(fl.swarm, 1), encode(m))]

    return make
