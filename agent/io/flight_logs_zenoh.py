"""One flight id for the whole swarm, and a drone's flight logs served over Zenoh for `ddsmc logs collect`.

    <swarm>/flight                                the leader's flight id (JSON {"flight_id": ...}), repeated
    <swarm>/drone/<id>/logs/<flight>/<file>       a queryable on each agent: one reply per file of that
                                                  flight's drone-<id>/ folder (replay-*.jsonl, flight-*.rrd)

The leader makes the id (new_flight_id) when it starts and publishes it every second; an agent still on
the ground adopts it for its flight-log folder (agent/app.py), so every drone's logs of one mission sit
under flights/<the same id>/. The queryable answers on Zenoh's threads, reading files only (never the
control loop's state); what a drone is still writing is served as far as it is on disk.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from agent.io.keys import logs_key
from agent.io.log_format import drone_dir_name

_ID = re.compile(r"^[A-Za-z0-9_.\-]+$")
_FILE = re.compile(r"^(replay-\d+\.jsonl|flight-\d+\.rrd)$")


def encode_flight_id(flight_id: str) -> bytes:
    return json.dumps({"flight_id": flight_id}).encode()


def decode_flight_id(payload: bytes) -> str | None:
    """The id, or None for anything that is not a well-formed one (it names a folder: no '/', no '..')."""
    try:
        fid = json.loads(payload).get("flight_id")
    except (ValueError, AttributeError):
        return None
    return fid if isinstance(fid, str) and _ID.match(fid) and fid not in (".", "..") else None


def serve_logs(session: Any, swarm: str, drone_id: int, flights_root: Path) -> Any:
    """Declare the drone's log queryable; returns it (undeclare it before closing the session)."""

    def on_query(query: Any) -> None:  # Zenoh thread
        parts = str(query.key_expr).split("/")
        flight = parts[len(swarm.split("/")) + 3] if len(parts) > len(swarm.split("/")) + 3 else ""
        if not _ID.match(flight) or flight in (".", ".."):
            return
        folder = flights_root / flight / drone_dir_name(drone_id)
        if not folder.is_dir():
            return
        for f in sorted(folder.iterdir()):
            if _FILE.match(f.name):
                try:
                    data = f.read_bytes()
                except OSError:
                    continue
                query.reply(logs_key(swarm, drone_id, flight, f.name), data)

    return session.declare_queryable(logs_key(swarm, drone_id), on_query)


def collect(session: Any, swarm: str, flight: str, out: Path, timeout_s: float = 10.0,
            on_file: Callable[[int, str, int], None] | None = None, expect: int | None = None,
            drones: Sequence[int] = (), got: dict[int, list[str]] | None = None) -> dict[int, list[str]]:
    """Fetch every drone's files of `flight` into out/drone-<id>/; returns {drone: [file names]}.

    Links to some drones may still be coming up (TLS handshakes on a busy ground station): the query is
    repeated, at most every QUERY_ROUND_S, until `expect` drones have answered or `timeout_s` passed
    (without `expect`: one round). With `drones`, a repeated query asks only those still missing; `got`
    (filled in place) carries what an earlier session already fetched."""
    import time

    if not _ID.match(flight):
        raise ValueError(f"flight id {flight!r}: letters, digits, '-', '_' and '.' only")
    got = {} if got is None else got
    deadline = time.monotonic() + timeout_s
    while True:
        start = time.monotonic()
        missing = [d for d in drones if d not in got]
        _collect_round(session, [logs_key(swarm, d, flight, "**") for d in missing] or
                       [logs_key(swarm, "*", flight, "**")], out, min(QUERY_ROUND_S, max(0.1, deadline - start)),
                       got, on_file)
        if expect is None or len(got) >= expect or time.monotonic() >= deadline:
            return dict(sorted(got.items()))
        # A round that ended early (no route to a drone) waits out its period: repeated at once it spun at
        # ~100 queries/s, each re-reading and re-sending every answering drone's files (docs/decisions/0124).
        time.sleep(max(0.0, min(deadline, start + QUERY_ROUND_S) - time.monotonic()))


QUERY_ROUND_S = 3.0


def _collect_round(session: Any, keys: list[str], out: Path, timeout_s: float, got: dict[int, list[str]],
                   on_file: Callable[[int, str, int], None] | None) -> None:
    import zenoh

    pending = [session.get(k, timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE) for k in keys]
    for reply in (r for replies in pending for r in replies):
        ok = getattr(reply, "ok", None)
        if ok is None:
            continue
        parts = str(ok.key_expr).split("/")
        try:
            drone = int(parts[-4])
        except (ValueError, IndexError):
            continue
        name = parts[-1]
        if not _FILE.match(name) or name in got.get(drone, []):
            continue
        d = out / drone_dir_name(drone)
        d.mkdir(parents=True, exist_ok=True)
        data = ok.payload.to_bytes()
        (d / name).write_bytes(data)
        got.setdefault(drone, []).append(name)
        if on_file is not None:
            on_file(drone, name, len(data))
