"""A replay shows the flight: formation error only while in formation, the view framed on that phase."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agent.observability import replay as rp
from agent.observability.rrd import read_rrd, series
from agent.runtime.types import Phase


def test_formation_error_only_in_formation_and_the_phase_marked(flight, tmp_path: Path):
    d, _ = flight
    logs = rp.load_flight(d)
    window = rp.formation_window(logs)
    assert window is not None
    w0, w1 = window[0] + rp.FRAME_PAD_S, window[1] - rp.FRAME_PAD_S
    ent = read_rrd(rp.build_recording(d, tmp_path / "m.rrd"))
    for i, lg in logs.items():
        t, err = series(ent, f"/series/formation_error/{i}")
        in_formation = {r.wall for r in lg.ticks if r.phase is Phase.FORMATION}
        assert len(t) > 0 and all(w0 - 1e-6 <= x <= w1 + 1e-6 for x in t)
        # No ramp after landing: what is plotted is the formation's error, never tens of metres.
        assert float(np.max(np.abs(err))) < 10.0
        assert len(t) >= 0.9 * len(in_formation)
        # The velocity (every phase) still covers the whole flight, take-off and landing included.
        tv, _ = series(ent, f"/series/velocity/{i}")
        assert tv[0] < w0 and tv[-1] >= w1
    text = [x for row in ent["/log"]["TextLog:text"] for x in row]
    assert "swarm: formation phase begins" in text and "swarm: formation phase ends" in text

