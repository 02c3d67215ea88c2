"""Fuzzed decoders: never a crash, always the decoder's own clear error, nothing good lost.

Extends (does not repeat) tests/agent/test_messages.py (round trip, bit flips, truncation, random
bytes) and tests/sitl/test_vehicle_core.py (command sequences): here the frames carry a *valid*
CRC around a hostile payload (so the checks behind the CRC are reached), the agent core keeps its
last good neighbour through a storm of garbage, configs/scenarios are mutated leaf by leaf, the SITL
MAVLink parser gets mutated frames, replay logs get torn and garbled lines, and the chaos spec file
gets arbitrary JSON. Example budgets are bounded so the whole file runs in a few seconds in CI.
"""

from __future__ import annotations

import copy
import json
import socket
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from agent.config import ConfigError, parse_config
from agent.io.chaos_bus import ChaosError, ChaosSpec
from agent.io.log_format import LogFormatError, read_records
from agent.io.messages import DiagError, MessageError, decode, decode_diag, encode
from agent.runtime.types import Phase, StateMsg
from agent.scenario import ScenarioError, parse_scenario
from sitl.geo import DEFAULT_SWARM_ORIGIN, SwarmFrame
from sitl.link import VehicleLink
from sitl.vehicle import VehicleCore
from tests.agent.stepped import SteppedSwarm

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "configs/experiments/paper-gust-7.yaml"
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
pytestmark = pytest.mark.timeout(120)

json_leaf = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                      st.text(max_size=12))
json_any = st.recursive(json_leaf, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c,
                                                                                         max_size=4), max_leaves=12)


def framed(mtype: int, payload: bytes, version: int = 1) -> bytes:
    body = struct.pack("<2sBBH", b"DS", version, mtype, len(payload)) + payload
    return body + struct.pack("<I", zlib.crc32(body))


# -- Zenoh wire messages -----------------------------------------------------------------------

@FUZZ
@given(mtype=st.integers(0, 6), payload=st.binary(max_size=300))
def test_valid_crc_around_any_payload_is_a_message_or_a_message_error(mtype, payload):
    try:
        msg = decode(framed(mtype, payload))
    except MessageError as exc:
        assert str(exc)  # says which check failed
        return
    assert encode(msg) == framed(mtype, payload)  # accepted only if it is exactly a canonical message


def _state(seq: int, x: float) -> StateMsg:
    return StateMsg(1, seq, 1000.0 + seq, (x, 0.0, -10.0), (0.0, 0.0, 0.0), Phase.FORMATION, 1, True, False)


@FUZZ
@given(garbage=st.lists(st.binary(max_size=120), min_size=1, max_size=30))
def test_garbage_between_good_states_loses_nothing_good(garbage):
    from agent.scenario import load_scenario

    swarm = SteppedSwarm(load_scenario(PAPER))
    core = swarm.cores[2]  # hears drone 1
    good = encode(_state(7, 3.5))
    t = 50.0
    for buf in [good, *garbage]:
        try:
            msg = decode(buf)
        except MessageError:
            continue  # the bus counts and drops it
        core.on_peer(msg, t)
        t += 0.01
    slot = core.neighbours.slot(1)
    assert slot is not None and slot.msg.seq >= 7
    if slot.msg.seq == 7:
        assert slot.msg.position == (3.5, 0.0, -10.0)
    assert 1 in core.neighbours.fresh(t)  # still flying on it, within its timeout


@FUZZ
@given(payload=st.binary(max_size=400))
def test_diag_decoder_raises_only_diag_error(payload):
    data = payload + struct.pack("<I", zlib.crc32(payload))
    for buf in (payload, data):
        try:
            decode_diag(buf)
        except DiagError as exc:
            assert str(exc)


# -- configs and scenarios ---------------------------------------------------------------------

def _leaves(obj: Any, path: tuple = ()) -> list[tuple]:
    if isinstance(obj, dict):
        return [p for k, v in obj.items() for p in _leaves(v, (*path, k))] or [path]
    if isinstance(obj, list):
        return [p for k, v in enumerate(obj) for p in _leaves(v, (*path, k))] or [path]
    return [path]


