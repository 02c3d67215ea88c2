"""`ddsmc preflight` against a stub vehicle that answers PX4's parameters as PX4 does (sitl/px4_preflight_params.py).

Green with the field settings docs/operations.md §7 asks for; red (exit 1, the parameter named) with PX4's
defaults; the agent itself refuses to arm on the red one (`mavlink.preflight: block`). The pure judgement
(agent/px4_preflight.py) is tested on its own below.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from agent.cli import app
from agent.config import load_config
from agent.px4_preflight import Px4Snapshot, evaluate
from sitl.launcher import Launcher, VehicleSpec
from sitl.params import FIELD_PARAMS
from sitl.ports import free_port_block

REPO = Path(__file__).resolve().parents[2]


def _drone1(tmp_path: Path, url: str) -> Path:
    (tmp_path / "swarm.yaml").write_text((REPO / "configs/field/swarm.yaml").read_text())
    cfg = yaml.safe_load((REPO / "configs/field/drone-1.yaml").read_text())
    cfg["mavlink"]["url"] = url
    p = tmp_path / "drone-1.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


@pytest.mark.sitl
@pytest.mark.timeout(120)
def test_preflight_against_the_stub(tmp_path: Path):
    base = free_port_block(2, udp=True)
    field = {**FIELD_PARAMS, "COM_OF_LOSS_T": 0.5}
    launcher = Launcher([VehicleSpec(1, (0.0, 0.0, 0.0), params=field), VehicleSpec(2, (0.0, 3.0, 0.0))],
                        base_port=base).start()
    try:
        res = CliRunner().invoke(app, ["preflight", "--config", str(_drone1(tmp_path, launcher.url_of(1)))])
        assert res.exit_code == 0, res.output
        assert "preflight: ready" in res.output
        for row in ("MAV_SYS_ID", "COM_OBL_RC_ACT", "GF_ACTION", "MPC_XY_VEL_MAX", "battery", "GPS", "EKF",
                    "clock offset to PX4 GPS time", "agent version"):
            assert row in res.output
        # Vehicle 2 answers with PX4's defaults and its own system id: drone 1's config on it is refused.
        res = CliRunner().invoke(app, ["preflight", "--config", str(_drone1(tmp_path, launcher.url_of(2)))])
        assert res.exit_code == 1
        assert "blocking: MAV_SYS_ID, COM_OBL_RC_ACT" in res.output
    finally:
        launcher.stop()


def _agent_config(tmp_path: Path, name: str, url: str, zport: int) -> Path:
    """configs/field's drone 1 on loopback without TLS, refusing to arm on a red preflight."""
    (tmp_path / "swarm.yaml").write_text((REPO / "configs/field/swarm.yaml").read_text())
    cfg = yaml.safe_load((REPO / "configs/field/drone-1.yaml").read_text())
    cfg["mavlink"] = {"url": url, "connect_timeout_s": 20, "preflight": "block"}
    cfg["zenoh"] = {"listen": [f"tcp/127.0.0.1:{zport}"], "connect": []}
    cfg["flight_log"] = {"dir": str(tmp_path / f"{name}-logs")}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def _wait_for(log: Path, text: str, proc: subprocess.Popen[bytes], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text(errors="replace"):
            return True
        if proc.poll() is not None:
            return text in log.read_text(errors="replace")
        time.sleep(0.2)
    return False


@pytest.mark.sitl
@pytest.mark.timeout(120)
def test_the_agent_refuses_to_arm_on_a_red_preflight(tmp_path: Path):
    """`mavlink.preflight: block` (configs/field): on a vehicle with PX4's defaults and another system id the
    agent never gets READY, names the blocking rows and exits 3; on the field-set vehicle it gets READY."""
    base = free_port_block(2, udp=True)
    zport = free_port_block(2)
    field = {**FIELD_PARAMS, "COM_OF_LOSS_T": 0.5}
    launcher = Launcher([VehicleSpec(1, (0.0, 0.0, 0.0), params=field), VehicleSpec(2, (0.0, 3.0, 0.0))],
                        base_port=base).start()
    procs: list[subprocess.Popen[bytes]] = []
    try:
        runs = {}
        for vid in (2, 1):
            log = tmp_path / f"agent-on-{vid}.log"
            cfg = _agent_config(tmp_path, f"drone-1-on-{vid}", launcher.url_of(vid), zport + vid - 1)
            with open(log, "wb") as fh:
                p = subprocess.Popen([sys.executable, "-m", "agent.cli", "agent", "--config", str(cfg)], cwd=REPO,
                                     stdout=fh, stderr=subprocess.STDOUT)
            procs.append(p)
            runs[vid] = (p, log)
        red, red_log = runs[2]
        assert red.wait(90) == 3, red_log.read_text()
        text = red_log.read_text()
        assert "preflight red, not arming: MAV_SYS_ID 2 (expected = drone_id 1)" in text
        assert "COM_OBL_RC_ACT 0 (Position)" in text
        assert "-> READY" not in text and "action arm" not in text
        green, green_log = runs[1]
        assert _wait_for(green_log, "WAIT_HEALTHY -> READY", green, 60), green_log.read_text()
        green.send_signal(signal.SIGTERM)
        assert green.wait(30) == 0, green_log.read_text()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
        launcher.stop()


def _snap(**over) -> Px4Snapshot:
    params = {"MAV_SYS_ID": 1.0, "COM_OBL_RC_ACT": 5.0, "COM_OF_LOSS_T": 0.5, "GF_ACTION": 2.0,
              "GF_MAX_HOR_DIST": 0.0, "GF_MAX_VER_DIST": 0.0, "MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0,
              "MPC_Z_VEL_MAX_DN": 1.5, "MPC_XY_P": 0.95, "MPC_Z_P": 1.0, "MPC_XY_VEL_P_ACC": 1.8,
              "MPC_Z_VEL_P_ACC": 4.0}
    params.update(over.pop("params", {}))
    base = dict(params=params, battery_v=16.2, battery_pct=90.0, gps_fix=6, satellites=14,
                health={"is_local_position_ok": True, "is_global_position_ok": True, "is_home_position_ok": True},
                clock_offset_s=0.002)
    base.update(over)
    return Px4Snapshot(**base)  # type: ignore[arg-type]


def _levels(snap: Px4Snapshot, plan) -> dict[str, str]:
    return {r.check: r.level for r in evaluate(snap, plan, "v")}


def test_judgement_rows(tmp_path: Path):
    plan = load_config(_drone1(tmp_path, "udpin://0.0.0.0:14540"))
    assert all(lv == "ok" for lv in _levels(_snap(), plan).values())
    assert _levels(_snap(clock_offset_s=0.4), plan)["clock offset to PX4 GPS time"] == "block"
    assert _levels(_snap(battery_pct=30.0), plan)["battery"] == "block"  # land at 15 % + 20 % margin
    assert _levels(_snap(gps_fix=3), plan)["GPS"] == "warn"
    assert _levels(_snap(gps_fix=2), plan)["GPS"] == "block"
    assert _levels(_snap(health={}), plan)["EKF"] == "block"
    assert _levels(_snap(params={"COM_OBL_RC_ACT": 3.0}), plan)["COM_OBL_RC_ACT"] == "block"  # Return: never
    assert _levels(_snap(params={"MPC_XY_VEL_MAX": 2.0}), plan)["MPC_XY_VEL_MAX"] == "block"
    assert _levels(_snap(params={"MPC_XY_P": 1.5}), plan)["MPC_XY_P"] == "warn"
    assert _levels(_snap(params={"MAV_SYS_ID": None}), plan)["MAV_SYS_ID"] == "block"


def test_px4_fence_inside_the_swarms_blocks(tmp_path: Path):
    p = _drone1(tmp_path, "udpin://0.0.0.0:14540")
    cfg = yaml.safe_load(p.read_text())
    cfg["safety"] = {"geofence": {"north_m": [-40, 40], "east_m": [-40, 40], "down_m": [-20, 0]}}
    p.write_text(yaml.safe_dump(cfg))
    plan = load_config(p)
    lv = _levels(_snap(params={"GF_MAX_HOR_DIST": 30.0, "GF_MAX_VER_DIST": 50.0}), plan)
    assert lv["GF_MAX_HOR_DIST"] == "block" and lv["GF_MAX_VER_DIST"] == "ok"
    assert _levels(_snap(params={"GF_ACTION": 0.0}), plan)["GF_ACTION"] == "warn"
