"""deploy/install.sh into a staging root, and `systemd-analyze verify` of the units it lays down."""

from __future__ import annotations

import configparser
import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
INSTALL = REPO / "deploy" / "install.sh"
UNINSTALL = REPO / "deploy" / "uninstall.sh"
UNITS = ["ddsmc-agent@.service", "ddsmc-leader.service", "ddsmc-dashboard.service", "ddsmc-router.service"]


def run(*args: str | Path, check: bool = True) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(["bash", *map(str, args)], capture_output=True, text=True, timeout=60)
    if check:
        assert res.returncode == 0, res.stdout + res.stderr
    return res


def mode(p: Path) -> int:
    return stat.S_IMODE(p.lstat().st_mode)


@pytest.fixture
def tls_src(tmp_path: Path) -> Path:
    from agent.commands.certs import write_swarm_certificates

    d = tmp_path / "certs"
    write_swarm_certificates(d, "field", [1, 2, 3])
    return d


def test_staging_install_lays_down_everything(tmp_path: Path, tls_src: Path):
    root = tmp_path / "root"
    cfg = REPO / "configs" / "field" / "drone-1.yaml"
    run(INSTALL, "--root", root, "--no-venv", "--config", cfg, "--config", REPO / "configs/field/swarm.yaml",
        "--tls", tls_src, "--node", "drone-1", "--enable", "ddsmc-agent@1.service")
    for u in UNITS:
        unit = root / "etc/systemd/system" / u
        assert unit.read_text() == (REPO / "deploy/systemd" / u).read_text()
        assert mode(unit) == 0o644
    wants = root / "etc/systemd/system/multi-user.target.wants/ddsmc-agent@1.service"
    assert wants.is_symlink() and os.readlink(wants) == "/etc/systemd/system/ddsmc-agent@.service"
    assert mode(root / "etc/ddsmc") == 0o750
    assert mode(root / "etc/ddsmc/tls") == 0o750
    assert mode(root / "var/lib/ddsmc") == 0o750
    assert (root / "etc/ddsmc/drone-1.yaml").read_text() == cfg.read_text()
    assert mode(root / "etc/ddsmc/drone-1.yaml") == 0o640
    assert mode(root / "etc/ddsmc/tls/drone-1-key.pem") == 0o640
    assert (root / "etc/ddsmc/tls/ca.pem").is_file() and (root / "etc/ddsmc/tls/drone-1.pem").is_file()
    # Only this node's pair, and never the CA key.
    assert sorted(p.name for p in (root / "etc/ddsmc/tls").iterdir()) == ["ca.pem", "drone-1-key.pem", "drone-1.pem"]
    sysusers = (root / "usr/lib/sysusers.d/ddsmc.conf").read_text()
    assert 'u ddsmc - "ddsmc-swarm flight agent" /var/lib/ddsmc /usr/sbin/nologin' in sysusers
    assert "m ddsmc dialout" in sysusers
    tmpfiles = (root / "usr/lib/tmpfiles.d/ddsmc.conf").read_text()
    assert "d /var/lib/ddsmc 0750 ddsmc ddsmc -" in tmpfiles
    assert (root / "opt/ddsmc/share/configs/field/drone-3.yaml").is_file()
    assert (root / "opt/ddsmc/share/docs/operations.md").is_file()
    assert not (root / "opt/ddsmc/venv").exists()
    # time-sync.target (the units' After=) only waits for a synchronised clock with this enabled.
    assert os.readlink(root / "etc/systemd/system/sysinit.target.wants/systemd-time-wait-sync.service") == \
        "/lib/systemd/system/systemd-time-wait-sync.service"


