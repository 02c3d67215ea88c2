"""Formations commanded in flight: the leader validates, then blends from its activation time; the
ground tool (`ddsmc swarm formation`) sees the leader fly it, over real Zenoh on loopback."""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest

from agent.commands.formation import request_formation
from agent.config import ZenohSpec
from agent.control.transition import MAX_SLOT_RATE_MPS
from agent.leader import ACTIVATION_S, REQUEST_SEPARATION_M, RUNTIME_TRANSITION_S, LeaderCore, run_leader
from agent.runtime.types import CommandKind, CommandMsg, Phase, StateMsg
from agent.scenario import ScenarioError, load_scenario, parse_scenario
from sitl.ports import free_port_block

ROOT = Path(__file__).resolve().parents[2]
V = ROOT / "configs/experiments/paper-gust-7.yaml"
T = TypeVar("T")


def started(core: LeaderCore) -> float:
    for i in core.ids:
        core.on_state(StateMsg(i, 1, 0.0, (0, 0, -10), (0, 0, 0), Phase.HOVER, 1, True, False), 0.0)
    core.step(0.0, 0.0)
    core.step(0.02, 0.02)
    assert core.mode is CommandKind.START
    return 0.02


def close(a: dict[int, tuple[float, float, float]], b: dict[int, tuple[float, float, float]]) -> bool:
    return set(a) == set(b) and all(np.allclose(a[i], b[i]) for i in a)


def offsets_at(core: LeaderCore, now: float) -> dict[int, tuple[float, float, float]]:
    _, cmds = core.step(now, now)
    (f,) = [c for c in cmds if isinstance(c, CommandMsg) and c.kind is CommandKind.FORMATION]
    return f.offsets_dict()


def test_a_scaled_formation_starts_at_its_activation_time_and_blends_to_the_target() -> None:
    core = LeaderCore(load_scenario(V), duration_s=60.0)
    t0 = started(core)
    base = core.scenario.formation_offsets()
    wide = core.scenario.formation_offsets(None, 1.5)
    assert core.request_formation(t0 + 1.0, wide, REQUEST_SEPARATION_M) == []
    t_a = t0 + 1.0 + ACTIVATION_S
    # The farthest slot (drone 4 at 6.46 m from the leader) moves 3.23 m: at 0.5 m/s that takes 6.46 s.
    blend = max(float(np.linalg.norm(np.subtract(wide[i], base[i]))) for i in core.ids) / MAX_SLOT_RATE_MPS
    assert blend > RUNTIME_TRANSITION_S and core.formation.transition_s == pytest.approx(blend)
    assert close(offsets_at(core, t_a - 0.01), base)          # nothing moves before activation
    mid = offsets_at(core, t_a + blend / 2)
    for i in core.ids:
        assert np.allclose(mid[i], 1.25 * np.array(base[i]))
    steps = [offsets_at(core, t_a + 0.1 * k) for k in range(int(blend / 0.1) + 2)]
    rate = max(float(np.linalg.norm(np.subtract(b[i], a[i]))) / 0.1 for a, b in itertools.pairwise(steps)
               for i in a)
    assert rate <= MAX_SLOT_RATE_MPS + 1e-9
    assert close(steps[-1], wide)  # t_a + 6.5 s: the blend is over


def test_a_small_change_blends_over_the_shortest_transition() -> None:
    core = LeaderCore(load_scenario(V), duration_s=60.0)
    t0 = started(core)
    assert core.request_formation(t0, core.scenario.formation_offsets(None, 1.1), REQUEST_SEPARATION_M) == []
    assert core.formation.transition_s == RUNTIME_TRANSITION_S   # 0.65 m at most: 1.3 s at 0.5 m/s


def test_a_change_that_crosses_two_drones_is_refused_and_nothing_changes() -> None:
    core = LeaderCore(load_scenario(V), duration_s=60.0)
    t0 = started(core)
    swap = core.scenario.formation_offsets()
    swap[2], swap[3] = swap[3], swap[2]
    problems = core.request_formation(t0, swap, REQUEST_SEPARATION_M)
    assert problems and "drones 2 and 3 come 0.00 m apart at 50 %" in problems[0]
    assert close(offsets_at(core, t0 + 5.0), core.scenario.formation_offsets())
    assert "must name every drone" in core.request_formation(t0, {1: (0.0, 1.0, 0.0)}, 1.0)[0]


