"""The swarm's wire format: small versioned binary schemas, struct-packed, with strict decoders.

STATE, LEADER, COMMAND and GRAPH (what flies the swarm) share one frame:
    header | payload | crc32
    header  = magic b"DS" (2) | version u8 | type u8 | payload length u16      (little-endian)
    crc32   = zlib.crc32 over header + payload, u32
The decoder rejects (raises MessageError) a wrong magic, an unknown version or type, a length that
does not match the type's layout or the buffer, a bad checksum, non-finite floats, physically
impossible values (positions beyond 100 km, speeds beyond 100 m/s, stamps outside 1970..2286) and
out-of-range enumerations. It never returns a half-parsed message: callers drop what raises and count it.

DIAG (controller diagnostics for the ground station, never read by an agent) has a frame of its own,
"DG" | version | fields | crc32, decoded by `decode_diag` (DiagError): a dashboard that cannot read
diagnostics still reads the swarm.

STATE, LEADER and COMMAND carry the sender's epoch (u32, random per process start): receivers order
messages by sequence number within an epoch, so a restarted sender (its counter back at 0) is heard
at once and a forged sequence number cannot silence a sender for longer than its own epoch lasts
(agent/runtime/neighbours.py, is_newer). COMMAND also names its sender (leader / ground) and its
target drone (0 = all).

Timestamps are sender wall-clock seconds (time.time()): they are only used to measure one-way
latency and to order messages; staleness is always judged by the receiver's monotonic receive time.
"""

from __future__ import annotations

import math
import secrets
import struct
import zlib
from enum import IntEnum

from agent.runtime.types import (
    NO_PATH,
    CommandKind,
    CommandMsg,
    CommandSender,
    DiagMsg,
    GraphMsg,
    LeaderMsg,
    Phase,
    StateMsg,
)

__all__ = [
    "NO_PATH",
    "CommandKind",
    "CommandMsg",
    "CommandSender",
    "DiagError",
    "DiagMsg",
    "FlightState",
    "GraphMsg",
    "LeaderMsg",
    "Message",
    "MessageError",
    "MsgType",
    "Phase",
    "StateMsg",
    "decode",
    "decode_diag",
    "encode",
    "encode_diag",
    "new_epoch",
]

MAGIC = b"DS"
VERSION = 2
_HEADER = struct.Struct("<2sBBH")
_CRC = struct.Struct("<I")
MAX_PAYLOAD = 4096
MAX_POSITION_M = 1e5
"""No swarm flies 100 km from its origin: a position beyond is a corrupt or forged message."""
MAX_SPEED_MPS = 100.0
"""No multirotor of this class flies 100 m/s (per axis)."""
MAX_STAMP_S = 1e10
"""Wall-clock stamps are seconds since 1970 (1e10: the year 2286); negative ones are corrupt."""
MAX_TRAJECTORY_T_S = 1e7
MAX_OFFSET_M = 1e4


class MessageError(ValueError):
    """A buffer that is not a valid message; the text says which check failed."""


class MsgType(IntEnum):
    STATE = 1
    LEADER = 2
    COMMAND = 3
    GRAPH = 4


FlightState = Phase
"""The reported flight state is the runtime's Phase (same values on the wire)."""

Message = StateMsg | LeaderMsg | CommandMsg | GraphMsg

_STATE = struct.Struct("<HId3d3dBBBId")
_LEADER = struct.Struct("<Idd3d3dI")
_COMMAND = struct.Struct("<IdBBIBH")
_OFFSET = struct.Struct("<H3d")
_GRAPH = struct.Struct("<IdIB")
_GRAPH_ROW = struct.Struct("<HBB")
_GRAPH_ID = struct.Struct("<H")
_STATE_FLAGS_OK, _STATE_FLAGS_SAT = 1, 2


def new_epoch() -> int:
    """A sender's epoch for this process start: random, non-zero (0 is 'no epoch', older senders)."""
    return secrets.randbelow(2**32 - 1) + 1


def _frame(mtype: MsgType, payload: bytes) -> bytes:
    head = _HEADER.pack(MAGIC, VERSION, int(mtype), len(payload))
    body = head + payload
    return body + _CRC.pack(zlib.crc32(body))