def test_reinstall_keeps_operator_edits_unless_forced(tmp_path: Path):
    root = tmp_path / "root"
    cfg = tmp_path / "drone-1.yaml"
    cfg.write_text("drone_id: 1\n")
    run(INSTALL, "--root", root, "--no-venv", "--config", cfg)
    installed = root / "etc/ddsmc/drone-1.yaml"
    installed.write_text("drone_id: 1  # edited on the drone\n")
    before = sorted(str(p.relative_to(root)) for p in root.rglob("*"))
    res = run(INSTALL, "--root", root, "--no-venv", "--config", cfg)
    assert "kept existing" in res.stdout
    assert installed.read_text() == "drone_id: 1  # edited on the drone\n"
    assert sorted(str(p.relative_to(root)) for p in root.rglob("*")) == before  # idempotent
    run(INSTALL, "--root", root, "--no-venv", "--config", cfg, "--force")
    assert installed.read_text() == "drone_id: 1\n"


def test_uninstall_keeps_data_and_purge_removes_it(tmp_path: Path):
    root = tmp_path / "root"
    run(INSTALL, "--root", root, "--no-venv", "--enable", "ddsmc-dashboard.service", "--subnet", "192.168.8.0/24")
    (root / "var/lib/ddsmc/flight-1.rrd").write_text("log")
    run(UNINSTALL, "--root", root)
    for u in UNITS:
        assert not (root / "etc/systemd/system" / u).exists()
        assert not (root / "etc/systemd/system" / f"{u}.d").exists()
    assert not (root / "etc/systemd/system/multi-user.target.wants/ddsmc-dashboard.service").is_symlink()
    assert not (root / "opt/ddsmc").exists()
    assert not (root / "usr/lib/sysusers.d/ddsmc.conf").exists()
    assert (root / "var/lib/ddsmc/flight-1.rrd").exists() and (root / "etc/ddsmc").is_dir()
    run(UNINSTALL, "--root", root, "--purge")
    assert not (root / "var/lib/ddsmc").exists() and not (root / "etc/ddsmc").exists()
    left = [p for p in root.rglob("*") if p.is_file() or p.is_symlink()]
    assert left == []
    run(UNINSTALL, "--root", root, "--purge")  # idempotent on an empty root


@pytest.mark.skipif(shutil.which("systemd-sysusers") is None or os.geteuid() != 0,
                    reason="needs systemd-sysusers and root (chown) to create the user in a staging root")
def test_user_created_in_an_image_root(tmp_path: Path):
    root = tmp_path / "root"
    (root / "etc").mkdir(parents=True)
    (root / "etc/passwd").write_text("root:x:0:0:root:/root:/bin/bash\n")
    (root / "etc/group").write_text("root:x:0:\ndialout:x:20:\n")
    for f in ("shadow", "gshadow"):
        (root / "etc" / f).write_text("")
        (root / "etc" / f).chmod(0o600)
    run(INSTALL, "--root", root, "--no-venv")
    run(INSTALL, "--root", root, "--no-venv")  # second run must not add a second user
    passwd = [ln.split(":") for ln in (root / "etc/passwd").read_text().splitlines()]
    ddsmc = [p for p in passwd if p[0] == "ddsmc"]
    assert len(ddsmc) == 1 and ddsmc[0][6] == "/usr/sbin/nologin"
    uid = int(ddsmc[0][2])
    groups = {ln.split(":")[0]: ln.split(":") for ln in (root / "etc/group").read_text().splitlines()}
    assert "ddsmc" in groups["dialout"][3].split(",")
    gid = int(groups["ddsmc"][2])
    st = (root / "var/lib/ddsmc").stat()
    assert (st.st_uid, st.st_gid) == (uid, gid)
    assert ((root / "etc/ddsmc").stat().st_uid, (root / "etc/ddsmc").stat().st_gid) == (0, gid)


def test_ground_station_gets_both_identities(tmp_path: Path, tls_src: Path):
    """The leader runs as `leader` and the dashboard as `ground`: one install gives the ground node both."""
    root = tmp_path / "root"
    run(INSTALL, "--root", root, "--no-venv", "--config", REPO / "configs/field/swarm.yaml",
        "--tls", tls_src, "--node", "ground", "--node", "leader", "--enable", "ddsmc-dashboard.service")
    assert sorted(p.name for p in (root / "etc/ddsmc/tls").iterdir()) == [
        "ca.pem", "ground-key.pem", "ground.pem", "leader-key.pem", "leader.pem"]
    assert mode(root / "etc/ddsmc/tls/leader-key.pem") == 0o640
    assert (root / "etc/ddsmc/tls/leader.pem").read_bytes() == (tls_src / "leader.pem").read_bytes()


