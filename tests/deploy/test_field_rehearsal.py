"""The field setup of docs/operations.md ("Field rehearsal"), scripted on this machine.

install.sh lays a ground node and three drone nodes into throwaway roots (configs from configs/field, the
certificates `ddsmc certs` makes, chrony, units); `ddsmc config check` passes on every root; three SITL stub
vehicles stand in for PX4 with the field's PX4 settings; `ddsmc preflight` is green on each drone; the agents
run from their roots' /etc/ddsmc over mutual TLS on loopback, the dashboard joins as `ground` from the ground
root's ground.yaml, the leader (as `leader`, from the ground root's certificates) flies a short mission, and
after landing `ddsmc logs collect` pulls every drone's folder of that flight, which `ddsmc replay --verify`
re-runs bit-exact. Only the endpoints, the MAVLink URLs and the directories differ from configs/field (one
machine instead of four). The dashboard's browser screenshot is tests/observability/test_browser.py's (it
needs Debian's chromium). Wall time ≈ 60 s.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("cryptography")
pytest.importorskip("rerun")

from typer.testing import CliRunner

from agent.cli import app
from agent.config import ZenohSpec
from agent.leader import run_leader
from agent.observability.dashboard import DashboardOptions, run_dashboard
from agent.observability.rrd import read_rrd
from sitl.ports import free_port_block
from sitl.scenario import load_scenario
from sitl.stack import AgentProcess
from sitl.vehicles import StubVehicles

# Opt-in (DDSMC_REHEARSAL=1): drone 2's takeoff stall (docs/decisions/0123) and the logs-collect misses
# (0124) are fixed, but the whole suite took 18-22 min on the shared machine (this test 55-70 s of it), above
# the ~12 min budget.
pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.timeout(240),
              pytest.mark.skipif(os.environ.get("DDSMC_REHEARSAL") != "1",
                                 reason="over the suite's time budget (decision 0123); DDSMC_REHEARSAL=1 runs it")]

REPO = Path(__file__).resolve().parents[2]
FIELD = REPO / "configs" / "field"
INSTALL = REPO / "deploy" / "install.sh"
IDS = (1, 2, 3)
FORMATION_S = 3.0
runner = CliRunner()


def _cli(*args: str) -> str:
    res = runner.invoke(app, list(args))
    assert res.exit_code == 0, f"ddsmc {' '.join(args)}:\n{res.output}"
    return res.output


def _install(root: Path, *args: str | Path) -> None:
    res = subprocess.run(["bash", str(INSTALL), "--root", str(root), "--no-venv", *map(str, args)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr


def _loopback_configs(src: Path, swarm: str, base: int, roots: dict[str, Path], urls: dict[int, str]) -> None:
    """configs/field with this machine's endpoints, URLs and directories (what an operator edits per site)."""
    shutil.copy(FIELD / "swarm.yaml", src / "swarm.yaml")
    leader_ep = f"tls/127.0.0.1:{base}"
    for i in IDS:
        c = yaml.safe_load((FIELD / f"drone-{i}.yaml").read_text())
        c["swarm"] = swarm
        c["mavlink"].update(url=urls[i], connect_timeout_s=30)  # preflight: block stays
        c["zenoh"]["listen"] = [f"tls/127.0.0.1:{base + i}"]
        c["zenoh"]["connect"] = [leader_ep] + [f"tls/127.0.0.1:{base + j}" for j in IDS if j < i]
        c["zenoh"]["tls_dir"] = str(roots[f"drone-{i}"] / "etc/ddsmc/tls")
        c["flight_log"] = {"dir": str(roots[f"drone-{i}"] / "var/lib/ddsmc")}
        (src / f"drone-{i}.yaml").write_text(yaml.safe_dump(c, sort_keys=False))
    g = yaml.safe_load((FIELD / "ground.yaml").read_text())
    g["swarm"] = swarm
    g["zenoh"].update(listen=[f"tls/127.0.0.1:{base + len(IDS) + 1}"],
                      connect=[leader_ep] + [f"tls/127.0.0.1:{base + i}" for i in IDS],
                      tls_dir=str(roots["ground"] / "etc/ddsmc/tls"))
    g["dashboard"]["bind"] = "127.0.0.1"
    (src / "ground.yaml").write_text(yaml.safe_dump(g, sort_keys=False))


