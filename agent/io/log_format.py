"""The onboard flight log on disk: FLIGHT_DIR/drone-<id>/replay-NNNNN.jsonl (and flight-NNNNN.rrd).

One JSON object per line, its kind in `k`, its fields those of a typed record (agent/records/codec.py
writes and reads them by name and type):

    header   SegmentHeader: format, version, flight and drone ids, the controller (how to rebuild it)
             and its state when the segment starts (a snapshot), so every segment replays on its own
    tick     TickRecord (agent/records/tick.py): one per control tick
    fault    FaultRecord: something the shell saw go wrong (an autopilot action refused, ...)
    gap      GapRecord: records the onboard queue dropped (replay cannot verify across it)

Floats are written with Python's shortest round-trip repr, so a logged float64 reads back bit for bit
(NaN/Infinity as JSON5 literals, which json reads): what `ddsmc replay --verify` needs. A torn last
line (the writer died mid-line) ends a segment quietly; any other line that is not a record raises.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.records.codec import RecordError, decode, encode
from agent.records.tick import TickRecord

FORMAT = "ddsmc-flightlog"
FORMAT_VERSION = 2
"""2: typed records (one tick record per tick). 1: positional tick/step records (not read any more)."""
REPLAY_GLOB = "replay-*.jsonl"
RRD_GLOB = "flight-*.rrd"

# One encoder for every line: json.dumps with non-default separators builds a new JSONEncoder per call.
# A line is a tree `encode` just built (no cycles): the circular-reference check is ~8 % of the encoding.
_to_json = json.JSONEncoder(separators=(",", ":"), check_circular=False).encode


class LogFormatError(RecordError):
    """A segment this version cannot read (another format or version, or a malformed line)."""


@dataclass(frozen=True, slots=True)
class SegmentHeader:
    format: str
    version: int
    flight_id: str
    drone_id: int
    segment: int
    t: float
    wall: float
    rrd: bool
    """Whether the drone wrote an .rrd beside this segment."""
    neighbours: tuple[int, ...]
    controller: Mapping[str, Any]
    """What rebuilds an identical controller (AgentCore.controller_info)."""
    snapshot: Mapping[str, Any]
    """The controller's state when the segment starts, as `encode_value` writes it."""
    agent_version: str = ""
    """The build that wrote the segment (agent/version.py); empty in logs from before it was recorded."""


@dataclass(frozen=True, slots=True)
class FaultRecord:
    t: float
    wall: float
    what: str
    detail: str = ""


@dataclass(frozen=True, slots=True)
class GapRecord:
    wall: float
    dropped: int


LogRecord = SegmentHeader | TickRecord | FaultRecord | GapRecord
KINDS: dict[str, type[Any]] = {"header": SegmentHeader, "tick": TickRecord, "fault": FaultRecord, "gap": GapRecord}
_KIND_OF = {cls: k for k, cls in KINDS.items()}


def to_line(rec: LogRecord) -> str:
    """One log line (no newline)."""
    return _to_json({"k": _KIND_OF[type(rec)], **encode(rec)})


def from_line(obj: Any) -> LogRecord:
    """The typed record of one parsed line; LogFormatError if it is none."""
    if not isinstance(obj, dict) or not isinstance(obj.get("k"), str) or obj["k"] not in KINDS:
        raise LogFormatError(f"not a flight-log record: {str(obj)[:80]}")
    body = {k: v for k, v in obj.items() if k != "k"}
    if obj["k"] == "header" and (body.get("format") != FORMAT or body.get("version") != FORMAT_VERSION):
        raise LogFormatError(f"format {body.get('format')!r} version {body.get('version', body.get('v'))!r}: this "
                             f"reader takes {FORMAT} version {FORMAT_VERSION}")
    rec: LogRecord = decode(KINDS[obj["k"]], body)
    return rec


def read_records(path: str | Path) -> Iterator[LogRecord]:
    """Records of one segment in order; a torn last line (crash mid-write) ends the segment quietly."""
    with open(path, encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            if not line.endswith("\n"):
                return  # the writer died mid-line
            try:
                obj = json.loads(line)
            except json.JSONDecodeError:
                return
            try:
                yield from_line(obj)
            except RecordError as e:
                raise LogFormatError(f"{path}:{n}: {e}") from None


def segments(drone_dir: str | Path) -> list[Path]:
    return sorted(Path(drone_dir).glob(REPLAY_GLOB))


def drone_dir_name(drone_id: int) -> str:
    return f"drone-{drone_id}"


def drone_dirs(flight_dir: str | Path) -> dict[int, Path]:
    out: dict[int, Path] = {}
    for d in sorted(Path(flight_dir).glob("drone-*")):
        if d.is_dir() and d.name[6:].isdigit():
            out[int(d.name[6:])] = d
    return dict(sorted(out.items()))


def new_flight_id(swarm: str, wall: float | None = None) -> str:
    """A flight id that sorts by time: <swarm>-YYYYmmddTHHMMSSZ (UTC)."""
    t = time.time() if wall is None else wall
    return f"{swarm}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime(t))}"


# -- controller snapshots (numpy arrays in nested dicts) as JSON --------------------------------
def encode_value(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return {"__nd__": str(x.dtype), "shape": list(x.shape), "data": x.ravel().tolist()}
    if isinstance(x, dict):
        return {str(k): encode_value(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [encode_value(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def decode_value(x: Any) -> Any:
    if isinstance(x, dict):
        if "__nd__" in x:
            return np.array(x["data"], dtype=x["__nd__"]).reshape(x["shape"])
        return {k: decode_value(v) for k, v in x.items()}
    if isinstance(x, list):
        return [decode_value(v) for v in x]
    return x
