"""The Zenoh adapter over real loopback sessions: delivery, latest-value coalescing, malformed drops,
isolation between swarms on different ports."""

from __future__ import annotations

import asyncio
import socket
import time

import pytest

from agent.config import ZenohSpec
from agent.io.keys import state_key
from agent.io.messages import Phase, StateMsg
from agent.io.zenoh_bus import ZenohBus

pytestmark = pytest.mark.timeout(30)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def st(i: int, seq: int) -> StateMsg:
    return StateMsg(i, seq, time.time(), (1.0, 2.0, -10.0), (0.5, 0, 0), Phase.FORMATION, 1, True, False)


async def wait_for(pred, timeout: float = 5.0) -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise TimeoutError
        await asyncio.sleep(0.01)


async def test_delivers_decoded_messages_with_receive_time_on_the_loop():
    loop = asyncio.get_running_loop()
    pa, pb = free_port(), free_port()
    got: list[tuple[StateMsg, float]] = []
    a = ZenohBus(ZenohSpec(listen=[f"tcp/127.0.0.1:{pa}"]), loop)
    b = ZenohBus(ZenohSpec(listen=[f"tcp/127.0.0.1:{pb}"], connect=[f"tcp/127.0.0.1:{pa}"]), loop)
    try:
        b.subscribe(state_key("t", 1), lambda m, t: got.append((m, t)))
        await asyncio.sleep(0.6)  # routes come up after ~0.5 s
        before = time.monotonic()
        for k in range(1, 6):
            a.publish(state_key("t", 1), st(1, k))
            await asyncio.sleep(0.02)
        await wait_for(lambda: any(m.seq == 5 for m, _ in got))
        assert all(isinstance(m, StateMsg) for m, _ in got)
        assert all(t >= before for _, t in got)
    finally:
        a.close()
        b.close()


async def test_slow_loop_sees_only_the_latest_sample_per_key_and_malformed_are_dropped():
    loop = asyncio.get_running_loop()
    p = free_port()
    got: list[StateMsg] = []
    a = ZenohBus(ZenohSpec(listen=[f"tcp/127.0.0.1:{p}"]), loop)
    b = ZenohBus(ZenohSpec(connect=[f"tcp/127.0.0.1:{p}"]), loop)
    try:
        b.subscribe("t/drone/*/state", lambda m, t: got.append(m))
        await asyncio.sleep(0.6)
        time.sleep(0.05)
        got.clear()
        # Block the loop while 50 samples arrive: the drain must hand over only the newest.
        for k in range(1, 51):
            a.publish(state_key("t", 2), st(2, k))
        a.session.put(state_key("t", 2), b"garbage")
        time.sleep(0.3)
        await wait_for(lambda: bool(got))
        await asyncio.sleep(0.05)
        assert len(got) <= 2 and got[-1].seq == 50
        assert b.malformed == 1
    finally:
        a.close()
        b.close()


async def test_sessions_on_other_ports_do_not_cross_talk():
    loop = asyncio.get_running_loop()
    p1, p2 = free_port(), free_port()
    got: list[StateMsg] = []
    a = ZenohBus(ZenohSpec(listen=[f"tcp/127.0.0.1:{p1}"]), loop)
    b = ZenohBus(ZenohSpec(listen=[f"tcp/127.0.0.1:{p2}"]), loop)   # no connect, multicast off
    try:
        b.subscribe("t/**", lambda m, t: got.append(m))
        await asyncio.sleep(0.6)
        for k in range(10):
            a.publish(state_key("t", 1), st(1, k + 1))
        await asyncio.sleep(0.3)
        assert got == []
    finally:
        a.close()
        b.close()


async def test_polled_bus_delivers_only_on_drain_and_queues_every_command():
    from agent.io.keys import command_key
    from agent.io.messages import CommandKind, CommandMsg

    loop = asyncio.get_running_loop()
    p = free_port()
    states: list[StateMsg] = []
    cmds: list[CommandMsg] = []
    a = ZenohBus(ZenohSpec(listen=[f"tcp/127.0.0.1:{p}"]), loop)
    b = ZenohBus(ZenohSpec(connect=[f"tcp/127.0.0.1:{p}"]), loop, polled=True)
    try:
        b.subscribe(state_key("t", 1), lambda m, t: states.append(m))
        b.subscribe(command_key("t"), lambda m, t: cmds.append(m), queue=True)
        await asyncio.sleep(0.7)
        for k in range(1, 4):
            a.publish(state_key("t", 1), st(1, k))
        a.publish(command_key("t"), CommandMsg(1, time.time(), CommandKind.FORMATION, ((1, (0.0, 1.0, 0.0)),)))
        a.publish(command_key("t"), CommandMsg(2, time.time(), CommandKind.START))
        await wait_for(lambda: b.received >= 5)
        await asyncio.sleep(0.05)
        assert states == [] and cmds == []  # nothing reached the loop by itself
        assert b.drain() == 3
        assert [m.seq for m in states] == [3]  # state: the latest only
        assert [m.kind for m in cmds] == [CommandKind.FORMATION, CommandKind.START]  # commands: all, in order
        assert b.drain() == 0
    finally:
        a.close()
        b.close()


async def test_downsampled_key_arrives_at_its_rate_inside_zenoh_others_at_full_rate():
    loop = asyncio.get_running_loop()
    p = free_port()
    a = ZenohBus(ZenohSpec(listen=[f"tcp/127.0.0.1:{p}"]), loop)
    b = ZenohBus(ZenohSpec(connect=[f"tcp/127.0.0.1:{p}"]), loop, polled=True,
                 downsample={state_key("t", 2): 10.0})
    n = {1: 0, 2: 0}
    try:
        for i in (1, 2):
            b.subscribe(state_key("t", i), lambda m, t: n.__setitem__(m.drone_id, n[m.drone_id] + 1), queue=True)
        await asyncio.sleep(0.7)
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < 2.0:
            k += 1
            a.publish(state_key("t", 1), st(1, k))
            a.publish(state_key("t", 2), st(2, k))
            await asyncio.sleep(0.02)
        await asyncio.sleep(0.1)
        b.drain()
        assert n[1] >= 0.9 * k
        assert 12 <= n[2] <= 25  # 10 Hz over 2 s (+ the first sample, + timer slack)
        assert b.received == n[1] + n[2]  # the dropped samples never reached Python
    finally:
        a.close()
        b.close()


async def test_a_replay_cannot_displace_a_fresh_sample_waiting_in_the_slot():
    from agent.runtime.neighbours import is_newer

    loop = asyncio.get_running_loop()
    p = free_port()
    got: list[StateMsg] = []
    a = ZenohBus(ZenohSpec(listen=[f"tcp/127.0.0.1:{p}"]), loop)
    b = ZenohBus(ZenohSpec(connect=[f"tcp/127.0.0.1:{p}"]), loop, polled=True)
    try:
        b.subscribe(state_key("t", 1), lambda m, t: got.append(m),
                    newer=is_newer)
        await asyncio.sleep(0.7)
        a.publish(state_key("t", 1), st(1, 50))  # the live drone
        a.publish(state_key("t", 1), StateMsg(1, 1, time.time() - 100.0, (9.0, 9.0, -9.0), (0, 0, 0),
                                              Phase.FORMATION, 1, True, False))  # a replay right after it
        await wait_for(lambda: b.received >= 2)
        b.drain()
        assert [m.seq for m in got] == [50]
        assert b.stale_dropped == 1
    finally:
        a.close()
        b.close()