def test_field_rehearsal(tmp_path: Path):
    swarm = f"rehearsal{os.getpid()}"
    base = free_port_block(len(IDS) + 2)
    roots = {n: tmp_path / "roots" / n for n in ("ground", *(f"drone-{i}" for i in IDS))}
    certs = tmp_path / "certs"
    hosts = [a for cn in ("leader", "ground", *(f"drone-{i}" for i in IDS)) for a in ("--host", f"{cn}=127.0.0.1")]
    _cli("certs", "--swarm", swarm, "--drones", "1-3", "--out", str(certs), *hosts)

    scn = load_scenario(FIELD / "swarm.yaml")
    # PX4 stand-ins with what docs/operations.md §7 has the operator set (COM_OBL_RC_ACT Hold, 0.5 s loss).
    vehicles = StubVehicles(scn, seed=1, params={"COM_OF_LOSS_T": 0.5})
    src = tmp_path / "site"
    src.mkdir()
    _loopback_configs(src, swarm, base, roots, {i: vehicles.url_of(i) for i in IDS})
    _install(roots["ground"], "--config", src / "swarm.yaml", "--config", src / "ground.yaml", "--tls", certs,
             "--node", "ground", "--node", "leader", "--enable", "ddsmc-dashboard.service", "--chrony", "ground")
    for i in IDS:
        _install(roots[f"drone-{i}"], "--config", src / f"drone-{i}.yaml", "--config", src / "swarm.yaml",
                 "--tls", certs, "--node", f"drone-{i}", "--enable", f"ddsmc-agent@{i}.service", "--chrony", "drone")
        etc = roots[f"drone-{i}"] / "etc/ddsmc"
        assert sorted(p.name for p in (etc / "tls").iterdir()) == ["ca.pem", f"drone-{i}-key.pem", f"drone-{i}.pem"]
        _cli("config", "check", str(etc), "--tls-dir", str(etc / "tls"))
    getc = roots["ground"] / "etc/ddsmc"
    _cli("config", "check", str(getc), "--tls-dir", str(getc / "tls"))

    agents: dict[int, AgentProcess] = {}
    stop_dash = threading.Event()
    dash_box: dict[str, object] = {}
    rrd = tmp_path / "ground.rrd"
    vehicles.start()
    try:
        # Preflight on every drone before its agent starts (it needs the MAVLink link to itself).
        pre = [subprocess.Popen([sys.executable, "-m", "agent.cli", "preflight", "--config",
                                 str(roots[f"drone-{i}"] / f"etc/ddsmc/drone-{i}.yaml")], cwd=REPO,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for i in IDS]
        for i, p in zip(IDS, pre, strict=True):
            out, _ = p.communicate(timeout=90)
            assert p.returncode == 0 and "preflight: ready" in out, f"drone {i}:\n{out}"

        for i in IDS:
            cfg = roots[f"drone-{i}"] / f"etc/ddsmc/drone-{i}.yaml"
            agents[i] = AgentProcess(i, [sys.executable, "-m", "agent.cli", "agent", "--config", str(cfg)], {},
                                     tmp_path / f"agent-{i}.log")
            agents[i].start()
        gplan_out = _cli("config", "check", str(getc / "ground.yaml"))
        assert "ground node" in gplan_out
        g = yaml.safe_load((getc / "ground.yaml").read_text())
        dopts = DashboardOptions(swarm=swarm, flight_id="ground-live", listen=g["zenoh"]["listen"],
                                 connect=g["zenoh"]["connect"], tls_dir=g["zenoh"]["tls_dir"], drone_ids=IDS,
                                 save=str(rrd))
        dash_t = threading.Thread(target=lambda: dash_box.setdefault("d", run_dashboard(dopts, stop_dash)),
                                  daemon=True)
        dash_t.start()
        flight_id = f"{swarm}-mission"
        leader = ZenohSpec(listen=[f"tls/127.0.0.1:{base}"], tls_dir=str(getc / "tls"))
        summary = asyncio.run(run_leader(scn, swarm, leader, duration_s=FORMATION_S, flight_id=flight_id,
                                         up_timeout_s=90.0, land_timeout_s=60.0))
        assert summary["landed"] and summary["refused"] is None, summary
        assert set(summary["versions"]) == set(IDS)  # every drone reported its build, the leader's own
        time.sleep(1.0)  # the flight logs' last flush (every 0.5 s)

        collected = tmp_path / "collected" / flight_id
        out = _cli("logs", "collect", "--config", str(getc / "ground.yaml"), "--flight", flight_id,
                   "--out", str(collected), "--expect", "3", "--timeout", "10")
        assert "from drones [1, 2, 3]" in out
    finally:
        for a in agents.values():
            a.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 20
        codes = {i: a.wait(deadline) for i, a in agents.items() if a.proc is not None}
        for a in agents.values():
            a.close()
        stop_dash.set()
        vehicles.stop()
    assert all(c == 0 for c in codes.values()), codes
    for i in IDS:
        # The leader's id named every drone's folder, in its own root.
        assert (roots[f"drone-{i}"] / "var/lib/ddsmc/flights" / flight_id / f"drone-{i}").is_dir()
    res = runner.invoke(app, ["replay", str(collected), "--verify"])
    assert res.exit_code == 0 and "bit-exact" in res.output, res.output

    dash_t.join(30)
    dash = dash_box["d"]
    ent = read_rrd(rrd)
    print(f"rehearsal dashboard: {dash.received} received, {dash.malformed} malformed, entities {sorted(ent)}")
    for i in IDS:
        assert f"/series/velocity/{i}" in ent and f"/series/formation_error/{i}" in ent
    text = [x for row in ent["/log"]["TextLog:text"] for x in row]
    assert any(t.startswith("drone 1: agent ") for t in text)  # the agents' versions reached the ground
