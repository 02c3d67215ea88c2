"""Commands that always arrive (issue 17, item 3): sender epochs, no silencing by one forged sequence
number, a ground LAND not undone by the leader's re-sent START, targeted commands, the leader's
LAND on stop and on its wait timeout, and `ddsmc swarm` against a stepped swarm's messages."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.commands.swarm import GroundSession
from agent.config import ZenohSpec
from agent.io.keys import command_key
from agent.io.messages import CommandMsg, decode, encode, new_epoch
from agent.io.zenoh_bus import ZenohBus
from agent.leader import LeaderCore, run_leader
from agent.runtime.neighbours import MAX_SEQ_JUMP, is_newer
from agent.runtime.types import CommandKind, CommandSender, Phase, StateMsg
from tests.agent.stepped import SteppedSwarm, three_drones

pytestmark = pytest.mark.timeout(60)


def _scn():
    return three_drones("cmd", third_hears=2)


def _send(s: SteppedSwarm, msg: CommandMsg) -> None:
    for c in s.cores.values():
        c.on_command(msg, s.now)


def test_a_restarted_leader_is_heard_when_it_sends_land():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    old = new_epoch()
    for k in range(200, 260):  # the first leader process has sent many levels
        _send(s, CommandMsg(k, s.now, CommandKind.START, epoch=old))
    s.run(1.0)
    restarted = CommandMsg(1, s.now, CommandKind.LAND, epoch=new_epoch())  # its counter back at 1
    _send(s, restarted)
    assert s.run(0.1, lambda s: all(p is Phase.LANDING for p in s.phases().values())), s.phases()


def test_one_forged_sequence_number_does_not_silence_a_drone():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    s.run(1.0)
    real = s.outputs[1]
    forged = StateMsg(1, 2**32 - 1, real.wall, real.report[0], real.report[1], Phase.FORMATION, 1, True, False)
    for c in (s.cores[2], s.cores[3]):
        c.on_peer(forged, s.now)
    s.run(3.0)
    # Drone 1's real messages are still heard: its followers stay in formation, nobody holds.
    assert s.phases() == {1: Phase.FORMATION, 2: Phase.FORMATION, 3: Phase.FORMATION}
    assert s.cores[2].neighbours.fresh(s.now).keys() == {1}


def test_ground_land_is_not_undone_by_the_leaders_resent_start():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    leader = new_epoch()
    _send(s, CommandMsg(500, s.now, CommandKind.START, epoch=leader))
    _send(s, CommandMsg(1, s.now, CommandKind.LAND, epoch=new_epoch(), sender=CommandSender.GROUND))
    for k in range(501, 510):  # the leader keeps re-sending its level
        _send(s, CommandMsg(k, s.now, CommandKind.START, epoch=leader))
        s.run(0.1)
    assert all(p is Phase.LANDING for p in s.phases().values()), s.phases()


def test_a_targeted_command_moves_only_its_drone():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    _send(s, CommandMsg(1, s.now, CommandKind.HOLD, epoch=new_epoch(), sender=CommandSender.GROUND, target=3))
    s.run(0.2)
    assert s.phases() == {1: Phase.FORMATION, 2: Phase.FORMATION, 3: Phase.HOLD}


def test_command_fields_survive_the_wire():
    m = CommandMsg(7, 1.5, CommandKind.LAND, epoch=123456, sender=CommandSender.GROUND, target=4)
    assert decode(encode(m)) == m


E = st.integers(0, 2**32 - 1)
SEQ = st.integers(0, 2**32 - 1)


@settings(max_examples=300, deadline=None)
@given(E, SEQ, st.lists(st.tuples(E, SEQ), max_size=5), st.integers(1, 500))
def test_no_message_silences_a_sender_for_long(epoch, seq0, forged, n_real):
    """Whatever few messages an intruder slips in, a real sender counting up at 50 Hz from seq0 is
    heard again within at most one restart gap of stamps (here: always, since the stamps move on)."""
    held = StateMsg(1, seq0, 0.0, (0, 0, 0), (0, 0, 0), Phase.FORMATION, 1, True, False, epoch)
    for e, sq in forged:
        f = StateMsg(1, sq, 0.0, (0, 0, 0), (0, 0, 0), Phase.FORMATION, 1, True, False, e)
        if is_newer(f, held):
            held = f
    accepted = 0
    for k in range(1, n_real + 1):
        m = StateMsg(1, (seq0 + k) % 2**32, 0.02 * k, (0, 0, 0), (0, 0, 0), Phase.FORMATION, 1, True, False, epoch)
        if is_newer(m, held):
            held, accepted = m, accepted + 1
    # At most ~1 s of real messages (RESTART_GAP_S) is lost, never more.
    assert accepted >= n_real - 51 or (seq0 + n_real) >= 2**32, (accepted, n_real)
    assert MAX_SEQ_JUMP < 2**32 - 1


# -- the leader ------------------------------------------------------------------------------

def test_leader_waits_for_every_drone_ready_and_holds_an_airborne_swarm():
    scn = _scn()
    core = LeaderCore(scn, duration_s=10)
    for i, ph in ((1, Phase.READY), (2, Phase.WAIT_HEALTHY), (3, Phase.READY)):
        core.on_state(StateMsg(i, 1, 0.0, (0, 0, 0), (0, 0, 0), ph, 255, True, False))
    _, cmds = core.step(0.0, 0.0)
    assert core.mode is None and core.readiness() == "1 READY, 2 WAIT_HEALTHY, 3 READY"
    restarted = LeaderCore(scn, duration_s=10)
    for i in (1, 2, 3):
        restarted.on_state(StateMsg(i, 9, 0.0, (0, 0, -10), (0, 0, 0), Phase.FORMATION, 1, True, False))
    _, cmds = restarted.step(0.0, 0.0)
    assert restarted.mode is CommandKind.HOLD and not restarted.orchestrate
    assert all(c.epoch == restarted.epoch for c in cmds) and restarted.epoch != core.epoch


def _free_port() -> int:
    import socket

    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        return int(sk.getsockname()[1])


async def _leader_commands(up_timeout_s: float, stop_after_s: float | None) -> list[CommandMsg]:
    port = _free_port()
    loop = asyncio.get_running_loop()
    got: list[CommandMsg] = []
    listener = ZenohBus(ZenohSpec(listen=[f"tcp/127.0.0.1:{port}"]), loop)
    stop = asyncio.Event()
    try:
        listener.subscribe(command_key("lc"), lambda m, t: got.append(m), accept=lambda m: isinstance(m, CommandMsg),
                           queue=True)
        if stop_after_s is not None:
            loop.call_later(stop_after_s, stop.set)
        await run_leader(_scn(), "lc", ZenohSpec(connect=[f"tcp/127.0.0.1:{port}"]), stop=stop,
                         up_timeout_s=up_timeout_s, land_timeout_s=1.5)
        await asyncio.sleep(0.3)
    finally:
        listener.close()
    return got


def test_leader_sends_land_when_its_wait_for_the_drones_times_out():
    got = asyncio.run(_leader_commands(up_timeout_s=1.0, stop_after_s=None))
    assert any(c.kind is CommandKind.LAND for c in got), [c.kind for c in got]
    assert not any(c.kind is CommandKind.TAKEOFF for c in got)  # no drone ever READY


def test_leader_sends_land_when_stopped():
    got = asyncio.run(_leader_commands(up_timeout_s=60.0, stop_after_s=1.0))
    lands = [c for c in got if c.kind is CommandKind.LAND]
    assert len(lands) >= 3, [c.kind for c in got]


# -- the ground tool's pure part -------------------------------------------------------------

def test_ground_session_reports_what_each_drone_did():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    g = GroundSession(CommandKind.LAND, new_epoch(), target=0)
    for i, out in s.outputs.items():
        g.on_state(StateMsg(i, out.seq, out.wall, out.report[0], out.report[1], out.phase, out.hops_to_leader,
                            True, False), s.now)
    msg = g.command(s.now, s.now)
    assert msg is not None and msg.sender is CommandSender.GROUND
    _send(s, msg)
    assert g.missing() == [1, 2, 3]
    s.run(0.1)
    for i, out in s.outputs.items():
        g.on_state(StateMsg(i, out.seq, out.wall, out.report[0], out.report[1], out.phase, out.hops_to_leader,
                            True, False), s.now)
    assert g.missing() == []
    rows = g.table(s.now)
    assert len(rows) == 4 and "FORMATION" in rows[1] and "LANDING" in rows[1]
    assert np.isfinite(g.acted_t[1])


def test_a_new_epoch_must_start_where_a_fresh_process_does():
    real = StateMsg(1, 5000, 100.0, (0, 0, -10), (0, 0, 0), Phase.FORMATION, 1, True, False, 77)
    forged = StateMsg(1, 2**32 - 1, 100.2, (0, 0, -10), (0, 0, 0), Phase.FORMATION, 1, True, False, 0)
    restarted = StateMsg(1, 1, 100.3, (0, 0, -10), (0, 0, 0), Phase.FORMATION, 1, True, False, 78)
    assert not is_newer(forged, real)   # a "new process" already at 2^32-1: not believed
    assert is_newer(restarted, real)    # a real restart counts from 1