def test_chrony_configuration_per_role(tmp_path: Path):
    root = tmp_path / "root"
    run(INSTALL, "--root", root, "--no-venv", "--chrony", "drone")
    conf = (root / "etc/chrony/conf.d/ddsmc.conf").read_text()
    assert "server 10.42.0.1 iburst" in conf and "makestep 0.1 -1" in conf
    run(INSTALL, "--root", root, "--no-venv", "--chrony", "ground")
    assert "allow 10.42.0.0/24" in (root / "etc/chrony/conf.d/ddsmc.conf").read_text()
    res = run(INSTALL, "--root", root, "--no-venv", "--chrony", "ntp", check=False)
    assert res.returncode == 2 and "--chrony" in res.stderr


def test_leader_cannot_be_enabled_at_boot(tmp_path: Path):
    root = tmp_path / "root"
    res = run(INSTALL, "--root", root, "--no-venv", "--enable", "ddsmc-leader.service", check=False)
    assert res.returncode == 2 and "no [Install]" in res.stderr
    assert not (root / "etc/systemd/system").exists()  # refused before anything was laid down


def test_subnet_drop_in(tmp_path: Path):
    root = tmp_path / "root"
    run(INSTALL, "--root", root, "--no-venv", "--subnet", "192.168.8.0/24", "--subnet", "10.9.0.0/16")
    for u in UNITS:
        drop = (root / "etc/systemd/system" / f"{u}.d/10-subnets.conf").read_text()
        assert "IPAddressAllow=\nIPAddressAllow=localhost 192.168.8.0/24 10.9.0.0/16\n" in drop
    res = run(INSTALL, "--root", root, "--no-venv", "--subnet", "10.0.0.0/8;rm", check=False)
    assert res.returncode == 2 and "--subnet" in res.stderr


def test_refusals(tmp_path: Path):
    res = run(INSTALL, "--root", tmp_path / "r", check=False)
    assert res.returncode == 2 and "--no-venv" in res.stderr
    res = run(INSTALL, "--root", tmp_path / "r", "--no-venv", "--tls", tmp_path, check=False)
    assert res.returncode == 2 and "--node" in res.stderr
    res = run(INSTALL, "--root", tmp_path / "r", "--no-venv", "--enable", "nonesuch.service", check=False)
    assert res.returncode == 2 and "no unit" in res.stderr
    res = run(INSTALL, "--bogus", check=False)
    assert res.returncode == 2


def _unit(name: str) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read(REPO / "deploy/systemd" / name)
    return cp


def test_agent_unit_contract():
    u = _unit("ddsmc-agent@.service")
    s = u["Service"]
    assert s["ExecStart"] == "/opt/ddsmc/venv/bin/ddsmc agent --config /etc/ddsmc/drone-%i.yaml"
    assert s["Type"] == "notify" and s["NotifyAccess"] == "main" and s["WatchdogSec"] == "2s"
    assert s["Restart"] == "on-failure" and s["KillSignal"] == "SIGTERM"
    assert s["User"] == "ddsmc" and s["SupplementaryGroups"] == "dialout"
    assert s["ProtectSystem"] == "strict" and s["NoNewPrivileges"] == "yes"
    assert s["ReadWritePaths"] == "/var/lib/ddsmc"
    assert set(s["RestrictAddressFamilies"].split()) == {"AF_INET", "AF_INET6", "AF_UNIX", "AF_NETLINK"}
    assert u["Unit"]["StartLimitBurst"] and u["Unit"]["StartLimitIntervalSec"]
    assert "network-online.target" in u["Unit"]["After"] and "network-online.target" in u["Unit"]["Wants"]
    assert s["RestartPreventExitStatus"] == "2 3"  # an invalid config (2), a red preflight (3): no crash loop
    assert s["ProtectProc"] == "invisible" and s["PrivateIPC"] == "yes" and s["IPAddressDeny"] == "any"
    assert "localhost" in s["IPAddressAllow"].split()


