"""Onboard flight log: what is written (.rrd read back, replay log), verify bit-exact, tamper, rotation,
queue overflow, no-rerun mode."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agent.io.log_format import GapRecord, SegmentHeader, decode_value, encode_value, read_records, segments
from agent.io.messages import DiagError, DiagMsg, decode_diag, encode_diag
from agent.observability.replay import load_drone, verify_drone, verify_flight
from agent.observability.rrd import read_rrd, recording_ids, series
from agent.records.tick import TickRecord
from agent.version import version
from tests.observability.flights import LoggedSwarm, in_formation, open_log

pytestmark = pytest.mark.timeout(60)


def ticks(d: Path) -> list[TickRecord]:
    return [r for s in segments(d) for r in read_records(s) if isinstance(r, TickRecord)]


def steps(d: Path) -> list[TickRecord]:
    return [r for r in ticks(d) if r.control is not None]


def test_every_drone_logs_every_tick_and_step(flight):
    d, f = flight
    for i, lg in f.loggers.items():
        assert lg.dropped == 0 and lg.write_errors == 0
        dd = d / f"drone-{i}"
        tk = ticks(dd)
        assert len(tk) == round((f.swarm.now - 100.0) / f.swarm.dt)
        assert len(steps(dd)) == sum(t.phase.name == "FORMATION" for t in tk) > 250
        header = next(read_records(segments(dd)[0]))
        assert isinstance(header, SegmentHeader) and header.flight_id == "test-flight" and header.drone_id == i
        assert header.agent_version == version()  # which build wrote it
        # The transitions the state machine made are in the log, in order.
        tr = [(x.source.name, x.target.name) for t in tk for x in t.transitions]
        assert ("HOVER", "FORMATION") in tr and tr[0][0] == "CONNECTING"


def test_tick_record_holds_inputs_outputs_and_internals(flight):
    d, _f = flight
    s = steps(d / "drone-5")[-1]
    assert s.control is not None
    assert set(s.control.inputs.neighbours) == {2, 3}  # drone 5 listens to 2 and 3 in the paper graph
    assert s.control.inputs.leader is None  # and does not see the leader
    diag = s.control.output.diagnostics
    assert all(v is not None and len(v) == 6 for v in (diag.phi, diag.d_hat, diag.s, diag.u_sw))
    assert set(s.neighbours) == {2, 3} and all(0 <= h.age_s <= 0.05 and h.fresh for h in s.neighbours.values())
    # What the core sent is logged next to the controller's command (a safety guard may alter it).
    assert s.phase.name == "FORMATION" and s.setpoint is not None and len(s.control.output.velocity) == 3


def test_rrd_read_back_entities_timeline_and_values(flight):
    d, f = flight
    for i in f.loggers:
        rrd = d / f"drone-{i}" / "flight-00000.rrd"
        assert recording_ids(rrd) == ["test-flight"]  # flight id = recording id: sources merge
        ent = read_rrd(rrd)
        for path in (f"/world/drones/{i}", f"/series/velocity/{i}", f"/series/phi/{i}", f"/series/d_hat/{i}",
                     f"/series/s/{i}", f"/series/u_sw/{i}", f"/series/command/{i}", "/log"):
            assert path in ent, path
        tk = ticks(d / f"drone-{i}")
        t, v = series(ent, f"/series/velocity/{i}")
        assert np.allclose(t, [r.wall for r in tk], atol=1e-6)  # "wall" timeline, ns resolution
        assert np.array_equal(v, np.array([r.report[1] for r in tk]))  # float64 series: exact
        _, phi = series(ent, f"/series/phi/{i}")
        assert np.array_equal(phi, np.array([r.control.output.diagnostics.phi for r in steps(d / f"drone-{i}")
                                             if r.control is not None]))
        text = [x for row in ent["/log"]["TextLog:text"] for x in row]  # component columns are lists per row
        assert any(f"drone {i}: HOVER -> FORMATION" in x for x in text)


def test_rrd_at_a_lower_rate_keeps_one_tick_per_slot_and_every_transition(flight, tmp_path):
    from agent.observability.onboard_rrd import RrdSink

    d, _ = flight
    tk = ticks(d / "drone-2")
    sink = RrdSink(tmp_path, 2, "test-flight", (1,), 2**26, 1.0, rate_hz=10.0)
    for r in tk:
        sink.tick(r)
    sink.close()
    ent = read_rrd(tmp_path / "flight-00000.rrd")
    t, v = series(ent, "/series/velocity/2")
    marked = {r.wall for r in tk if r.transitions or r.failsafe.level != r.failsafe.previous_level}
    slots = {int(np.floor(r.wall * 10.0)) for r in tk}
    # One row per 0.1 s slot of wall time, plus the ticks that carry an event, and nothing else.
    assert len(slots) <= len(t) <= len(slots) + len(marked) and len(t) < len(tk) / 4
    walls = np.array([r.wall for r in tk])
    for ti, row in zip(t, v, strict=True):  # each row is its tick's, exactly (the timeline keeps ns)
        j = int(np.argmin(np.abs(walls - ti)))
        assert abs(walls[j] - ti) < 1e-6 and np.array_equal(row, tk[j].report[1])
    text = [x for row in ent["/log"]["TextLog:text"] for x in row]
    for r in tk:
        for tr in r.transitions:
            assert f"drone 2: {tr.source.name} -> {tr.target.name}" in " ".join(text)


def test_verify_is_bit_exact_on_a_flight(flight):
    res = verify_flight(flight[0])
    assert set(res) == {1, 2, 3, 4, 5}
    for r in res.values():
        assert r.ok, r
        assert r.verified == r.steps > 250 and r.max_abs_diff == 0.0 and r.resets == 1


def _rewrite(path: Path, edit) -> None:
    lines = path.read_text().splitlines()
    out, done = [], False
    for line in lines:
        r = json.loads(line)
        if not done and r["k"] == "tick" and r["control"] is not None and r["control"]["n"] == 200:
            edit(r["control"])
            done = True
        out.append(json.dumps(r, separators=(",", ":")))
    assert done
    path.write_text("\n".join(out) + "\n")


def test_verify_fails_when_a_logged_output_is_tampered(flight_copy):
    seg = segments(flight_copy / "drone-3")[0]

    def edit(c):
        c["output"]["velocity"][0] += 1e-9

    _rewrite(seg, edit)
    r = verify_drone(load_drone(flight_copy / "drone-3"))
    assert not r.ok and r.mismatches == 1
    assert r.max_abs_diff == pytest.approx(1e-9, rel=1e-3)
    assert r.first_mismatch is not None and "step 200" in r.first_mismatch and "velocity" in r.first_mismatch
    assert all(v.ok for i, v in verify_flight(flight_copy).items() if i != 3)


def test_verify_fails_when_a_logged_input_is_tampered(flight_copy):
    def edit(c):
        c["inputs"]["own"][0][0] += 0.01  # a different position in: the recomputed command differs from the logged one

    _rewrite(segments(flight_copy / "drone-4")[0], edit)
    r = verify_drone(load_drone(flight_copy / "drone-4"))
    assert not r.ok and r.mismatches >= 1 and r.max_abs_diff > 1e-6


def test_a_record_of_the_wrong_type_is_refused_by_field(flight_copy):
    seg = segments(flight_copy / "drone-1")[0]

    def edit(c):
        c["output"]["valid"] = "yes"

    _rewrite(seg, edit)
    from agent.observability.replay import ReplayError

    with pytest.raises(ReplayError, match=r"TickRecord\.control\.output\.valid: expected bool, got str"):
        load_drone(flight_copy / "drone-1")


def test_rotation_segments_each_replay_on_their_own(tmp_path):
    f = LoggedSwarm(tmp_path / "rot", max_segment_bytes=60_000, rrd=False, pace_s=0.004)
    f.fly(4.0)
    f.close()
    segs = segments(tmp_path / "rot" / "drone-2")
    assert len(segs) >= 4
    for s in segs[1:]:
        h = next(read_records(s))
        assert isinstance(h, SegmentHeader) and h.snapshot and h.controller["drone_id"] == 2
    # Takeoff and hover have ticks but no controller steps: rotation happened there too (the loop
    # hands over the snapshot between any two ticks), so a drone hovering for hours does not grow
    # one segment forever.
    first_step_t = next(r.t for s in segs for r in read_records(s) if isinstance(r, TickRecord) and r.control)
    assert any(next(read_records(s)).t < first_step_t for s in segs[1:])
    full = verify_drone(load_drone(tmp_path / "rot" / "drone-2"))
    assert full.ok and full.verified == full.steps
    # Rotation for disk space: the oldest segments gone, up to the first with steps in it (the
    # takeoff and hover before formation flight fill the first ones), and the rest still verifies
    # from its snapshot.
    first = next(i for i, s in enumerate(segs) if any(isinstance(r, TickRecord) and r.control
                                                      for r in read_records(s)))
    assert first + 1 < len(segs)
    for s in segs[:first + 1]:
        s.unlink()
    part = verify_drone(load_drone(tmp_path / "rot" / "drone-2"))
    assert part.ok and part.restored >= 1 and 0 < part.verified < full.verified
    assert not list((tmp_path / "rot" / "drone-2").glob("*.rrd"))


def test_full_queue_drops_counts_and_marks_a_gap(tmp_path):
    swarm = in_formation()
    lg = open_log(tmp_path, swarm.cores[1], "gap", rrd=False, queue_size=3)
    for _ in range(60):  # faster than the writer's 50 ms poll: the 3-slot queue overflows
        swarm.step()
        lg.put(swarm.outputs[1])
    for _ in range(3):  # then slowly enough to be written: these follow the gap
        time.sleep(0.12)
        swarm.step()
        lg.put(swarm.outputs[1])
    lg.close()
    assert lg.dropped > 0
    gaps = [r for s in segments(tmp_path / "drone-1") for r in read_records(s) if isinstance(r, GapRecord)]
    assert gaps and sum(g.dropped for g in gaps) == lg.dropped
    r = verify_drone(load_drone(tmp_path / "drone-1"))
    assert r.mismatches == 0 and r.unverifiable > 0  # never a false mismatch across a gap


def test_without_rerun_the_replay_log_still_works(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` now raises ImportError
    monkeypatch.delitem(sys.modules, "agent.observability.onboard_rrd", raising=False)
    from agent.scenario import load_scenario
    from tests.observability.flights import PAPER

    swarm = in_formation(load_scenario(PAPER).with_controller("baseline"))
    lg = open_log(tmp_path, swarm.cores[1], "norerun")
    for _ in range(20):
        swarm.step()
        lg.put(swarm.outputs[1])
    lg.close()
    assert not list((tmp_path / "drone-1").glob("*.rrd"))
    header = next(read_records(segments(tmp_path / "drone-1")[0]))
    assert isinstance(header, SegmentHeader) and header.rrd is False and header.controller["kind"] == "baseline"
    assert verify_drone(load_drone(tmp_path / "drone-1")).ok
    with pytest.raises(ImportError):
        open_log(tmp_path / "x", swarm.cores[1], "norerun", rrd=True)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.integers(0, 12), elements=st.floats(allow_nan=True, allow_infinity=True)),
       arrays(np.bool_, st.integers(0, 4)))
def test_snapshot_values_round_trip_bit_exact(a, b):
    snap = {"law": {"x": a, "flags": b, "n": np.int64(3), "nested": [a, (1.5, None)]}}
    back = decode_value(json.loads(json.dumps(encode_value(snap))))
    x = back["law"]["x"]
    # Bit-exact except a NaN's sign/payload (JSON has one NaN); -0.0, inf and subnormals survive.
    finite = ~np.isnan(a)
    assert x.dtype == a.dtype and np.array_equal(np.isnan(x), ~finite)
    assert x[finite].tobytes() == a[finite].tobytes()
    assert back["law"]["flags"].dtype == np.bool_ and np.array_equal(back["law"]["flags"], b)
    assert back["law"]["n"] == 3


def test_diag_codec_round_trip_and_rejects_corruption():
    m = DiagMsg(3, 7, 1.8e9, 6, 0.25, tuple(np.arange(6.0)), (0.1,) * 6, (-1.0,) * 6, (0.0,) * 6, (1.0, 2.0, 3.0),
                ((1, 12.5), (2, 40.0)))
    buf = encode_diag(m)
    back = decode_diag(buf)
    # Unknown vehicle fields are NaN (never equal to themselves): compare what they encode to.
    assert encode_diag(back) == buf and back.link_age_ms == m.link_age_ms and back.phi == m.phi
    bad = bytearray(buf)
    bad[20] ^= 1
    with pytest.raises(DiagError):
        decode_diag(bytes(bad))
    with pytest.raises(DiagError):
        decode_diag(buf[:-3])
