"""`ddsmc replay` (merge, verify, report, screenshot) and the live dashboard (decoding, Zenoh, .rrd)."""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from agent.commands import observe
from agent.io.log_format import segments
from agent.io.messages import encode
from agent.observability.dashboard import Dashboard, DashboardOptions, run_dashboard
from agent.observability.rrd import new_stream, read_rrd, recording_ids, series
from agent.observability.synthetic import layout, messages_at, publish_swarm

pytestmark = pytest.mark.timeout(90)


@pytest.fixture(scope="module")
def cli() -> typer.Typer:
    from sitl.commands import flight_report

    app = typer.Typer()
    observe.register(app, report=flight_report)

    @app.command("other")
    def other() -> None:  # two commands: typer then dispatches by name, as in agent/cli.py
        pass

    return app


def run(cli: typer.Typer, *args: str) -> tuple[int, str]:
    r = CliRunner().invoke(cli, list(args))
    return r.exit_code, r.output


def test_replay_verify_cli_passes_then_fails_on_tamper(cli, flight_copy):
    code, out = run(cli, "replay", str(flight_copy), "--verify")
    assert code == 0, out
    assert "bit-exact" in out
    seg = segments(flight_copy / "drone-2")[0]
    lines = seg.read_text().splitlines()
    k = next(n for n, ln in enumerate(lines) if '"k":"tick"' in ln and '"control":{"n":150,' in ln)
    r = json.loads(lines[k])
    r["control"]["output"]["diagnostics"]["phi"][0] += 0.5
    lines[k] = json.dumps(r)
    seg.write_text("\n".join(lines) + "\n")
    code, out = run(cli, "replay", str(flight_copy), "--verify")
    assert code == 1
    assert "MISMATCH" in out and "0.5" in out


def test_replay_merges_all_drones_onto_one_recording(cli, flight, tmp_path):
    d, f = flight
    out = tmp_path / "merged.rrd"
    code, text = run(cli, "replay", str(d), "--save", str(out))
    assert code == 0, text
    assert recording_ids(out) == ["test-flight"]
    ent = read_rrd(out)
    for i in range(1, 6):
        for p in (f"/world/drones/{i}", f"/world/slots/{i}", f"/world/trails/{i}", f"/series/formation_error/{i}",
                  f"/series/phi/{i}", f"/series/jitter_ms/{i}"):
            assert p in ent, p
    assert "/world/leader" in ent and "/world/links" in ent
    # The merged formation error at the end equals the harness's truth (same definition, same data).
    errs = [series(ent, f"/series/formation_error/{i}")[1][-1, 0] for i in range(1, 6)]
    assert float(np.mean(errs)) == pytest.approx(f.swarm.error(), rel=0.02, abs=0.02)
    # The communication graph: in formation every configured link is fresh and drawn (one segment j -> i).
    strips = ent["/world/links"]["LineStrips3D:strips"]
    edges = sum(len(d.neighbours) for d in f.swarm.scn.drones)
    assert max(len(row) for row in strips) == edges > 0
    text = [x for row in ent["/log"]["TextLog:text"] for x in row]
    assert sum("HOVER -> FORMATION" in x for x in text) == 5


