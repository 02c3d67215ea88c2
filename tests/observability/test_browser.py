"""The live dashboard in a real browser: `ddsmc dashboard --web` fed by a swarm on Zenoh, opened in
headless Debian chromium through Playwright (WebGL2 via SwiftShader), screenshotted.

Skipped unless /usr/bin/chromium and the playwright package exist (`make test-browser`)."""

from __future__ import annotations

import importlib.util
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.timeout(150),
    pytest.mark.skipif(not CHROMIUM.exists() or importlib.util.find_spec("playwright") is None,
                       reason="needs /usr/bin/chromium and playwright"),
]

ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _browser(pw: Any, tmp_path: Path) -> Any:
    """Headless Debian chromium with its own profile, the size the screenshots are judged at."""
    return pw.chromium.launch_persistent_context(str(tmp_path / "profile"), executable_path=str(CHROMIUM),
                                                 headless=True, args=ARGS, viewport={"width": 1600, "height": 900})


def _pixels(png: bytes) -> np.ndarray:
    import io

    import matplotlib.image as mpimg

    return mpimg.imread(io.BytesIO(png), format="png")[..., :3]


def test_live_dashboard_renders_in_headless_chromium(tmp_path):
    import zenoh
    from playwright.sync_api import sync_playwright

    from agent.config import ZenohSpec
    from agent.io.zenoh_bus import zenoh_config
    from agent.observability.dashboard import DashboardOptions, run_dashboard, web_url
    from agent.observability.synthetic import publish_swarm

    zport = _free_port()
    pub = zenoh.open(zenoh_config(ZenohSpec(listen=[f"tcp/127.0.0.1:{zport}"])))
    opts = DashboardOptions(swarm="br", flight_id="browser-flight", connect=[f"tcp/127.0.0.1:{zport}"], web=True,
                            web_port=_free_port(), grpc_port=_free_port())
    stop, ready = threading.Event(), threading.Event()
    dash_t = threading.Thread(target=run_dashboard, args=(opts, stop, lambda d: ready.set()), daemon=True)
    pub_t = threading.Thread(target=publish_swarm, args=(pub, "br", 5, 120.0), kwargs={"stop": stop}, daemon=True)
    try:
        dash_t.start()
        assert ready.wait(30)
        time.sleep(0.8)
        pub_t.start()
        with sync_playwright() as pw:
            ctx = _browser(pw, tmp_path)
            try:
                page = ctx.new_page()
                page.goto(web_url(opts), timeout=60_000)
                page.wait_for_selector("canvas", state="visible", timeout=90_000)
                time.sleep(8.0)  # the wasm viewer connects to the gRPC proxy and draws the first frames
                first = page.screenshot()
                time.sleep(3.0)
                second = page.screenshot()
            finally:
                ctx.close()
        (tmp_path / "browser.png").write_bytes(second)
    finally:
        stop.set()
        pub_t.join(10)
        dash_t.join(30)
        pub.close()
    a, b = _pixels(first), _pixels(second)
    # Not the loading screen (a flat dark page with a spinner): the views have drawn content ...
    assert b.std() > 0.05, b.std()
    assert len(np.unique((b.reshape(-1, 3) * 255).astype(np.uint8), axis=0)) > 200
    # ... and it is live: the swarm moved between the two screenshots.
    assert np.abs(a - b).mean() > 1e-4


def test_operator_panels_from_a_flying_demo(tmp_path):
    """The operator's view of a real flight: 3 stub vehicles, 3 agent processes and the leader (the
    demo's stack), `ddsmc dashboard --web` on the leader's Zenoh, the page in headless chromium once
    the formation flies. The status table, map, 3-D view and event log are drawn from the drones' own
    diagnostics; the screenshot is kept in out/dashboard-operator.png for docs/operations.md."""
    import asyncio

    from playwright.sync_api import sync_playwright

    from agent.observability.dashboard import DashboardOptions, run_dashboard, web_url
    from sitl.demo import DEFAULT_SCENARIO
    from sitl.scenario import load_scenario, resize_scenario, with_duration
    from sitl.stack import StackFlight

    base = with_duration(resize_scenario(load_scenario(DEFAULT_SCENARIO), 3), 40.0)
    scn = base.for_seed(base.seeds[0])
    shots: list[bytes] = []
    failures: list[BaseException] = []
    stop = threading.Event()
    with StackFlight(scn, tmp_path / "demo", seed=base.seeds[0], swarm="operatorview") as flight:
        opts = DashboardOptions(swarm=flight.swarm, flight_id=flight.flight_id, connect=[flight.leader_endpoint],
                                web=True, web_port=_free_port(), grpc_port=_free_port(), drone_ids=scn.ids,
                                offsets={d.id: d.offset_m for d in scn.drones},
                                graph={d.id: list(d.neighbours) for d in scn.drones})
        ready = threading.Event()
        dash_t = threading.Thread(target=run_dashboard, args=(opts, stop, lambda d: ready.set()), daemon=True)
        dash_t.start()
        assert ready.wait(30)

        def browse() -> None:
            try:
                deadline = time.monotonic() + 120.0
                while not flight.truth.t and time.monotonic() < deadline:  # formation flight not begun
                    time.sleep(0.2)
                with sync_playwright() as pw:
                    ctx = _browser(pw, tmp_path)
                    try:
                        page = ctx.new_page()
                        page.goto(web_url(opts), timeout=60_000)
                        page.wait_for_selector("canvas", state="visible", timeout=60_000)
                        for _ in range(3):
                            time.sleep(10.0)
                            shots.append(page.screenshot())
                    finally:
                        ctx.close()
            except BaseException as e:  # reported by the test thread
                failures.append(e)

        browser_t = threading.Thread(target=browse, daemon=True)
        browser_t.start()
        try:
            summary = asyncio.run(flight.fly())
        finally:
            browser_t.join(90)
            stop.set()
            dash_t.join(30)
    assert not failures, failures
    assert summary["landed"], summary
    assert shots, "no screenshot"
    out = Path(__file__).resolve().parents[2] / "out"
    out.mkdir(exist_ok=True)
    for k, shot in enumerate(shots):
        (out / f"dashboard-operator-{k}.png").write_bytes(shot)
    px = _pixels(shots[-1])
    assert px.std() > 0.05, px.std()
    assert len(np.unique((px.reshape(-1, 3) * 255).astype(np.uint8), axis=0)) > 200
