"""Free loopback port blocks for SITL vehicles, agents and tests (one helper, used everywhere)."""

from __future__ import annotations

import random
import socket


def free_port_block(count: int, start: int = 20000, stop: int = 60000, udp: bool = False) -> int:
    """A base port P such that P..P+count-1 are free right now (TCP, or UDP for MAVLink; best effort).

    Random bases, so tests and demos running one after another do not race for the same block.
    UDP blocks are probed on 0.0.0.0 because MAVSDK binds `udpin://0.0.0.0:P`.
    """
    kind = socket.SOCK_DGRAM if udp else socket.SOCK_STREAM
    host = "0.0.0.0" if udp else "127.0.0.1"
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(start, stop - count)
        socks: list[socket.socket] = []
        try:
            for p in range(base, base + count):
                s = socket.socket(socket.AF_INET, kind)
                socks.append(s)
                s.bind((host, p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no free {'UDP' if udp else 'TCP'} port block of {count}")
