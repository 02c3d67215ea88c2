"""Wire format: round trips, and a decoder that rejects anything malformed."""

from __future__ import annotations

import contextlib
import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.io.messages import (
    CommandKind,
    CommandMsg,
    GraphMsg,
    LeaderMsg,
    MessageError,
    Phase,
    StateMsg,
    decode,
    encode,
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
vec = st.tuples(finite, finite, finite)

states = st.builds(StateMsg, drone_id=st.integers(1, 65535), seq=st.integers(0, 2**32 - 1), t=finite,
                   position=vec, velocity=vec, flight_state=st.sampled_from(Phase),
                   hops_to_leader=st.integers(0, 255), controller_ok=st.booleans(), saturated=st.booleans())
leaders = st.builds(LeaderMsg, seq=st.integers(0, 2**32 - 1), t=finite, trajectory_t=finite, position=vec,
                    velocity=vec)
mode_cmds = st.builds(CommandMsg, seq=st.integers(0, 2**32 - 1), t=finite,
                      kind=st.sampled_from([k for k in CommandKind if k is not CommandKind.FORMATION]))
formation_cmds = st.builds(
    CommandMsg, seq=st.integers(0, 2**32 - 1), t=finite, kind=st.just(CommandKind.FORMATION),
    offsets=st.dictionaries(st.integers(1, 65535), vec, min_size=1, max_size=20).map(lambda d: tuple(d.items())))


@st.composite
def graph_msgs(draw: st.DrawFn) -> GraphMsg:
    ids = sorted(draw(st.sets(st.integers(1, 65535), min_size=1, max_size=16)))
    rows = tuple((i, draw(st.booleans()), tuple(sorted(draw(st.sets(st.sampled_from(ids), max_size=4)) - {i})))
                 for i in ids)
    return GraphMsg(draw(st.integers(0, 2**32 - 1)), draw(finite), draw(st.integers(0, 2**32 - 1)), rows)


messages = st.one_of(states, leaders, mode_cmds, formation_cmds, graph_msgs())


@given(messages)
def test_round_trip(msg):
    assert decode(encode(msg)) == msg


def test_state_message_is_small():
    m = StateMsg(1, 2, 3.0, (1, 2, 3), (4, 5, 6), Phase.FORMATION, 1, True, False)
    assert len(encode(m)) == 6 + 65 + 4


@given(messages, st.data())
@settings(max_examples=300)
def test_any_single_bit_flip_is_rejected(msg, data):
    buf = bytearray(encode(msg))
    bit = data.draw(st.integers(0, len(buf) * 8 - 1))
    buf[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(MessageError):
        decode(bytes(buf))


@given(messages, st.data())
def test_truncation_and_extension_are_rejected(msg, data):
    buf = encode(msg)
    cut = data.draw(st.integers(0, len(buf) - 1))
    with pytest.raises(MessageError):
        decode(buf[:cut])
    with pytest.raises(MessageError):
        decode(buf + b"\x00")


@given(st.binary(max_size=200))
def test_random_bytes_never_crash(buf):
    with contextlib.suppress(MessageError):
        decode(buf)


def _forge(mtype: int, payload: bytes, version: int = 1, magic: bytes = b"DS") -> bytes:
    body = struct.pack("<2sBBH", magic, version, mtype, len(payload)) + payload
    return body + struct.pack("<I", zlib.crc32(body))


def test_checks_name_what_failed():
    good = encode(LeaderMsg(1, 1.0, 0.0, (0, 0, -10), (1, 0, 0)))
    payload = good[6:-4]
    cases = {
        "bad magic": _forge(2, payload, magic=b"XX"),
        "unsupported version": _forge(2, payload, version=2),
        "unknown message type": _forge(9, payload),
        "leader payload": _forge(2, payload[:-8]),
        "non-finite": _forge(2, struct.pack("<Idd3d3d", 1, 1.0, float("nan"), 0, 0, 0, 0, 0, 0)),
        "unknown flight state": _forge(1, struct.pack("<HId3d3dBBB", 1, 1, 0.0, *[0.0] * 6, 99, 1, 0)),
        "drone id 0": _forge(1, struct.pack("<HId3d3dBBB", 0, 1, 0.0, *[0.0] * 6, 1, 1, 0)),
        "unknown kind": _forge(3, struct.pack("<IdBB", 1, 0.0, 77, 0)),
        "carries offsets": _forge(3, struct.pack("<IdBB", 1, 0.0, int(CommandKind.LAND), 1)
                                  + struct.pack("<H3d", 1, 0, 0, 0)),
        "FORMATION without offsets": _forge(3, struct.pack("<IdBB", 1, 0.0, int(CommandKind.FORMATION), 0)),
        "duplicate": _forge(3, struct.pack("<IdBB", 1, 0.0, int(CommandKind.FORMATION), 2)
                            + struct.pack("<H3d", 1, 0, 0, 0) * 2),
    }
    for text, buf in cases.items():
        with pytest.raises(MessageError, match=text):
            decode(buf)


def test_encoder_refuses_offsets_on_a_mode_command():
    with pytest.raises(ValueError):
        encode(CommandMsg(1, 0.0, CommandKind.START, ((1, (0.0, 0.0, 0.0)),)))


def test_graph_rows_must_name_drones_of_the_graph():
    bad = GraphMsg(1, 0.0, 1, ((2, True, ()), (3, False, (9,))))
    with pytest.raises(MessageError, match="outside the graph"):
        decode(encode(bad))
    with pytest.raises(MessageError, match="not sorted"):
        decode(encode(GraphMsg(1, 0.0, 1, ((2, True, (3, 3)), (3, True, ())))))
    with pytest.raises(MessageError, match="no drones"):
        decode(encode(GraphMsg(1, 0.0, 1, ())))