def encode(msg: Message) -> bytes:
    if isinstance(msg, StateMsg):
        flags = (_STATE_FLAGS_OK if msg.controller_ok else 0) | (_STATE_FLAGS_SAT if msg.saturated else 0)
        payload = _STATE.pack(msg.drone_id, msg.seq, msg.t, *msg.position, *msg.velocity,
                              int(msg.flight_state), msg.hops_to_leader, flags, msg.epoch, msg.path_t)
        return _frame(MsgType.STATE, payload)
    if isinstance(msg, LeaderMsg):
        return _frame(MsgType.LEADER, _LEADER.pack(msg.seq, msg.t, msg.trajectory_t, *msg.position, *msg.velocity,
                                                   msg.epoch))
    if isinstance(msg, CommandMsg):
        if msg.kind is not CommandKind.FORMATION and msg.offsets:
            raise ValueError("only FORMATION commands carry offsets")
        payload = _COMMAND.pack(msg.seq, msg.t, int(msg.kind), len(msg.offsets), msg.epoch, int(msg.sender),
                                msg.target)
        payload += b"".join(_OFFSET.pack(i, *d) for i, d in msg.offsets)
        return _frame(MsgType.COMMAND, payload)
    if isinstance(msg, GraphMsg):
        payload = _GRAPH.pack(msg.seq, msg.t, msg.epoch, len(msg.sources))
        for i, lead, nbrs in msg.sources:
            payload += _GRAPH_ROW.pack(i, int(lead), len(nbrs)) + b"".join(_GRAPH_ID.pack(j) for j in nbrs)
        return _frame(MsgType.GRAPH, payload)
    raise TypeError(f"cannot encode {type(msg).__name__}")


def _finite(values: tuple[float, ...], what: str) -> None:
    if not all(math.isfinite(v) for v in values):
        raise MessageError(f"{what}: non-finite value")


def _physical(what: str, t: float, pos: tuple[float, ...], vel: tuple[float, ...]) -> None:
    """Values no real sender can produce (the receiver's configured bounds are tighter:
    agent/runtime/plausibility.py)."""
    if not 0.0 <= t <= MAX_STAMP_S:
        raise MessageError(f"{what}: timestamp {t!r} outside [0, {MAX_STAMP_S:g}]")
    if any(abs(v) > MAX_POSITION_M for v in pos):
        raise MessageError(f"{what}: position beyond {MAX_POSITION_M:g} m")
    if any(abs(v) > MAX_SPEED_MPS for v in vel):
        raise MessageError(f"{what}: speed beyond {MAX_SPEED_MPS:g} m/s")


def decode(buf: bytes | bytearray | memoryview) -> Message:
    """Parse one message or raise MessageError; never returns partial data."""
    data = bytes(buf)
    if len(data) < _HEADER.size + _CRC.size:
        raise MessageError(f"too short ({len(data)} bytes)")
    magic, version, mtype, length = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise MessageError(f"bad magic {magic!r}")
    if version != VERSION:
        raise MessageError(f"unsupported version {version}")
    if length > MAX_PAYLOAD:
        raise MessageError(f"payload length {length} above {MAX_PAYLOAD}")
    if len(data) != _HEADER.size + length + _CRC.size:
        raise MessageError(f"length field {length} does not match buffer of {len(data)} bytes")
    (crc,) = _CRC.unpack_from(data, _HEADER.size + length)
    if crc != zlib.crc32(data[: _HEADER.size + length]):
        raise MessageError("checksum mismatch")
    payload = data[_HEADER.size: _HEADER.size + length]
    try:
        kind = MsgType(mtype)
    except ValueError:
        raise MessageError(f"unknown message type {mtype}") from None
    if kind is MsgType.STATE:
        return _decode_state(payload)
    if kind is MsgType.LEADER:
        return _decode_leader(payload)
    if kind is MsgType.GRAPH:
        return _decode_graph(payload)
    return _decode_command(payload)


def _exact(payload: bytes, layout: struct.Struct, what: str) -> tuple:
    if len(payload) != layout.size:
        raise MessageError(f"{what} payload is {len(payload)} bytes, expected {layout.size}")
    return layout.unpack(payload)


def _decode_state(payload: bytes) -> StateMsg:
    f = _exact(payload, _STATE, "state")
    drone_id, seq, t = f[0], f[1], f[2]
    pos, vel, fstate, hops, flags, epoch, path_t = f[3:6], f[6:9], f[9], f[10], f[11], f[12], f[13]
    _finite((t, *pos, *vel, path_t), "state")
    if not 0.0 <= path_t <= MAX_STAMP_S:
        raise MessageError(f"state: path stamp {path_t!r} outside [0, {MAX_STAMP_S:g}]")
    _physical("state", t, pos, vel)
    if drone_id == 0:
        raise MessageError("state: drone id 0")
    try:
        flight_state = FlightState(fstate)
    except ValueError:
        raise MessageError(f"state: unknown flight state {fstate}") from None
    if flags & ~(_STATE_FLAGS_OK | _STATE_FLAGS_SAT):
        raise MessageError(f"state: unknown flag bits {flags:#x}")
    return StateMsg(drone_id, seq, t, tuple(pos), tuple(vel), flight_state, hops,
                    bool(flags & _STATE_FLAGS_OK), bool(flags & _STATE_FLAGS_SAT), epoch, path_t)


