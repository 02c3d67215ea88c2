"""A routed swarm in flight: 3 network namespaces as hosts, a `ddsmc router` in each, the router links
through delaying and losing relays (20 ms +- 5 ms, 1 % loss), mutual TLS and the per-hop ACL on every
hop, the stub vehicles and agents spread across the hosts, the leader a client of host 1's router.
One short flight (a few seconds of formation); the 9-drone figures are bench/bench_routed.py's."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from sitl import netns
from sitl.relay import Impairment
from sitl.routed import RoutedFlight
from sitl.scenario import load_scenario, resize_scenario, with_duration

pytestmark = [pytest.mark.sitl, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
WHY_NOT = netns.unavailable()


@pytest.mark.skipif(WHY_NOT is not None, reason=f"network namespaces: {WHY_NOT}")
@pytest.mark.timeout(240)
def test_three_hosts_with_routers_fly_formation_over_delayed_lossy_tls_links(tmp_path: Path) -> None:
    base = with_duration(resize_scenario(load_scenario(ROOT / "configs/experiments/paper-gust-7.yaml"), 3), 8.0)
    scn = base.for_seed(base.seeds[0])
    with RoutedFlight(scn, tmp_path, hosts=3, tls=True, link=Impairment(0.020, 0.005, 0.01)) as flight:
        assert set(flight.host_of.values()) == {1, 2, 3}      # one drone per host: every pair crosses a link
        summary = asyncio.run(flight.fly())
        codes = flight.stop_agents()
    assert summary["landed"] and summary["t0"] is not None, summary
    assert set(codes.values()) == {0}, codes
    t, est = np.array(flight.truth.t), np.array(flight.truth.errors_estimate)
    window = (t >= 5.0) & (t <= 8.0)
    assert window.any()
    held = float(est[window].mean())
    assert held < 0.2, f"mean formation error on the estimates over 5-8 s: {held:.3f} m"
    stats = flight.relay_stats()
    assert len(stats) == 3                                    # the full mesh of router links
    for link, s in stats.items():
        assert s["chunks"] > 500, (link, s)                    # states and commands crossed every link
        assert 15.0 <= s["added_p50_ms"] <= 25.0, (link, s)
    assert sum(s["lost"] for s in stats.values()) > 0
    for k in (1, 2, 3):
        assert "listening on tls/" in (tmp_path / "logs" / f"router-h{k}.log").read_text()
    assert not netns.leftover(flight.net.tag)