def test_named_formations_must_name_every_drone() -> None:
    base = {"name": "n", "duration_s": 10, "drones": [{"id": 1, "offset_m": [0, 1, 0], "sees_leader": True},
                                                      {"id": 2, "offset_m": [0, -1, 0], "neighbours": [1]}]}
    scn = parse_scenario({**base, "formations": {"line": {1: [2, 0, 0], 2: [-2, 0, 0]}}})
    assert scn.formation_offsets("line", 2.0) == {1: (4.0, 0.0, 0.0), 2: (-4.0, 0.0, 0.0)}
    with pytest.raises(KeyError, match="no formation 'box'"):
        scn.formation_offsets("box")
    with pytest.raises(ScenarioError, match=r"formations.line: must name every drone \[1, 2\]"):
        parse_scenario({**base, "formations": {"line": {1: [2, 0, 0]}}})


async def with_flying_leader(scn, swarm: str, spec: ZenohSpec, body: Callable[[], Awaitable[T]]) -> T:
    """Run `body` while a leader (no orchestration, its trajectory clock running as after START) serves `spec`."""
    stop = asyncio.Event()

    def clock_runs(core: LeaderCore, now: float) -> None:
        if core.t0 is None:
            core.t0 = now

    leader = asyncio.create_task(run_leader(scn, swarm, spec, orchestrate=False, stop=stop, on_tick=clock_runs))
    try:
        return await body()
    finally:
        stop.set()
        await leader


FLOWN_WITHIN_S = ACTIVATION_S + RUNTIME_TRANSITION_S + 4.0
SMALL = 1.1
"""The tool tests' change: small enough to blend over RUNTIME_TRANSITION_S (0.65 m at most)."""


@pytest.mark.timeout(60)
def test_the_ground_tool_sees_the_leader_fly_an_accepted_change_and_not_a_refused_one() -> None:
    scn = load_scenario(V)
    endpoint = f"tcp/127.0.0.1:{free_port_block(1)}"
    tool = ZenohSpec(connect=[endpoint])

    async def requests() -> tuple[bool, bool]:
        swap = scn.formation_offsets()
        swap[2], swap[3] = swap[3], swap[2]
        refused = await request_formation("fr", tool, swap, wait_s=2.5)
        accepted = await request_formation("fr", tool, scn.formation_offsets(None, SMALL), wait_s=FLOWN_WITHIN_S)
        return refused, accepted

    refused, accepted = asyncio.run(with_flying_leader(scn, "fr", ZenohSpec(listen=[endpoint]), requests))
    assert not refused and accepted


@pytest.mark.timeout(60)
def test_on_a_tls_swarm_the_ground_station_may_ask_and_a_drone_may_not(tmp_path: Path) -> None:
    """The swarm ACL's operator rule: the ground's request reaches the leader and is flown; the same
    request put with a drone's certificate is dropped by the leader's ingress ACL and never flown."""
    from agent.io.zenoh_bus import NodeIdentity
    from sitl.stack import make_certificates

    scn = load_scenario(V)
    make_certificates(tmp_path, "frtls", tuple(scn.ids))
    endpoint = f"tls/127.0.0.1:{free_port_block(1)}"
    tool = ZenohSpec(connect=[endpoint], tls_dir=str(tmp_path))
    wide = scn.formation_offsets(None, SMALL)

    async def requests() -> tuple[bool, bool]:
        as_drone = await request_formation("frtls", tool, wide, wait_s=3.0,
                                           identity=NodeIdentity("frtls", "drone-1", tuple(scn.ids)))
        as_ground = await request_formation("frtls", tool, wide, wait_s=FLOWN_WITHIN_S,
                                            identity=NodeIdentity("frtls", "ground", tuple(scn.ids)))
        return as_drone, as_ground

    leader_spec = ZenohSpec(listen=[endpoint], tls_dir=str(tmp_path))
    as_drone, as_ground = asyncio.run(with_flying_leader(scn, "frtls", leader_spec, requests))
    assert not as_drone and as_ground
