"""`ddsmc preflight` against real PX4 SITL (SIH): the same parameters, health and clock rows the stub
answers in tests/deploy/test_preflight.py, read from PX4 itself, and a fix made on PX4 seen at once.

Runs only where ../shared/px4-sitl exists beside the checkout; skipped elsewhere (~20 s: one boot).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from px4_runner import Px4Instance, px4_available
from typer.testing import CliRunner

from agent.cli import app

REPO = Path(__file__).resolve().parents[2]

pytestmark = [
    pytest.mark.px4,
    pytest.mark.sitl,
    pytest.mark.skipif(not px4_available(), reason="no ../shared/px4-sitl here"),
]


def _preflight(tmp_path: Path, url: str) -> tuple[int, str]:
    """configs/field's drone 1 pointed at `url`; (exit code, output)."""
    (tmp_path / "swarm.yaml").write_text((REPO / "configs/field/swarm.yaml").read_text())
    cfg = yaml.safe_load((REPO / "configs/field/drone-1.yaml").read_text())
    cfg["mavlink"]["url"] = url
    p = tmp_path / "drone-1.yaml"
    p.write_text(yaml.safe_dump(cfg))
    res = CliRunner().invoke(app, ["preflight", "--config", str(p)])
    return res.exit_code, res.output


def _result(output: str, row: str) -> str:
    line = next(ln for ln in output.splitlines() if ln.strip("│ ").startswith(row))
    return line.rstrip(" │").rsplit("│", 1)[-1].strip()


@pytest.mark.timeout(180)
def test_preflight_reads_real_px4_and_sees_a_fix(px4: Px4Instance, tmp_path: Path) -> None:
    # PX4's defaults: its own system id (this instance's) and the offboard-loss action Position mode,
    # which needs RC the swarm does not have: both blocking, as the stub's PX4 defaults are.
    code, out = _preflight(tmp_path, px4.url)
    assert code == 1, out
    assert "preflight: 2 blocking: MAV_SYS_ID, COM_OBL_RC_ACT" in out, out
    for row in ("GF_ACTION", "MPC_XY_VEL_MAX", "MPC_XY_VEL_P_ACC", "battery", "EKF",
                "clock offset to PX4 GPS time", "agent version"):
        assert _result(out, row) == "OK", (row, out)
    assert _result(out, "COM_OF_LOSS_T") == "WARN"  # PX4's 1 s against the field's 0.5 s
    # The operator sets what docs/operations.md asks for; preflight sees it on the next run.
    px4.set_param("COM_OBL_RC_ACT", 5)
    px4.set_param("COM_OF_LOSS_T", 0.5)
    code, out = _preflight(tmp_path, px4.url)
    assert code == 1 and "preflight: 1 blocking: MAV_SYS_ID" in out, out
    assert _result(out, "COM_OBL_RC_ACT") == "OK" and _result(out, "COM_OF_LOSS_T") == "OK", out