def test_replay_report_writes_table_and_plots(cli, flight, tmp_path):
    d, f = flight
    code, out = run(cli, "replay", str(d), "--report", "--report-dir", str(tmp_path / "rep"))
    assert code == 0, out
    for name in ("error.png", "trajectories.png", "estimates.png"):
        assert (tmp_path / "rep" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (tmp_path / "rep" / name).stat().st_size > 10_000
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert m["flight_id"] == "test-flight" and m["drones"] == [1, 2, 3, 4, 5]
    # The report's error (from the logged, GPS-like own states) matches the harness's truth at t = 2, 5 s.
    truth = np.array(f.truth)
    for T in (2, 5):
        want = float(np.interp(T, truth[:, 0], truth[:, 1]))
        assert m["error_at_s"][str(T)] == pytest.approx(want, rel=0.05, abs=0.01), T
    assert m["error_at_s"]["10"] is None  # a 6 s flight
    assert "| test-flight |" in (tmp_path / "rep" / "report.md").read_text()


def _cpu_vulkan() -> bool:
    """Mesa's lavapipe ICD (Debian mesa-vulkan-drivers; .ci/run installs it)."""
    from pathlib import Path

    # any() of each glob's first hit: a glob generator itself is always truthy, which made this
    # check pass (and the test fail, not skip) on a host without the driver.
    return any(next(Path(d).glob("lvp_icd*.json"), None) is not None
               for d in ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d"))


@pytest.mark.slow
@pytest.mark.skipif(not _cpu_vulkan(), reason="no CPU Vulkan driver (apt install mesa-vulkan-drivers)")
def test_replay_screenshot_renders_the_dashboard(cli, flight, tmp_path):
    import matplotlib.image as mpimg

    d, _ = flight
    png = tmp_path / "shot.png"
    code, out = run(cli, "replay", str(d), "--save", str(tmp_path / "m.rrd"), "--screenshot", str(png))
    assert code == 0, out
    img = mpimg.imread(png)
    assert img.shape[0] >= 800 and img.shape[1] >= 1400
    # Not an empty/loading viewer: the 3D view (left) and the plots (right) have drawn content.
    left, right = img[100:600, :1100, :3], img[60:800, 1200:, :3]
    assert left.std() > 0.03 and right.std() > 0.03


# -- dashboard ---------------------------------------------------------------------------------
def test_dashboard_decodes_the_wire_into_the_scene(tmp_path):
    rrd = tmp_path / "dash.rrd"
    rec = new_stream("dash-flight", rrd)
    dash = Dashboard(rec, "sw")
    n = 3
    for k in range(50):
        for suffix, payload in messages_at(n, k * 0.02, 1.8e9 + k * 0.02, k + 1):
            kind, _, i = suffix.partition("/")
            key = {"leader": "sw/leader/state", "state": f"sw/drone/{i}/state", "diag": f"sw/drone/{i}/diag"}[kind]
            dash.on_sample(key, payload)
        if k == 0:
            from agent.io.messages import CommandKind, CommandMsg

            offs, _ = layout(n)
            dash.on_sample("sw/command", encode(CommandMsg(1, 1.8e9, CommandKind.FORMATION, tuple(offs.items()))))
        dash.on_sample("sw/drone/1/state", b"garbage")
        if k % 10 == 0:
            dash.pump(1.8e9 + k * 0.02)
    dash.pump(1.8e9 + 1.0)
    rec.flush()
    rec.disconnect()
    assert dash.malformed == 50
    ent = read_rrd(rrd)
    t, e = series(ent, "/series/formation_error/2")
    assert len(t) >= 49  # the state before the first offsets has no slot yet
    # Formation error = |p_i - p0 - d_i| from the messages themselves (leader extrapolated to t_i).
    offs, graph = layout(n)
    from agent.io.messages import decode

    msgs = dict(messages_at(n, 49 * 0.02, 1.8e9 + 49 * 0.02, 50))
    s2, ld = decode(msgs["state/2"]), decode(msgs["leader"])
    want = np.linalg.norm(np.array(s2.position) - np.array(ld.position) - np.array(offs[2]))
    assert e[-1, 0] == pytest.approx(want, abs=1e-9)
    _, phi = series(ent, "/series/phi/3")
    assert phi.shape[1] == 6
    _, age = series(ent, "/series/link_age_ms/3/1")
    assert age.min() >= 15 and age.max() <= 25
    strips = ent["/world/links"]["LineStrips3D:strips"]
    assert max(len(r) for r in strips) == sum(len(v) for v in graph.values())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_dashboard_over_zenoh_saves_a_recording(tmp_path):
    import zenoh

    from agent.config import ZenohSpec
    from agent.io.zenoh_bus import zenoh_config

    port = _free_port()
    pub = zenoh.open(zenoh_config(ZenohSpec(listen=[f"tcp/127.0.0.1:{port}"])))
    rrd = tmp_path / "live.rrd"
    stop = threading.Event()
    ready = threading.Event()
    box: dict[str, Dashboard] = {}
    opts = DashboardOptions(swarm="zt", flight_id="zt-flight", connect=[f"tcp/127.0.0.1:{port}"], save=str(rrd))
    th = threading.Thread(target=lambda: box.setdefault("d", run_dashboard(opts, stop, lambda d: ready.set())))
    try:
        th.start()
        assert ready.wait(20)
        time.sleep(0.8)  # routes come up in ~0.5 s (library-facts)
        sent = publish_swarm(pub, "zt", 4, 2.0)
        time.sleep(0.3)
    finally:
        stop.set()
        th.join(20)
        pub.close()
    dash = box["d"]
    assert dash.malformed == 0 and dash.received >= 0.9 * sent * 4
    ent = read_rrd(rrd)
    assert recording_ids(rrd) == ["zt-flight"]
    for i in range(1, 5):
        t, _ = series(ent, f"/series/velocity/{i}")
        assert len(t) >= 0.9 * sent
        assert f"/series/d_hat/{i}" in ent
    text = [x for row in ent["/log"]["TextLog:text"] for x in row]
    assert sum("formation offsets" in x for x in text) == 1


def test_dashboard_cli_headless_save(cli, tmp_path):
    out = tmp_path / "cli.rrd"
    code, text = run(cli, "dashboard", "--swarm", "nobody", "--listen", f"tcp/127.0.0.1:{_free_port()}",
                     "--save", str(out), "--duration", "1", "--flight-id", "cli-flight")
    assert code == 0, text
    assert "0 samples" in text and recording_ids(out) == ["cli-flight"]
    code, text = run(cli, "dashboard", "--swarm", "nobody")
    assert code == 2 and "--save" in text


def test_synthetic_records_are_well_formed(tmp_path):
    # Guards the helper the bench and the browser test rely on.
    msgs = messages_at(9, 1.0, 1.8e9, 1)
    assert len(msgs) == 1 + 2 * 9
    assert all(isinstance(p, bytes) and p for _, p in msgs)
    assert {s for s, _ in msgs if s.startswith("state/")} == {f"state/{i}" for i in range(1, 10)}