def _decode_leader(payload: bytes) -> LeaderMsg:
    f = _exact(payload, _LEADER, "leader")
    _finite(f[1:9], "leader")
    _physical("leader", f[1], f[3:6], f[6:9])
    if abs(f[2]) > MAX_TRAJECTORY_T_S:
        raise MessageError(f"leader: trajectory time {f[2]!r} beyond {MAX_TRAJECTORY_T_S:g} s")
    return LeaderMsg(f[0], f[1], f[2], tuple(f[3:6]), tuple(f[6:9]), f[9])


def _decode_command(payload: bytes) -> CommandMsg:
    if len(payload) < _COMMAND.size:
        raise MessageError(f"command payload is {len(payload)} bytes, expected >= {_COMMAND.size}")
    seq, t, kind_raw, count, epoch, sender_raw, target = _COMMAND.unpack_from(payload)
    _finite((t,), "command")
    if not 0.0 <= t <= MAX_STAMP_S:
        raise MessageError(f"command: timestamp {t!r} outside [0, {MAX_STAMP_S:g}]")
    try:
        kind = CommandKind(kind_raw)
    except ValueError:
        raise MessageError(f"command: unknown kind {kind_raw}") from None
    try:
        sender = CommandSender(sender_raw)
    except ValueError:
        raise MessageError(f"command: unknown sender {sender_raw}") from None
    if len(payload) != _COMMAND.size + count * _OFFSET.size:
        raise MessageError(f"command: {count} offsets do not fit {len(payload)} bytes")
    if count and kind is not CommandKind.FORMATION:
        raise MessageError(f"command: {kind.name} carries offsets")
    offsets = []
    for k in range(count):
        i, *d = _OFFSET.unpack_from(payload, _COMMAND.size + k * _OFFSET.size)
        _finite(tuple(d), f"command offset {k}")
        if any(abs(v) > MAX_OFFSET_M for v in d):
            raise MessageError(f"command offset {k}: beyond {MAX_OFFSET_M:g} m")
        if i == 0:
            raise MessageError("command: offset for drone id 0")
        offsets.append((i, (d[0], d[1], d[2])))
    if len({i for i, _ in offsets}) != len(offsets):
        raise MessageError("command: duplicate drone ids in offsets")
    if kind is CommandKind.FORMATION and not offsets:
        raise MessageError("command: FORMATION without offsets")
    return CommandMsg(seq, t, kind, tuple(offsets), epoch, sender, target)


def _decode_graph(payload: bytes) -> GraphMsg:
    if len(payload) < _GRAPH.size:
        raise MessageError(f"graph payload is {len(payload)} bytes, expected >= {_GRAPH.size}")
    seq, t, epoch, count = _GRAPH.unpack_from(payload)
    _finite((t,), "graph")
    if count == 0:
        raise MessageError("graph: no drones")
    at, rows = _GRAPH.size, []
    for _ in range(count):
        if len(payload) < at + _GRAPH_ROW.size:
            raise MessageError("graph: truncated row")
        i, lead, m = _GRAPH_ROW.unpack_from(payload, at)
        at += _GRAPH_ROW.size
        if len(payload) < at + m * _GRAPH_ID.size:
            raise MessageError(f"graph: drone {i}'s {m} neighbours do not fit")
        nbrs = tuple(_GRAPH_ID.unpack_from(payload, at + k * _GRAPH_ID.size)[0] for k in range(m))
        at += m * _GRAPH_ID.size
        if i == 0 or 0 in nbrs:
            raise MessageError("graph: drone id 0")
        if lead not in (0, 1):
            raise MessageError(f"graph: drone {i}: leader flag {lead}")
        if i in nbrs or list(nbrs) != sorted(set(nbrs)):
            raise MessageError(f"graph: drone {i}: neighbours {list(nbrs)} not sorted, unique, without itself")
        rows.append((i, bool(lead), nbrs))
    if at != len(payload):
        raise MessageError(f"graph: {len(payload) - at} bytes after the last row")
    ids = [i for i, _, _ in rows]
    if ids != sorted(set(ids)):
        raise MessageError("graph: drone ids not sorted and unique")
    known = set(ids)
    for i, _, nbrs in rows:
        if not known.issuperset(nbrs):
            raise MessageError(f"graph: drone {i} hears drones outside the graph")
    return GraphMsg(seq, t, epoch, tuple(rows))