def _set(obj: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    obj[path[0]] = _set(obj[path[0]], path[1:], value)
    return obj


BASE_CONFIG = yaml.safe_load((ROOT / "configs/drone-2.yaml").read_text())
BASE_SCENARIO = yaml.safe_load(PAPER.read_text())


@FUZZ
@given(data=st.data(), value=json_any)
def test_mutated_config_is_a_plan_or_a_config_error_naming_fields(data, value):
    cfg = copy.deepcopy(BASE_CONFIG)
    path = data.draw(st.sampled_from(_leaves(cfg)))
    cfg = _set(cfg, path, value)
    try:
        parse_config(cfg, ROOT / "configs", "fuzz.yaml")
    except ConfigError as exc:
        assert exc.errors and all(loc and msg for loc, msg in exc.errors)


@FUZZ
@given(value=json_any)
def test_arbitrary_config_document_is_rejected_cleanly(value):
    try:
        parse_config(value, ROOT / "configs", "fuzz.yaml")
    except ConfigError as exc:
        assert exc.errors


@FUZZ
@given(data=st.data(), value=json_any)
def test_mutated_scenario_is_a_scenario_or_a_scenario_error(data, value):
    scn = copy.deepcopy(BASE_SCENARIO)
    path = data.draw(st.sampled_from(_leaves(scn)))
    scn = _set(scn, path, value)
    try:
        parse_scenario(scn, "fuzz")
    except ScenarioError as exc:
        assert str(exc)


# -- MAVLink into the SITL stub ----------------------------------------------------------------

@pytest.fixture(scope="module")
def link():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    home = SwarmFrame(DEFAULT_SWARM_ORIGIN).to_geodetic((0.0, 0.0, 0.0))
    # Replies go to a port nobody listens on (the discard port on loopback): never another host.
    vl = VehicleLink(VehicleCore(1), home, sock, ("127.0.0.1", 9))
    yield vl
    sock.close()


def _frames() -> list[bytes]:
    m = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    m.robust_parsing = True
    msgs = [mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
            mavlink.MAVLink_command_long_message(1, 1, 22, 0, *([float("nan")] * 7)),
            mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 2503, 0, 0, 0, 1.0, 2.0, 0.5,
                                                                  0, 0, 0, 0, 0),
            mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)]
    return [msg.pack(m) for msg in msgs]


FRAMES = _frames()


@FUZZ
@given(k=st.integers(0, len(FRAMES) - 1), flips=st.lists(st.tuples(st.integers(0, 80), st.integers(0, 7)),
                                                          max_size=4), tail=st.binary(max_size=40),
       cut=st.integers(0, 80))
def test_sitl_mavlink_parser_survives_mutated_frames(link, k, flips, tail, cut):
    b = bytearray(FRAMES[k])
    for pos, bit in flips:
        if pos < len(b):
            b[pos] ^= 1 << bit
    link.on_datagram(bytes(b[: max(1, cut)]) + tail)
    link.on_datagram(bytes(b))
    sp = link.core.offboard_sp
    assert sp is None or sp.velocity is None or all(np.isfinite(sp.velocity))


# -- replay logs and the chaos spec ------------------------------------------------------------

@FUZZ
@given(lines=st.lists(st.one_of(json_any.map(json.dumps), st.text(max_size=40)), max_size=8),
       torn=st.booleans())
def test_replay_log_reader_stops_cleanly_on_torn_or_garbled_lines(tmp_path_factory, lines, torn):
    p = tmp_path_factory.mktemp("log") / "seg.jsonl"
    text = "".join(line.replace("\n", " ") + "\n" for line in lines)
    p.write_text(text[:-1] if torn and text else text)
    try:
        out = list(read_records(p))
    except LogFormatError as exc:  # a line that parses but is no record: named, never another error
        assert str(exc).startswith(str(p))
        return
    assert len(out) <= len(lines)


@FUZZ
@given(value=json_any)
def test_chaos_spec_accepts_only_what_it_understands(value):
    try:
        spec = ChaosSpec.parse(value)
    except ChaosError as exc:
        assert str(exc)
        return
    assert 0 <= spec.loss <= 1 and 0 <= spec.delay_s <= 10
