"""Drones leaving in flight: the leader's membership, the re-planned graph, the followers adopting it.

Socket-free: real AgentCores in the stepped swarm (tests/agent/stepped.py), the leader's
`Membership` fed with the states the swarm publishes, its GRAPH messages handed to every core.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.control.replan import LeaveReason
from agent.io.messages import decode, encode
from agent.leader import LeaderCore
from agent.records.publish import state_message
from agent.runtime.membership import Membership
from agent.runtime.types import CommandKind, GraphMsg, Phase, StateMsg
from agent.scenario import load_scenario
from tests.agent.stepped import SteppedSwarm

ROOT = Path(__file__).resolve().parents[2]
V = ROOT / "configs/experiments/paper-gust-7.yaml"
"""The paper's V: 1 hears the leader; 2 and 3 hear 1; 4 hears 2 only; 5 hears 3 and 2."""


class Ground:
    """The leader's side of the stepped swarm: membership from what the drones publish."""

    def __init__(self, sw: SteppedSwarm, deaf_to: set[int]) -> None:
        scn = sw.scn
        self.m = Membership({d.id: d.neighbours for d in scn.drones}, [d.id for d in scn.drones if d.sees_leader])
        self.sw, self.deaf_to, self.seq, self.graphs = sw, deaf_to, 0, []

    def step(self) -> None:
        sw = self.sw
        for i, rec in sw.outputs.items():
            if i not in self.deaf_to:
                self.m.on_state(state_message(rec), sw.now)
        self.m.step(sw.now, CommandKind.START)
        if self.m.due(sw.now):
            self.seq += 1
            msg = decode(encode(self.m.message(self.seq, sw.now, sw.now)))  # through the wire format
            assert isinstance(msg, GraphMsg)
            self.graphs.append((sw.now, msg))
            for c in sw.cores.values():
                c.on_graph(msg, sw.now)


def fly(sw: SteppedSwarm, ground: Ground, seconds: float) -> list[dict[int, Phase]]:
    phases = []
    for _ in range(round(seconds / sw.dt)):
        sw.step()
        ground.step()
        phases.append(sw.phases())
    return phases


def test_a_silent_relay_is_bypassed_before_its_only_follower_holds() -> None:
    sw = SteppedSwarm(load_scenario(V))
    sw.fly_to_formation()
    ground = Ground(sw, deaf_to=set())
    fly(sw, ground, 3.0)
    assert ground.graphs == [] and all(c.graph_epoch == 0 for c in sw.cores.values())
    dead = 2
    sw.filters.append(lambda _i, msg: msg.drone_id != dead)  # nobody hears drone 2 any more
    ground.deaf_to.add(dead)
    t_kill = sw.now
    phases = fly(sw, ground, 6.0)
    t_graph, first = ground.graphs[0]
    assert 0.4 <= t_graph - t_kill <= 0.5  # SILENT_S, on the leader's clock
    assert first.epoch == 1 and first.row(dead) is None
    assert first.row(4) == (False, (1,))     # 4 heard only 2: now 2's source, drone 1
    assert first.row(5) == (False, (1, 3))   # 5 keeps 3 and takes 1 in place of 2
    assert first.row(3) == (False, (1,))     # untouched
    # Drone 4 never had to hold: it had its new source before the old one went stale.
    assert all(p[4] is Phase.FORMATION for p in phases)
    assert sw.outputs[4].graph_epoch == 1 and sw.cores[4].neighbours.watched == {1}
    assert sw.outputs[4].hops_to_leader == 2
    # Re-sent as a level, never a new epoch without a new departure.
    assert {m.epoch for _, m in ground.graphs} == {1} and len(ground.graphs) >= 5
    (event,) = ground.m.book.events
    assert [(d.drone_id, d.reason) for d in event.departed] == [(dead, LeaveReason.SILENT)]


def test_a_drone_that_lands_on_its_own_leaves_and_its_followers_inherit_the_leader() -> None:
    sw = SteppedSwarm(load_scenario(V))
    sw.fly_to_formation()
    ground = Ground(sw, deaf_to=set())
    fly(sw, ground, 1.0)
    m = ground.m
    m.on_state(StateMsg(1, 10**6, sw.now, (0, 0, -5), (0, 0, 0), Phase.LANDING, 1, True, False), sw.now)
    ev = m.step(sw.now, CommandKind.START)
    assert ev is not None and ev.departed[0].reason is LeaveReason.FAILSAFE_LAND
    assert dict((i, (n, lead)) for i, n, lead in ev.reparented) == {2: ((), True), 3: ((), True)}


