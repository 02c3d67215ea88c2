"""Reconvergence after a formation change, measured and shown by the dashboard."""

from __future__ import annotations

from pathlib import Path

from agent.io.messages import CommandKind, CommandMsg, LeaderMsg, Phase, StateMsg, encode
from agent.observability.dashboard import Dashboard
from agent.observability.reconvergence import Reconvergence
from agent.observability.rrd import file_sink, new_stream, read_rrd


def test_reconverged_once_the_worst_drone_stays_below_the_bound() -> None:
    r = Reconvergence(below_m=0.1, hold_s=1.0)
    r.table(0.0)                                   # the first table is the start, not a change
    assert r.error(1, 0.5, 0.01) is None
    r.table(10.0)
    r.table(10.5)                                  # the blend's next step: the clock stays at 10.0
    assert r.error(1, 11.0, 0.5) is None and r.error(2, 11.0, 0.05) is None
    assert r.error(1, 12.0, 0.05) is None          # both below from 12.0 ...
    assert r.error(2, 12.5, 0.3) is None           # ... but drone 2 swings out again
    assert r.error(2, 13.0, 0.02) is None
    assert r.error(1, 13.5, 0.04) is None
    assert r.error(2, 14.0, 0.03) == 3.0           # below since 13.0 for 1 s: 3.0 s after the change
    assert r.error(2, 15.0, 0.03) is None          # reported once


def test_the_dashboard_logs_the_reconvergence_time(tmp_path: Path) -> None:
    rec = new_stream("reconvergence-test")
    out = tmp_path / "r.rrd"
    rec.set_sinks(file_sink(str(out)))
    dash = Dashboard(rec, "sw")
    t0 = 1.8e9

    def formation(t: float, dy: float) -> None:
        cmd = CommandMsg(int((t - t0) * 10), t, CommandKind.FORMATION, ((1, (0.0, dy, 0.0)),))
        dash.on_sample("sw/command", encode(cmd))

    def at(t: float, y: float) -> None:
        k = int((t - t0) * 100)
        dash.on_sample("sw/leader/state", encode(LeaderMsg(k, t, t - t0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0))))
        state = StateMsg(1, k, t, (0.0, y, -10.0), (0.0, 0.0, 0.0), Phase.FORMATION, 1, True, False)
        dash.on_sample("sw/drone/1/state", encode(state))
        dash.pump(t)

    formation(t0, 2.0)
    at(t0 + 0.1, 2.0)
    formation(t0 + 1.0, 3.0)                      # the operator widens: drone 1 flies 1 m out
    for k in range(1, 41):
        at(t0 + 1.0 + 0.1 * k, min(3.0, 2.0 + 0.05 * k))
    rec.flush()
    rec.disconnect()
    assert len(dash.reconverged_s) == 1 and abs(dash.reconverged_s[0] - 1.9) < 0.11
    log = "".join(str(x) for rows in read_rrd(out)["/log"].values() for x in rows)
    assert "reconverged 1.9" in log
