"""What a drone installs and runs: no matplotlib (a ground-only extra), one `sitl` command line."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_matplotlib_is_a_ground_extra_and_the_agent_never_imports_it():
    meta = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert not any(d.startswith("matplotlib") for d in meta["dependencies"])
    assert any(d.startswith("matplotlib") for d in meta["optional-dependencies"]["viz"])
    code = ("import sys, agent.cli, agent.app, agent.leader, agent.commands.preflight; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "False", out.stderr


def test_python_m_sitl_is_the_ddsmc_sitl_command():
    def options(*cmd: str) -> list[str]:
        text = subprocess.run([sys.executable, *cmd, "--help"], capture_output=True, text=True, cwd=REPO,
                              timeout=60, env={"COLUMNS": "200", "PATH": "/usr/bin:/bin"}).stdout
        return sorted(w for w in text.split() if w.startswith("--"))

    ddsmc = options("-m", "agent.cli", "sitl")
    assert "--stream-phases" in ddsmc and options("-m", "sitl") == ddsmc
