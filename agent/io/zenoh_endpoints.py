"""Zenoh endpoints checked by Zenoh's own parser, plus what it leaves to the moment it binds.

Zenoh parses `<protocol>/<address>[?<metadata>][#<config>]` when an endpoint goes into a config (the
form, e.g. `tls/0.0.0.0:7447#iface=wlan0` is valid); the protocol and the address are only checked when a
session opens and binds or dials. A config check must not open sessions, so the protocol and the port
are checked here, on the address part Zenoh's form defines.
"""

from __future__ import annotations

import json

import zenoh

PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "serial", "vsock"})
_PORTED = frozenset({"tcp", "udp", "tls", "quic", "ws"})


def endpoint_problem(endpoint: str) -> str | None:
    """Why `endpoint` cannot work (None: it can)."""
    c = zenoh.Config()
    try:
        c.insert_json5("listen/endpoints", json.dumps([endpoint]))
    except Exception as exc:  # zenoh raises its own error type with the parser's message
        msg = str(exc)
        start = msg.find("Endpoints must")
        return msg[start:msg.find(" at /", start)] if start >= 0 else msg.split(" at /")[0]
    proto, _, rest = endpoint.partition("/")
    address = rest.split("?", 1)[0].split("#", 1)[0]
    if proto not in PROTOCOLS:
        return f"unknown protocol {proto!r} (tcp, udp, tls, quic, ws, ...)"
    if proto in _PORTED:
        host, sep, port = address.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            return f"{address!r} is not HOST:PORT with a port in 1-65535"
        if " " in host:
            return f"host {host!r} contains a space"
    return None