def test_leader_and_dashboard_unit_contract():
    leader = _unit("ddsmc-leader.service")
    assert "Install" not in leader.sections()  # never enabled at boot (it would start a mission)
    s = leader["Service"]
    assert s["Type"] == "notify" and s["NotifyAccess"] == "main" and s["WatchdogSec"] == "2s"
    assert s["Restart"] == "no"
    dash = _unit("ddsmc-dashboard.service")["Service"]
    assert dash["Restart"] == "on-failure" and dash["RestartPreventExitStatus"] == "2"
    # Its defaults are the ground node's config (swarm, endpoints, identity, web sink): nothing else to pass.
    assert dash["ExecStart"].split()[:4] == ["/opt/ddsmc/venv/bin/ddsmc", "dashboard", "--config",
                                             "/etc/ddsmc/ground.yaml"]
    assert 'Environment="DDSMC_DASHBOARD_ARGS="\n' in (REPO / "deploy/systemd/ddsmc-dashboard.service").read_text()


def test_router_unit_contract():
    u = _unit("ddsmc-router.service")
    want = {"ExecStart": "/opt/ddsmc/venv/bin/ddsmc router --config /etc/ddsmc/router.yaml", "Type": "notify",
            "NotifyAccess": "main", "WatchdogSec": "5s", "Restart": "on-failure", "RestartPreventExitStatus": "2",
            "User": "ddsmc", "ProtectSystem": "strict", "IPAddressDeny": "any"}
    assert {k: u["Service"].get(k) for k in want} == want
    assert u["Install"]["WantedBy"] == "multi-user.target"  # every host with agents runs one from boot
    assert "ddsmc-router.service" in _unit("ddsmc-agent@.service")["Unit"]["After"]


def test_dashboard_unit_defaults_start_a_web_dashboard(tmp_path: Path):
    """The unit's own command line with the shipped ground.yaml gets past option parsing to Zenoh (main: "Missing
    option '--swarm'", then "no sink")."""
    from typer.testing import CliRunner

    from agent.cli import app

    (tmp_path / "swarm.yaml").write_text((REPO / "configs/field/swarm.yaml").read_text())
    g = (REPO / "configs/field/ground.yaml").read_text().replace("/etc/ddsmc/tls", str(tmp_path / "tls"))
    (tmp_path / "ground.yaml").write_text(g)
    res = CliRunner().invoke(app, ["dashboard", "--config", str(tmp_path / "ground.yaml")])
    # It chose the web sink on the field address, then stops with one line: no `ground` certificate here.
    assert "web viewer: http://10.42.0.1:9090/" in res.output, res.output
    assert res.exit_code == 2 and "ground.pem: missing" in res.output and "Missing option" not in res.output


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed "
                    "(Debian package: systemd)")
