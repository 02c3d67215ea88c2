"""Wire format: round trips, and a decoder that rejects anything malformed."""

from __future__ import annotations

import contextlib
import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.io.messages import (
    MAX_OFFSET_M,
    MAX_POSITION_M,
    MAX_SPEED_MPS,
    MAX_STAMP_S,
    CommandKind,
    CommandMsg,
    CommandSender,
    GraphMsg,
    LeaderMsg,
    MessageError,
    Phase,
    StateMsg,
    decode,
    encode,
)


def _num(lim: float) -> st.SearchStrategy[float]:
    return st.floats(-lim, lim, allow_nan=False, allow_infinity=False, width=64)


stamp = st.floats(0.0, MAX_STAMP_S, allow_nan=False, width=64)
pos = st.tuples(_num(MAX_POSITION_M), _num(MAX_POSITION_M), _num(MAX_POSITION_M))
vel = st.tuples(_num(MAX_SPEED_MPS), _num(MAX_SPEED_MPS), _num(MAX_SPEED_MPS))
off = st.tuples(_num(MAX_OFFSET_M), _num(MAX_OFFSET_M), _num(MAX_OFFSET_M))
epoch = st.integers(0, 2**32 - 1)

states = st.builds(StateMsg, drone_id=st.integers(1, 65535), seq=st.integers(0, 2**32 - 1), t=stamp,
                   position=pos, velocity=vel, flight_state=st.sampled_from(Phase),
                   hops_to_leader=st.integers(0, 255), controller_ok=st.booleans(), saturated=st.booleans(),
                   epoch=epoch, path_t=stamp)
leaders = st.builds(LeaderMsg, seq=st.integers(0, 2**32 - 1), t=stamp, trajectory_t=_num(1e7), position=pos,
                    velocity=vel, epoch=epoch)
mode_cmds = st.builds(CommandMsg, seq=st.integers(0, 2**32 - 1), t=stamp,
                      kind=st.sampled_from([k for k in CommandKind if k is not CommandKind.FORMATION]),
                      epoch=epoch, sender=st.sampled_from(CommandSender), target=st.integers(0, 65535))
formation_cmds = st.builds(
    CommandMsg, seq=st.integers(0, 2**32 - 1), t=stamp, kind=st.just(CommandKind.FORMATION),
    offsets=st.dictionaries(st.integers(1, 65535), off, min_size=1, max_size=20).map(lambda d: tuple(d.items())),
    epoch=epoch)


@st.composite
def graph_msgs(draw: st.DrawFn) -> GraphMsg:
    ids = sorted(draw(st.sets(st.integers(1, 65535), min_size=1, max_size=16)))
    rows = tuple((i, draw(st.booleans()), tuple(sorted(draw(st.sets(st.sampled_from(ids), max_size=4)) - {i})))
                 for i in ids)
    return GraphMsg(draw(st.integers(0, 2**32 - 1)), draw(stamp), draw(st.integers(0, 2**32 - 1)), rows)


messages = st.one_of(states, leaders, mode_cmds, formation_cmds, graph_msgs())


@pytest.mark.parametrize("bad", [
    StateMsg(1, 1, 1.7e9, (1e300, 0, 0), (0, 0, 0), Phase.FORMATION, 1, True, False),
    StateMsg(1, 1, 1e300, (0, 0, 0), (0, 0, 0), Phase.FORMATION, 1, True, False),
    StateMsg(1, 1, -5.0, (0, 0, 0), (0, 0, 0), Phase.FORMATION, 1, True, False),
    LeaderMsg(1, 1.7e9, 0.0, (0, 0, -10), (1e6, 0, 0)),
    LeaderMsg(1, 1.7e9, 1e300, (0, 0, -10), (1, 0, 0)),
    CommandMsg(1, 1e300, CommandKind.LAND),
    CommandMsg(1, 1.7e9, CommandKind.FORMATION, ((1, (1e9, 0.0, 0.0)),)),
])
def test_decoder_rejects_physically_impossible_values(bad):
    """Issue 17, item 1: the decoder accepted 1e300 m positions, a 1e6 m/s leader, t = 1e300."""
    with pytest.raises(MessageError):
        decode(encode(bad))


@given(messages)
def test_round_trip(msg):
    assert decode(encode(msg)) == msg


def test_state_message_is_small():
    m = StateMsg(1, 2, 3.0, (1, 2, 3), (4, 5, 6), Phase.FORMATION, 1, True, False)
    assert len(encode(m)) == 6 + 77 + 4  # payload: 65 bytes of state, the u32 epoch, the f64 path stamp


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


def _forge(mtype: int, payload: bytes, version: int = 2, magic: bytes = b"DS") -> bytes:
    body = struct.pack("<2sBBH", magic, version, mtype, len(payload)) + payload
    return body + struct.pack("<I", zlib.crc32(body))


def test_checks_name_what_failed():
    good = encode(LeaderMsg(1, 1.0, 0.0, (0, 0, -10), (1, 0, 0)))
    payload = good[6:-4]
    cases = {
        "bad magic": _forge(2, payload, magic=b"XX"),
        "unsupported version": _forge(2, payload, version=1),
        "unknown message type": _forge(9, payload),
        "leader payload": _forge(2, payload[:-8]),
        "non-finite": _forge(2, struct.pack("<Idd3d3dI", 1, 1.0, float("nan"), 0, 0, 0, 0, 0, 0, 7)),
        "unknown flight state": _forge(1, struct.pack("<HId3d3dBBBId", 1, 1, 0.0, *[0.0] * 6, 99, 1, 0, 7, 0.0)),
        "drone id 0": _forge(1, struct.pack("<HId3d3dBBBId", 0, 1, 0.0, *[0.0] * 6, 1, 1, 0, 7, 0.0)),
        "unknown kind": _forge(3, struct.pack("<IdBBIBH", 1, 0.0, 77, 0, 7, 1, 0)),
        "unknown sender": _forge(3, struct.pack("<IdBBIBH", 1, 0.0, int(CommandKind.LAND), 0, 7, 9, 0)),
        "carries offsets": _forge(3, struct.pack("<IdBBIBH", 1, 0.0, int(CommandKind.LAND), 1, 7, 1, 0)
                                  + struct.pack("<H3d", 1, 0, 0, 0)),
        "FORMATION without offsets": _forge(3, struct.pack("<IdBBIBH", 1, 0.0, int(CommandKind.FORMATION), 0,
                                                           7, 1, 0)),
        "duplicate": _forge(3, struct.pack("<IdBBIBH", 1, 0.0, int(CommandKind.FORMATION), 2, 7, 1, 0)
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