@pytest.mark.parametrize("taken", [Phase.PILOT, Phase.AUTOPILOT])
def test_a_drone_its_pilot_or_px4_took_over_leaves_and_its_only_follower_is_re_parented(taken: Phase) -> None:
    """Issue 17: a PILOT/AUTOPILOT drone is no reference; its follower used to hold, then land."""
    m = Membership({1: [], 2: [1], 3: [1], 4: [2], 5: [3, 2]}, [1])
    for i in range(1, 6):
        m.on_state(state(i, Phase.FORMATION), 1.0)
    m.on_state(state(2, taken), 1.1)
    ev = m.step(1.1, CommandKind.START)
    assert ev is not None and [(d.drone_id, d.reason) for d in ev.departed] == [(2, LeaveReason.TAKEN_OVER)]
    assert dict((i, (n, lead)) for i, n, lead in ev.reparented) == {4: ((1,), False), 5: ((1, 3), False)}


def state(i: int, phase: Phase) -> StateMsg:
    return StateMsg(i, 1, 0.0, (0, 0, -5), (0, 0, 0), phase, 1, True, False)


def test_no_departures_outside_formation_or_before_a_drone_was_up() -> None:
    m = Membership({1: [], 2: [1], 3: [1]}, [1])
    m.on_state(state(2, Phase.READY), 0.0)
    m.on_state(state(1, Phase.HOVER), 5.0)
    assert m.step(5.0, CommandKind.START) is None          # 2 never up: its silence is not a departure
    m.on_state(state(2, Phase.HOVER), 6.0)
    for k in range(16):                                    # 1 heard without a break until 9.0, 2 not
        m.on_state(state(1, Phase.FORMATION), 6.0 + 0.2 * k)
    assert m.step(9.0, CommandKind.TAKEOFF) is None        # not flying in formation yet
    assert m.step(9.0, CommandKind.LAND) is None           # the swarm lands: nobody leaves
    assert not m.due(9.0)
    ev = m.step(9.0, CommandKind.START)
    assert ev is not None and ev.after.ids == (1, 3) and ev.departed[0].drone_id == 2
    assert m.due(9.0)


def test_a_leader_that_hears_nobody_takes_nobody_out() -> None:
    # A stalled leader loop, or a leader cut off from every drone: all silent alike, nobody leaves.
    m = Membership({1: [], 2: [1], 3: [1]}, [1])
    for i in (1, 2, 3):
        m.on_state(state(i, Phase.FORMATION), 1.0)
    assert m.step(30.0, CommandKind.START) is None
    m.on_state(state(1, Phase.FORMATION), 30.0)           # the first state after the outage: the others
    assert m.step(30.0, CommandKind.START) is None        # have not had a chance yet
    for t in (30.1, 30.2, 30.3):
        m.on_state(state(1, Phase.FORMATION), t)
        m.on_state(state(2, Phase.FORMATION), t)
    assert m.step(30.3, CommandKind.START) is None
    m.on_state(state(1, Phase.FORMATION), 30.45)
    m.on_state(state(2, Phase.FORMATION), 30.45)
    ev = m.step(30.45, CommandKind.START)                 # 1 and 2 heard for 0.45 s since, 3 not
    assert ev is not None and [d.drone_id for d in ev.departed] == [3]


def test_the_leader_broadcasts_the_graph_on_the_command_key_and_logs_the_event(caplog) -> None:
    core = LeaderCore(load_scenario(V), duration_s=60.0)
    for i in core.ids:
        core.on_state(StateMsg(i, 1, 0.0, (0, 0, -10), (0, 0, 0), Phase.HOVER, 1, True, False), 0.0)
    core.step(0.0, 0.0)
    core.step(0.02, 0.02)
    assert core.mode is CommandKind.START
    def others_at(t: float) -> None:
        for i in core.ids:
            if i != 3:
                core.on_state(StateMsg(i, 2, t, (0, 0, -10), (0, 0, 0), Phase.FORMATION, 1, True, False), t)

    with caplog.at_level("WARNING", logger="ddsmc.leader"):
        for t in (0.1, 0.2, 0.3):
            others_at(t)
        _, cmds = core.step(0.3, 0.3)  # within SILENT_S of drone 3's last state
        assert not any(isinstance(c, GraphMsg) for c in cmds)
        for t in (0.4, 0.5):
            others_at(t)
        _, cmds = core.step(0.5, 0.5)
    graphs = [c for c in cmds if isinstance(c, GraphMsg)]
    assert len(graphs) == 1 and graphs[0].row(3) is None and graphs[0].row(5) == (False, (1, 2))
    assert "graph epoch 1: ['3 (silent)'] left" in caplog.text


@pytest.mark.parametrize("epoch", [0, 1])
def test_a_core_ignores_old_epochs_and_a_graph_without_it_changes_nothing_but_the_epoch(epoch: int) -> None:
    sw = SteppedSwarm(load_scenario(V))
    c = sw.cores[4]
    c.graph_epoch = 1
    assert not c.on_graph(GraphMsg(1, 0.0, epoch, ((1, True, ()), (4, True, ()))), 0.0)
    assert c.neighbours.watched == {2} and not c.sees_leader
    assert c.on_graph(GraphMsg(2, 0.0, 2, ((1, True, ()),)), 0.0)
    assert c.graph_epoch == 2 and c.neighbours.watched == {2}
