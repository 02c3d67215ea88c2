"""Field checks of an agent config that need no model: endpoints, URLs, names, the drone list, and
whether a config is for real hardware (agent/config.py runs them in `resolve`). Pure; each returns
(field path, message) pairs."""

from __future__ import annotations

import re

from agent.io.zenoh_endpoints import endpoint_problem
from agent.scenario import DroneSpec

_HOST = r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.\-]*[A-Za-z0-9])?)"
_ZENOH_ENDPOINT = re.compile(rf"^(tcp|udp|tls|quic|ws)/{_HOST}:(\d{{1,5}})$")
_MAVLINK_NET = re.compile(rf"^(udpin|udpout|udp|tcpin|tcpout|tcp)://{_HOST}:(\d{{1,5}})$")
_MAVLINK_SERIAL = re.compile(r"^serial://(/[^:]+)(?::(\d+))?$")
_SWARM_NAME = re.compile(r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$")
SERIAL_BAUDS = frozenset({9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 1500000,
                          2000000, 3000000})


def swarm_name_ok(name: str) -> bool:
    return bool(_SWARM_NAME.match(name))


def endpoint_errors(prefix: str, endpoints: list[str]) -> list[tuple[str, str]]:
    errs = []
    for k, ep in enumerate(endpoints):
        problem = endpoint_problem(ep)  # Zenoh's own parser (agent/io/zenoh_endpoints.py)
        if problem is not None:
            errs.append((f"{prefix}.{k}", f"bad endpoint {ep!r}: {problem} (e.g. tcp/127.0.0.1:7447)"))
    return errs


def mavlink_url_errors(url: str) -> list[tuple[str, str]]:
    m = _MAVLINK_NET.match(url)
    if m:
        if not 0 < int(m.group(3)) < 65536:
            return [("mavlink.url", f"port out of range in {url!r}")]
        return []
    m = _MAVLINK_SERIAL.match(url)
    if m:
        if m.group(2) is not None and int(m.group(2)) not in SERIAL_BAUDS:
            return [("mavlink.url", f"baud {m.group(2)} in {url!r} is not a serial rate (57600, 115200, 921600, ...)")]
        return []
    return [("mavlink.url", f"bad MAVLink URL {url!r} (expected udpin://0.0.0.0:14540, udp://, tcp:// or "
                            "serial:///dev/ttyACM0:57600)")]


def drone_errors(drones: list[DroneSpec], prefix: str) -> list[tuple[str, str]]:
    ids = [d.id for d in drones]
    errs = []
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        errs.append((f"{prefix}", f"duplicate drone ids {dup}"))
    for k, d in enumerate(drones):
        for j in d.neighbours:
            if j not in ids:
                errs.append((f"{prefix}.{k}.neighbours", f"neighbour {j} is not in the swarm {ids}"))
            elif j == d.id:
                errs.append((f"{prefix}.{k}.neighbours", f"drone {j} lists itself"))
    return errs


_LOCAL_HOSTS = re.compile(r"^(127\.\d+\.\d+\.\d+|localhost|\[::1\]|0\.0\.0\.0|\[::\])$")


def is_field(mavlink_url: str, zenoh_endpoints: list[str]) -> bool:
    """A config for real hardware: a serial link to the flight controller, or Zenoh endpoints off this
    host (SITL and tests fly on loopback)."""
    if mavlink_url.startswith("serial://"):
        return True
    for ep in zenoh_endpoints:
        m = _ZENOH_ENDPOINT.match(ep)
        if m is not None and not _LOCAL_HOSTS.match(m.group(2)):
            return True
    return False