def test_units_pass_systemd_analyze_verify(tmp_path: Path):
    root = tmp_path / "root"
    run(INSTALL, "--root", root, "--no-venv")
    # verify resolves ExecStart= and the default dependencies (sysinit.target, ...) inside --root:
    # give it a stub binary and the host's stock units.
    stub = root / "opt/ddsmc/venv/bin/ddsmc"
    stub.parent.mkdir(parents=True)
    stub.write_text("#!/bin/sh\nexit 0\n")
    stub.chmod(0o755)
    host_units = Path("/usr/lib/systemd/system") if Path("/usr/lib/systemd/system").is_dir() \
        else Path("/lib/systemd/system")
    shutil.copytree(host_units, root / "usr/lib/systemd/system", symlinks=True)
    (root / "etc/ddsmc/drone-1.yaml").write_text("drone_id: 1\n")
    (root / "etc/ddsmc/router.yaml").write_text("swarm: field\n")
    for unit in ("ddsmc-agent@1.service", "ddsmc-leader.service", "ddsmc-dashboard.service", "ddsmc-router.service"):
        res = subprocess.run(["systemd-analyze", "verify", "--man=no", "--generators=no", f"--root={root}", unit],
                             capture_output=True, text=True, timeout=60)
        # verify exits 0 on unknown keys and unparsable values (it only warns): any output is a failure.
        assert res.returncode == 0 and res.stdout.strip() == "" and res.stderr.strip() == "", \
            f"{unit}:\n{res.stdout}{res.stderr}"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_verify_would_catch_a_broken_unit(tmp_path: Path):
    # Guards the test above: prove that the same invocation reports a typo.
    root = tmp_path / "root"
    run(INSTALL, "--root", root, "--no-venv")
    shutil.copytree(Path("/usr/lib/systemd/system"), root / "usr/lib/systemd/system", symlinks=True)
    unit = root / "etc/systemd/system/ddsmc-leader.service"
    unit.write_text(unit.read_text().replace("NoNewPrivileges=yes", "NoNewPrivileges=yes\nWatchdogSecs=2s"))
    res = subprocess.run(["systemd-analyze", "verify", "--man=no", "--generators=no", f"--root={root}",
                          "ddsmc-leader.service"], capture_output=True, text=True, timeout=60)
    assert "WatchdogSecs" in res.stderr


def _fake_systemctl(tmp_path: Path, status: str) -> dict[str, str]:
    fake = tmp_path / "systemctl"
    fake.write_text("#!/bin/sh\nprintf 'Id=ddsmc-agent@1.service\\nStatusText=READY: vehicle healthy\\n\\n"
                    f"Id=ddsmc-agent@2.service\\nStatusText={status}\\n'\n")
    fake.chmod(0o755)
    return {**os.environ, "DDSMC_SYSTEMCTL": str(fake)}


def test_upgrade_refused_while_an_agent_is_airborne(tmp_path: Path):
    env = _fake_systemctl(tmp_path, "FORMATION: all neighbours fresh")
    res = subprocess.run(["bash", str(INSTALL), "--root", str(tmp_path / "r")], capture_output=True, text=True,
                         env=env, timeout=60)
    assert res.returncode == 2 and "airborne agents: ddsmc-agent@2.service" in res.stderr
    env = _fake_systemctl(tmp_path, "LANDED: on the ground")
    res = subprocess.run(["bash", str(INSTALL), "--root", str(tmp_path / "r")], capture_output=True, text=True,
                         env=env, timeout=60)
    assert "airborne" not in res.stderr  # past the check (then refused for building a venv in a staging root)
    assert res.returncode == 2 and "--no-venv" in res.stderr


def test_rollback_switches_current_and_previous(tmp_path: Path):
    root = tmp_path / "r"
    opt = root / "opt/ddsmc"
    for name, ver in (("20260101T000000Z-1", "0.1.0"), ("20260201T000000Z-2", "0.2.0")):
        (opt / "venvs" / name / "bin").mkdir(parents=True)
        (opt / "venvs" / name / "VERSION").write_text(ver + "\n")
    os.symlink("venvs/20260201T000000Z-2", opt / "current")
    os.symlink("venvs/20260101T000000Z-1", opt / "previous")
    os.symlink("current", opt / "venv")
    res = run(INSTALL, "--root", root, "--rollback")
    assert "rolled back to 0.1.0" in res.stdout
    assert os.readlink(opt / "current") == "venvs/20260101T000000Z-1"
    assert os.readlink(opt / "previous") == "venvs/20260201T000000Z-2"  # a second rollback undoes the first
    assert (opt / "venv" / "VERSION").read_text() == "0.1.0\n"
    run(INSTALL, "--root", root, "--rollback")
    assert os.readlink(opt / "current") == "venvs/20260201T000000Z-2"
    res = run(INSTALL, "--root", tmp_path / "empty", "--rollback", check=False)
    assert res.returncode == 2 and "no previous version" in res.stderr
