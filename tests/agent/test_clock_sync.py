"""The clock against PX4's GPS time: transit compensation only while the offset is within its bound."""

from __future__ import annotations

import math
from pathlib import Path

from agent.app import Agent
from agent.clock_sync import CLOCK_OFFSET_MAX_S, ClockOffset
from agent.config import load_config
from agent.io.messages import DiagMsg, decode_diag, encode_diag
from agent.observability.dashboard import Dashboard

REPO = Path(__file__).resolve().parents[2]


def test_offset_verdict_and_transit_cap():
    c = ClockOffset()
    assert math.isnan(c.offset_s) and c.transit_max_s(0.1) == 0.1  # no SYSTEM_TIME yet: as configured
    assert c.add(0.003) is None and c.transit_max_s(0.1) == 0.1
    msg = c.add(0.4)  # the median of (3 ms, 400 ms) is past the bound
    assert msg is not None and "+201.5 ms off GPS time" in msg and "compensation off" in msg
    assert c.add(0.4) is None  # said once
    assert c.transit_max_s(0.1) == 0.0
    back = [c.add(0.001) for _ in range(5)]
    assert any(m and "compensation on" in m for m in back) and c.transit_max_s(0.1) == 0.1
    assert c.add(float("nan")) is None


def test_agent_refuses_compensation_when_its_clock_is_off():
    agent = Agent(load_config(REPO / "configs/field/drone-1.yaml"))
    cap = agent.cfg.transit_compensation_max_s
    assert agent._transit_max_s() == cap
    for _ in range(5):
        agent.vehicle.clock.add(10 * CLOCK_OFFSET_MAX_S)
    assert agent._transit_max_s() == 0.0


def test_offset_travels_in_the_diag_and_the_dashboard_says_so():
    m = DiagMsg(2, 1, 1.8e9, 6, 0.1, (1.0,) * 6, (0.0,) * 6, (0.0,) * 6, (0.0,) * 6, (0.0, 0.0, 0.0), (), "v", 420.0)
    assert decode_diag(encode_diag(m)).clock_offset_ms == 420.0
    from agent.observability.rrd import new_stream

    texts: list[str] = []
    dash = Dashboard(new_stream("clock-test"), "sw")
    dash.scene.text = lambda t, text: texts.append(text)  # type: ignore[method-assign]
    dash.on_sample("sw/drone/2/diag", encode_diag(m))
    dash.pump(0.0, flush=False)
    assert "drone 2: clock +420 ms off GPS time" in texts
