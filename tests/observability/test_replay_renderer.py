"""`ddsmc replay --screenshot` on a machine without a Vulkan driver: one line naming the package, exit 2."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from agent.cli import app
from agent.observability import replay


def test_missing_renderer_is_one_clear_line(flight, tmp_path: Path, monkeypatch):
    monkeypatch.setattr(replay, "VULKAN_ICD_DIRS", (tmp_path / "no-icd",))
    res = CliRunner().invoke(app, ["replay", str(flight[0]), "--save", str(tmp_path / "m.rrd"),
                                   "--screenshot", str(tmp_path / "shot.png")])
    assert res.exit_code == 2, res.output
    assert "mesa-vulkan-drivers" in res.output and "Traceback" not in res.output and "panic" not in res.output
    assert not (tmp_path / "shot.png").exists()
