"""The stub's MAVLink shell in pieces, without sockets: stream schedule, parameters, battery."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.battery import Battery
from sitl.link.params import decode_value, encode_value
from sitl.link.streams import StreamSchedule, next_on_grid
from sitl.params import PARAM_INT32, PARAM_REAL32, ParamStore
from sitl.vehicle import VehicleCore

POS = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
HB = mavlink.MAVLINK_MSG_ID_HEARTBEAT


def sent_steps(s: StreamSchedule, mid: int, steps: int, dt: float = 0.005) -> list[int]:
    return [k for k in range(steps) if mid in s.due(k * dt)]


def test_streams_go_out_on_their_grid_at_the_vehicle_phase() -> None:
    s = StreamSchedule({POS: 50.0, HB: 1.0}, phase_s=0.010)
    got = sent_steps(s, POS, 41)
    assert got == [2, 6, 10, 14, 18, 22, 26, 30, 34, 38]  # 10 ms + k x 20 ms, in 5 ms steps
    s.set_rate(POS, 25.0, 0.2)                           # a new rate keeps the phase: 10 ms + k x 40 ms
    assert next_on_grid(0.2, 0.04, 0.010) == pytest.approx(0.21)
    assert s.rate_hz(POS) == 25.0 and s.interval_s(POS) == pytest.approx(0.04)


def test_a_stopped_stream_is_never_due_and_a_stall_does_not_burst() -> None:
    s = StreamSchedule({POS: 50.0})
    s.set_rate(POS, 0.0, 0.0)
    assert s.interval_s(POS) is None and s.rates() == {} and s.due(10.0) == []
    s.set_rate(POS, 50.0, 0.0)
    assert s.due(0.0) == [POS]
    assert s.due(1.0) == [POS]      # 1 s stalled: one message, not 50
    assert s.due(1.005) == []       # and back on the grid (next at 1.02 s)
    assert s.due(1.02) == [POS]


def test_param_store_types_and_unknown_names() -> None:
    p = ParamStore(overrides={"COM_OBL_RC_ACT": 4.7, "COM_OF_LOSS_T": 0.5})
    assert p.get("COM_OBL_RC_ACT") == 4.0 and p.type_of("COM_OBL_RC_ACT") == PARAM_INT32
    assert p.get("COM_OF_LOSS_T") == 0.5 and p.type_of("COM_OF_LOSS_T") == PARAM_REAL32
    assert not p.set("NO_SUCH_PARAM", 1.0) and "NO_SUCH_PARAM" not in p
    assert p.names() == sorted(p.names()) and len(p) == len(p.names())
    with pytest.raises(KeyError):
        ParamStore(overrides={}).get("NO_SUCH_PARAM")


@pytest.mark.parametrize("value", [0.0, 1.0, 3.0, 10040.0, -7.0])
def test_int32_parameters_travel_bytewise(value: float) -> None:
    raw = encode_value(value, PARAM_INT32)
    assert decode_value(raw, PARAM_INT32) == value
    assert raw != value or value == 0.0  # the bits of the integer, not its value as a float
    assert encode_value(2.5, PARAM_REAL32) == 2.5 == decode_value(2.5, PARAM_REAL32)


def test_each_core_has_its_own_home_altitude() -> None:
    """The shell never writes a core's class attributes: a home altitude belongs to one vehicle."""
    a, b = VehicleCore(1, home_alt_m=488.0), VehicleCore(2, home_alt_m=500.0)
    assert (a.home_alt_m, b.home_alt_m, VehicleCore(3).home_alt_m) == (488.0, 500.0, 0.0)
    assert a.params.get("MAV_SYS_ID") == 1.0 and b.params.get("MAV_SYS_ID") == 2.0


def test_battery_drains_only_while_armed() -> None:
    b = Battery()
    b.step(60.0, armed=False)
    assert b.remaining_pct == 100.0 and b.voltage_mv == 16200
    b.step(60.0, armed=True)
    assert b.remaining_pct == pytest.approx(99.0) and b.voltage_mv == 16188
    b.step(1e6, armed=True)
    assert b.remaining_pct == 0.0 and b.voltage_mv == 15000
