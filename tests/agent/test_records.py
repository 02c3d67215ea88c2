"""The tick record's codec: by field name and type, bit-exact through JSON, every error named by path."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.io.log_format import from_line, to_line
from agent.records import tick as rt
from agent.records.codec import RecordError, decode, encode
from agent.records.tick import TickRecord
from agent.runtime.failsafe import Level, Verdict
from agent.runtime.state_machine import Action, ActionKind, Transition
from agent.runtime.types import Phase

floats = st.floats(allow_nan=False, allow_infinity=True, width=64)
any_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
vec3 = st.tuples(any_floats, any_floats, any_floats)
state = st.tuples(vec3, vec3)
ids = st.integers(1, 300)
vec6 = st.tuples(*([any_floats] * 6))

heard = st.builds(rt.HeardState, seq=st.integers(0, 2**32 - 1), sent_t=floats, recv_t=floats, age_s=floats,
                  transit_s=floats, position=vec3, velocity=vec3, fresh=st.booleans(),
                  phase=st.none() | st.sampled_from(Phase), hops_to_leader=st.none() | st.integers(0, 255),
                  trajectory_t=st.none() | floats)
diag = st.builds(rt.LawDiagnostics, phi=st.none() | vec6, d_hat=st.none() | vec6, s=st.none() | vec6,
                 u_sw=st.none() | vec6, u_eq=st.none() | vec6,
                 phi_clamped=st.none() | st.booleans(), d_hat_clamped=st.none() | st.booleans())
step = st.builds(rt.ControlStep, n=st.integers(1, 10**9), reset=st.booleans(),
                 inputs=st.builds(rt.ControlInputs, own=state, neighbours=st.dictionaries(ids, state, max_size=4),
                                  leader=st.none() | state, offsets=st.dictionaries(ids, vec3, max_size=6)),
                 output=st.builds(rt.ControlOutput, velocity=vec3, valid=st.booleans(), saturated=st.booleans(),
                                  xi=vec6, diagnostics=diag))
records = st.builds(
    TickRecord, drone_id=ids, seq=st.integers(1, 10**9), t=floats, wall=floats, late_s=floats,
    phase=st.sampled_from(Phase),
    own=st.builds(rt.OwnSample, position=vec3, velocity=vec3, position_t=st.none() | floats,
                  velocity_t=st.none() | floats, age_s=st.none() | floats),
    neighbours=st.dictionaries(ids, heard, max_size=4), leader=st.none() | heard,
    hops_to_leader=st.integers(0, 255),
    failsafe=st.builds(rt.Failsafe, verdict=st.sampled_from(Verdict), reason=st.text(max_size=20),
                       level=st.sampled_from(Level), cause=st.text(max_size=20), previous_level=st.sampled_from(Level)),
    control=st.none() | step, setpoint=st.none() | vec3,
    guard=st.none() | st.builds(rt.GuardOutcome, separation_active=st.booleans(), fence_active=st.booleans(),
                                limited=st.booleans(), closest_m=floats),
    report=state, controller_ok=st.booleans(), saturated=st.booleans(),
    transitions=st.lists(st.builds(Transition, t=floats, source=st.sampled_from(Phase),
                                   target=st.sampled_from(Phase), reason=st.text(max_size=20)),
                         max_size=3).map(tuple),
    actions=st.lists(st.builds(Action, kind=st.sampled_from(ActionKind), altitude_m=st.none() | floats),
                     max_size=2).map(tuple),
    battery_pct=st.none() | floats)


def same(a: object, b: object) -> bool:
    """Equal, NaN equal to NaN (JSON has one NaN), the sign of zero kept."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, tuple | list):
        return isinstance(b, tuple | list) and len(a) == len(b) and all(map(same, a, b))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    return a == b and type(a) is type(b)


@settings(max_examples=150, deadline=None)
@given(records)
def test_any_record_survives_a_log_line_bit_for_bit(rec: TickRecord) -> None:
    back = from_line(json.loads(to_line(rec)))
    assert isinstance(back, TickRecord) and same(back, rec)


def test_decoding_names_the_field_that_does_not_fit() -> None:
    rec = _minimal()
    good = encode(rec)
    bad = json.loads(json.dumps(good))
    bad["own"]["position"][1] = "north"
    with pytest.raises(RecordError, match=r"^TickRecord\.own\.position\[1\]: expected float, got str$"):
        decode(TickRecord, bad)
    bad = json.loads(json.dumps(good))
    bad["phase"] = "CRUISING"
    with pytest.raises(RecordError, match=r"TickRecord\.phase: 'CRUISING' is not a Phase"):
        decode(TickRecord, bad)
    bad = json.loads(json.dumps(good))
    bad["neighbours"] = {"two": bad["leader"]}
    with pytest.raises(RecordError, match=r"TickRecord\.neighbours\.two: key 'two' is not int"):
        decode(TickRecord, bad)
    bad = json.loads(json.dumps(good))
    bad["hops_to_leader"] = True  # a bool is not an int here
    with pytest.raises(RecordError, match="hops_to_leader: expected int, got bool"):
        decode(TickRecord, bad)


def test_a_field_added_later_reads_old_records_as_its_default_and_new_fields_are_refused() -> None:
    old = encode(_minimal())
    del old["battery_pct"], old["transitions"]  # as a record written before those fields existed
    rec = decode(TickRecord, old)
    assert rec.battery_pct is None and rec.transitions == ()
    del old["seq"]
    with pytest.raises(RecordError, match="TickRecord: missing field seq"):
        decode(TickRecord, old)
    newer = encode(_minimal()) | {"px4_mode": "OFFBOARD"}
    with pytest.raises(RecordError, match="has no field px4_mode"):
        decode(TickRecord, newer)


def _minimal() -> TickRecord:
    z = (0.0, 0.0, 0.0)
    lead = rt.HeardState(3, 1.8e9, 100.0, 0.01, 0.0, z, z, True, trajectory_t=1.5)
    return TickRecord(1, 1, 100.0, 1.8e9, 0.0, Phase.FORMATION, rt.OwnSample(z, z, 99.99, 99.99, 0.01), {}, lead, 1,
                      rt.Failsafe(Verdict.OK, "inputs fresh", Level.OK, "formation inputs complete", Level.OK),
                      None, z, None, (z, z), True, False)
