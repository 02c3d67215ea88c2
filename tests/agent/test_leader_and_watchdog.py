"""Leader orchestration (pure LeaderCore) and the agent's loop watchdog thread."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from agent.app import AgentStats
from agent.io.realtime import LoopWatchdog, sleep_until
from agent.leader import LeaderCore
from agent.runtime.types import CommandKind, Phase, StateMsg
from agent.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(30)


def report(core: LeaderCore, phase: Phase) -> None:
    for i in core.ids:
        core.on_state(StateMsg(i, 1, 0.0, (0, 0, -10), (0, 0, 0), phase, 1, True, False))


def kinds(cmds) -> list[CommandKind]:
    return [c.kind for c in cmds]


def test_leader_sequence_takeoff_start_when_all_up_then_land():
    scn = load_scenario(ROOT / "configs/experiments/paper-gust-7.yaml")
    core = LeaderCore(scn, duration_s=5.0)
    report(core, Phase.READY)
    core.phases.pop(3)                       # one drone not READY yet: no TAKEOFF (issue 17)
    st, cmds = core.step(0.0, 0.0)
    assert core.mode is None and kinds(cmds) == [CommandKind.FORMATION]
    assert "3 not heard" in core.readiness()
    report(core, Phase.READY)
    st, cmds = core.step(0.0, 0.0)
    assert CommandKind.TAKEOFF in kinds(cmds)
    assert st.trajectory_t < 0 and np.allclose(st.position, (0, 0, -10))
    report(core, Phase.HOVER)
    core.phases.pop(5)                       # one drone not heard yet: no START
    _, cmds = core.step(1.0, 1.0)
    assert core.mode is CommandKind.TAKEOFF
    report(core, Phase.HOVER)
    _, cmds = core.step(1.02, 1.02)
    assert core.mode is CommandKind.START and core.t0 == 1.02 and CommandKind.START in kinds(cmds)
    st, cmds = core.step(1.04, 1.04)
    assert cmds == [] and st.trajectory_t == pytest.approx(0.02)   # no repeat before MODE_REPEAT_S
    _, cmds = core.step(1.6, 1.6)
    assert kinds(cmds) == [CommandKind.START]                      # level re-sent
    core.step(6.02, 6.02)
    assert core.mode is CommandKind.LAND
    report(core, Phase.LANDED)
    core.step(7.0, 7.0)
    assert core.finished


def test_leader_sends_every_step_of_a_formation_transition():
    scn = parse_scenario({"name": "fc", "duration_s": 10, "formation_transition_s": 1.0,
                          "formation_changes": [{"t_s": 2.0, "scale": 2.0}],
                          "drones": [{"id": 1, "offset_m": [0, 1, 0], "sees_leader": True}]})
    core = LeaderCore(scn, duration_s=10.0)
    report(core, Phase.READY)
    core.step(0.0, 0.0)
    report(core, Phase.HOVER)
    core.step(0.02, 0.02)
    sent = []
    t = 0.04
    while t < 0.02 + 4.0:
        _, cmds = core.step(t, t)
        sent += [(t, c.offsets_dict()[1][1]) for c in cmds if c.kind is CommandKind.FORMATION]
        t += 0.02
    during = [y for tt, y in sent if 2.02 < tt < 3.0]
    assert len(during) > 40 and during == sorted(during) and 1.0 < during[0] < during[-1] < 2.0
    assert sent[-1][1] == pytest.approx(2.0)


class FakeLink:
    def __init__(self) -> None:
        self.zeroed = 0

    def zero_velocity_from_thread(self) -> bool:
        self.zeroed += 1
        return True


def test_watchdog_zeroes_once_per_stall_and_rearms():
    link, stats = FakeLink(), AgentStats()
    wd = LoopWatchdog(0.1, link, stats)  # type: ignore[arg-type]
    wd.start()
    try:
        for _ in range(10):                    # ticking: never trips
            wd.last_tick = time.monotonic()
            time.sleep(0.02)
        assert link.zeroed == 0
        time.sleep(0.4)                        # stalled: trips once
        assert link.zeroed == 1 and stats.watchdog_trips == 1
        wd.last_tick = time.monotonic()
        time.sleep(0.05)
        time.sleep(0.3)                        # stalls again: trips again
        assert link.zeroed == 2
    finally:
        wd.stop()


@pytest.mark.parametrize("margin", [0.0, 0.0015])
def test_sleep_until_never_returns_early_and_lets_the_loop_run(margin: float) -> None:
    """The tick's wait: at or after its deadline (never before: a tick must not run ahead of the
    sample it is locked to), the event loop's other work served during the wait, and one yield
    even when the deadline has already passed (a loop that overruns must not starve the rest)."""
    import asyncio

    async def main() -> tuple[list[float], int, bool]:
        ran = 0

        async def other() -> None:
            nonlocal ran
            while True:
                ran += 1
                await asyncio.sleep(0.001)

        task = asyncio.create_task(other())
        late = []
        for k in range(20):
            deadline = time.monotonic() + 0.004 + 0.0003 * k
            await sleep_until(deadline, time.monotonic, margin)
            late.append(time.monotonic() - deadline)
        before = ran
        flag = asyncio.Event()
        asyncio.get_running_loop().call_soon(flag.set)
        await sleep_until(time.monotonic() - 1.0, time.monotonic, margin)   # long past
        task.cancel()
        return late, before, flag.is_set()

    late, ran, yielded = asyncio.run(main())
    assert min(late) >= 0.0
    assert ran >= 20          # the other task ran while the ticks waited
    assert yielded


def test_leader_refuses_a_mixed_version_swarm_before_takeoff():
    scn = load_scenario(ROOT / "configs/field/swarm.yaml")
    core = LeaderCore(scn, 10.0, own_version="1.0+gaaa")
    _, cmds = core.step(0.0, 0.0)
    assert CommandKind.TAKEOFF not in kinds(cmds)  # waits for the drones' versions
    core.on_version(1, "1.0+gaaa")
    core.on_version(2, "1.0+gaaa")
    core.on_version(3, "0.9")
    _, cmds = core.step(0.1, 0.1)
    assert CommandKind.TAKEOFF not in kinds(cmds)
    assert core.refused is not None and "3 run 0.9" in core.refused


def test_leader_takes_off_when_versions_agree_or_after_the_wait():
    scn = load_scenario(ROOT / "configs/field/swarm.yaml")
    core = LeaderCore(scn, 10.0, own_version="1.0")
    report(core, Phase.READY)  # TAKEOFF goes out only once every drone is READY
    for i in (1, 2, 3):
        core.on_version(i, "1.0")
    _, cmds = core.step(0.0, 0.0)
    assert CommandKind.TAKEOFF in kinds(cmds) and core.refused is None
    quiet = LeaderCore(scn, 10.0, own_version="1.0")  # drones without diagnostics: warned, not refused
    report(quiet, Phase.READY)
    assert CommandKind.TAKEOFF not in kinds(quiet.step(0.0, 0.0)[1])
    assert CommandKind.TAKEOFF in kinds(quiet.step(1.1, 1.1)[1])


def test_version_cli_and_where_it_is_carried():
    from typer.testing import CliRunner

    from agent.cli import app
    from agent.io.messages import DiagMsg, decode_diag, encode_diag
    from agent.version import version

    res = CliRunner().invoke(app, ["--version"])
    assert res.exit_code == 0 and res.output.strip() == f"ddsmc {version()}"
    assert version().startswith("0.") or version()[0].isdigit()
    m = DiagMsg(3, 7, 1.8e9, 6, 0.25, (1.0,) * 6, (0.1,) * 6, (-1.0,) * 6, (0.0,) * 6, (1.0, 2.0, 3.0),
                ((1, 20.0),), version(), 2.5)
    assert decode_diag(encode_diag(m)).version == version() and encode_diag(decode_diag(encode_diag(m))) == \
        encode_diag(m)