# -- controller diagnostics -------------------------------------------------------------------
DIAG_MAGIC = b"DG"
DIAG_VERSION = 3
"""2: after the link ages, the sender's build version (u8 length + UTF-8), its clock offset to GPS time
(f64 ms, NaN if unknown), the vehicle's battery V and %, GPS fix and satellites, flags (armed, EKF ok), the
failsafe level, then PX4's mode and the failsafe cause (each u8 length + UTF-8). 3: then the failsafe
warnings (causes that do not act: a full disk, a low battery), '; '-joined (u8 length + UTF-8)."""
MAX_VERSION_BYTES = 64
_DIAG = struct.Struct("<2sBHIdBd24d3dB")
_DIAG_LINK = struct.Struct("<Hd")
_F64 = struct.Struct("<d")
_DIAG_VEHICLE = struct.Struct("<ddBBBB")


def _short_text(text: str) -> bytes:
    raw = text.encode()[:255]
    while raw:  # never cut a UTF-8 sequence in half
        try:
            raw.decode()
            break
        except UnicodeDecodeError:
            raw = raw[:-1]
    return bytes([len(raw)]) + raw


class DiagError(ValueError):
    pass


def encode_diag(m: DiagMsg) -> bytes:
    body = _DIAG.pack(DIAG_MAGIC, DIAG_VERSION, m.drone_id, m.seq, m.t, m.phase, m.jitter_ms, *m.phi, *m.d_hat,
                      *m.s, *m.u_sw, *m.command, len(m.link_age_ms))
    body += b"".join(_DIAG_LINK.pack(j, a) for j, a in m.link_age_ms)
    ver = m.version.encode()[:MAX_VERSION_BYTES]
    body += bytes([len(ver)]) + ver + _F64.pack(m.clock_offset_ms)
    body += _DIAG_VEHICLE.pack(m.battery_v, m.battery_pct, m.gps_fix & 0xFF, m.satellites & 0xFF,
                               int(m.armed) | int(m.ekf_ok) << 1, m.failsafe_level & 0xFF)
    body += _short_text(m.px4_mode) + _short_text(m.failsafe_cause) + _short_text(m.warnings)
    return body + _CRC.pack(zlib.crc32(body))


def decode_diag(buf: bytes | bytearray | memoryview) -> DiagMsg:
    data = bytes(buf)
    if len(data) < _DIAG.size + _CRC.size:
        raise DiagError(f"too short ({len(data)} bytes)")
    f = _DIAG.unpack_from(data)
    if f[0] != DIAG_MAGIC or f[1] != DIAG_VERSION:
        raise DiagError("bad magic or version")
    n = f[-1]
    links_end = _DIAG.size + n * _DIAG_LINK.size
    if len(data) < links_end + 1 + _CRC.size:
        raise DiagError("length does not match link count")
    nv = data[links_end]
    if nv > MAX_VERSION_BYTES:
        raise DiagError("version too long")
    at = links_end + 1 + nv + _F64.size + _DIAG_VEHICLE.size
    texts: list[str] = []
    for _ in range(3):
        if at >= len(data) - _CRC.size:
            raise DiagError("length does not match link count and version")
        n_txt = data[at]
        try:
            texts.append(data[at + 1:at + 1 + n_txt].decode())
        except UnicodeDecodeError:
            raise DiagError("text is not UTF-8") from None
        at += 1 + n_txt
    if len(data) != at + _CRC.size:
        raise DiagError("length does not match link count and version")
    (crc,) = _CRC.unpack_from(data, len(data) - _CRC.size)
    if crc != zlib.crc32(data[:-_CRC.size]):
        raise DiagError("checksum mismatch")
    links = tuple(_DIAG_LINK.unpack_from(data, _DIAG.size + k * _DIAG_LINK.size) for k in range(n))
    try:
        ver = data[links_end + 1:links_end + 1 + nv].decode()
    except UnicodeDecodeError:
        raise DiagError("version is not UTF-8") from None
    (clock_ms,) = _F64.unpack_from(data, links_end + 1 + nv)
    bat_v, bat_pct, fix, sats, flags, fs_level = _DIAG_VEHICLE.unpack_from(data, links_end + 1 + nv + _F64.size)
    v = f[7:34]
    return DiagMsg(f[2], f[3], f[4], f[5], f[6], tuple(v[0:6]), tuple(v[6:12]), tuple(v[12:18]), tuple(v[18:24]),
                   (v[24], v[25], v[26]), tuple((int(j), float(a)) for j, a in links), ver, clock_ms, texts[0],
                   bool(flags & 1), bat_v, bat_pct, fix, sats, bool(flags & 2), fs_level, texts[1], texts[2])
