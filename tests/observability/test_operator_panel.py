"""The operator's panels: per-drone status (PX4 mode, armed, battery, GPS, EKF, links, failsafe, clock, version)
and the map, from the wire into the recording."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

from agent.io.messages import DiagMsg, Phase, StateMsg, decode_diag, encode, encode_diag
from agent.io.vehicle_watch import VehicleWatch
from agent.observability.dashboard import Dashboard
from agent.observability.operator_panel import status_markdown, status_row
from agent.observability.rrd import file_sink, new_stream, read_rrd

Z6 = (0.0,) * 6


def _diag(i: int, **kw) -> DiagMsg:
    base = dict(drone_id=i, seq=1, t=1.8e9, phase=7, jitter_ms=0.1, phi=Z6, d_hat=Z6, s=Z6, u_sw=Z6,
                command=(0.0, 0.0, 0.0), link_age_ms=((1, 35.0),), version="0.1.0+gabc", clock_offset_ms=3.0,
                px4_mode="HOLD", armed=True, battery_v=15.1, battery_pct=41.0, gps_fix=6, satellites=17,
                ekf_ok=True, failsafe_level=2, failsafe_cause="neighbours [1] stale")
    base.update(kw)
    return DiagMsg(**base)  # type: ignore[arg-type]


def test_diag_carries_the_vehicle_and_failsafe():
    m = _diag(2)
    assert decode_diag(encode_diag(m)) == m
    long = _diag(2, failsafe_cause="é" * 200)  # cut at 255 bytes, never inside a UTF-8 sequence
    assert decode_diag(encode_diag(long)).failsafe_cause == "é" * 127


def test_status_row_and_table():
    st = StateMsg(2, 5, 1.8e9, (1.0, 2.0, -5.0), (0.0, 0.0, 0.0), Phase.FAILSAFE_HOLD, 1, True, False)
    row = status_row(2, st, _diag(2), 0.1)
    assert row == ["2", "FAILSAFE_HOLD", "HOLD", "yes", "15.1 V 41 %", "fix 6, 17 sats", "ok", "1:35",
                   "hold (neighbours [1] stale)", "+3 ms", "0.1.0+gabc"]
    assert status_row(2, st, None, 5.0)[1] == "STALE 5 s"
    md = status_markdown([row])
    assert md.splitlines()[0].startswith("| drone | phase | PX4 mode") and "| hold (neighbours [1] stale) |" in md


def test_dashboard_draws_status_and_map(tmp_path: Path):
    rec = new_stream("panel-test")
    out = tmp_path / "p.rrd"
    rec.set_sinks(file_sink(str(out)))
    dash = Dashboard(rec, "sw")
    st = StateMsg(2, 5, 1.8e9, (10.0, 20.0, -5.0), (0.0, 0.0, 0.0), Phase.FORMATION, 1, True, False)
    dash.on_sample("sw/drone/2/state", encode(st))
    dash.on_sample("sw/drone/2/diag", encode_diag(_diag(2)))
    dash.pump(1.8e9)
    rec.flush()
    rec.disconnect()
    ent = read_rrd(out)
    text = "".join(str(x) for rows in ent["/status"].values() for x in rows)
    assert "neighbours [1] stale" in text and "HOLD" in text and "15.1 V 41 %" in text
    lat_lon = ent["/map/drones"]["GeoPoints:positions"]
    (lat, lon), = (tuple(p) for p in lat_lon[0])
    # 10 m north, 20 m east of the default origin (PX4 SITL's home, 47.397742 N 8.545594 E).
    assert abs(lat - 47.397742 - 10 / 111_195) < 2e-6 and abs(lon - 8.545594 - 20 / 75_300) < 2e-5


def test_vehicle_watch_keeps_the_latest_of_each_stream():
    w = VehicleWatch(1)
    assert math.isnan(w.info().battery_pct) and not w.info().ekf_ok
    w.on("battery", SimpleNamespace(remaining_percent=80.0, voltage_v=16.0), 0.0)
    w.on("gps", SimpleNamespace(fix_type=6, num_satellites=12), 0.0)
    w.on("health", SimpleNamespace(is_local_position_ok=True, is_global_position_ok=True, is_home_position_ok=True),
         0.0)
    w.on("mode", SimpleNamespace(name="OFFBOARD"), 0.0)
    w.on("armed", True, 0.0)
    w.on("clock", 1_000_000_000_000_000, 1_000_000_000.004)  # 4 ms ahead of GPS time
    i = w.info()
    assert (i.battery_pct, i.battery_v, i.gps_fix, i.satellites, i.ekf_ok, i.mode, i.armed) == \
        (80.0, 16.0, 6, 12, True, "OFFBOARD", True)
    assert abs(i.clock_offset_ms - 4.0) < 0.01 and w.battery_pct == 80.0


def test_dashboard_measures_publish_to_stream_latency():
    import time

    dash = Dashboard(new_stream("latency-test"), "sw")
    sent = time.time() - 0.3  # a state stamped 300 ms ago by its drone
    dash.on_sample("sw/drone/1/state", encode(StateMsg(1, 1, sent, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0),
                                                       Phase.FORMATION, 1, True, False)))
    dash.pump(time.time(), flush=False)
    assert not dash.stream_latency_s  # not yet handed to the viewer
    dash.pump(time.time(), flush=True)
    (lat,) = dash.stream_latency_s
    assert 0.3 <= lat < 1.0
