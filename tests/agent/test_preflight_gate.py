"""The agent's own preflight before it may arm (agent/preflight_gate.py, the WAIT_HEALTHY gate of
agent/runtime/state_machine.py): the rows `ddsmc preflight` prints, judged once, from the agent's link."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from agent.config import load_config
from agent.io.vehicle_watch import VehicleWatch
from agent.preflight_gate import STREAMS_WAIT_S, PreflightGate
from agent.runtime.failsafe import OK
from agent.runtime.state_machine import FlightStateMachine, VehicleStatus
from agent.runtime.types import Phase

REPO = Path(__file__).resolve().parents[2]
FIELD_PX4 = {"MAV_SYS_ID": 1.0, "COM_OBL_RC_ACT": 5.0, "COM_OF_LOSS_T": 0.5, "GF_ACTION": 2.0,
             "GF_MAX_HOR_DIST": 0.0, "GF_MAX_VER_DIST": 0.0, "MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0,
             "MPC_Z_VEL_MAX_DN": 1.5, "MPC_XY_P": 0.95, "MPC_Z_P": 1.0, "MPC_XY_VEL_P_ACC": 1.8,
             "MPC_Z_VEL_P_ACC": 4.0}


def _plan(tmp_path: Path):
    (tmp_path / "swarm.yaml").write_text((REPO / "configs/field/swarm.yaml").read_text())
    cfg = yaml.safe_load((REPO / "configs/field/drone-1.yaml").read_text())
    (tmp_path / "drone-1.yaml").write_text(yaml.safe_dump(cfg))
    return load_config(tmp_path / "drone-1.yaml")


def _watch(battery: bool = True, gps: bool = True) -> VehicleWatch:
    w = VehicleWatch(1)
    if battery:
        w.on("battery", SimpleNamespace(remaining_percent=90.0, voltage_v=16.1), 0.0)
    if gps:
        w.on("gps", SimpleNamespace(fix_type=6, num_satellites=14), 0.0)
    w.on("health", SimpleNamespace(is_local_position_ok=True, is_global_position_ok=True,
                                   is_home_position_ok=True), 0.0)
    w.on("clock", 1e6 * 1000.0, 1000.002)
    return w


def test_the_gate_waits_for_parameters_health_and_streams_then_judges_once(tmp_path: Path):
    gate = PreflightGate(_plan(tmp_path), "block", _watch(gps=False))
    assert gate.poll(0.0, healthy=True) is None           # no parameters yet
    gate.params_read(FIELD_PX4, 1.0)
    assert gate.poll(1.5, healthy=False) is None          # not healthy
    assert gate.poll(2.0, healthy=True) is None           # GPS has not reported: wait for it ...
    assert gate.poll(1.0 + STREAMS_WAIT_S, healthy=True)  # ... at most this long: then "no answer" blocks
    assert "GPS" in gate.verdict


def test_a_red_row_blocks_only_in_block_mode(tmp_path: Path):
    plan = _plan(tmp_path)
    red = {**FIELD_PX4, "MAV_SYS_ID": 2.0, "COM_OBL_RC_ACT": 3.0}   # another vehicle's id, Return on loss
    gate = PreflightGate(plan, "block", _watch())
    gate.params_read(red, 0.0)
    verdict = gate.poll(0.1, healthy=True)
    assert verdict and "MAV_SYS_ID 2 (expected = drone_id 1)" in verdict and "COM_OBL_RC_ACT 3 (Return)" in verdict
    assert gate.blocked
    warn = PreflightGate(plan, "warn", _watch())
    warn.params_read(red, 0.0)
    assert warn.poll(0.1, healthy=True) == "" and not warn.blocked
    green = PreflightGate(plan, "block", _watch())
    green.params_read(FIELD_PX4, 0.0)
    assert green.poll(0.1, healthy=True) == ""
    assert PreflightGate(plan, "off", _watch()).poll(0.0, healthy=False) == ""


def _waiting() -> FlightStateMachine:
    sm = FlightStateMachine(takeoff_altitude_m=5.0, healthy_timeout_s=60.0)
    sm.phase = Phase.WAIT_HEALTHY
    return sm


@pytest.mark.parametrize("verdict, phase", [(None, Phase.WAIT_HEALTHY), ("", Phase.READY),
                                            ("MAV_SYS_ID 2 (expected = drone_id 1)", Phase.ABORTED)])
def test_ready_only_on_a_green_preflight(verdict, phase):
    sm = _waiting()
    sm.step(1.0, VehicleStatus(True, True, preflight=verdict), None, OK)
    assert sm.phase is phase
    if phase is Phase.ABORTED:
        assert sm.transitions[-1].reason == "preflight red, not arming: MAV_SYS_ID 2 (expected = drone_id 1)"


def test_a_preflight_never_judged_aborts_at_the_healthy_timeout():
    sm = _waiting()
    sm.step(61.0, VehicleStatus(True, True, preflight=None), None, OK)
    assert sm.phase is Phase.ABORTED and sm.transitions[-1].reason == "preflight not judged after 60 s"


def test_an_agent_restarted_in_flight_holds_whatever_the_preflight_says():
    """The gate is for arming: a red (or unjudged) preflight must not make a flying drone's agent exit."""
    for verdict in ("battery 14 V, 30 % (expected >= 35 %)", None):
        sm = _waiting()
        flying = VehicleStatus(True, True, True, True, 5.0, 0.0, "HOLD", preflight=verdict)
        sm.step(1.0, flying, None, OK)
        sm.step(1.1, flying, None, OK)
        assert sm.phase is Phase.HOLD, sm.transitions
