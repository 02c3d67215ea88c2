"""A spare takes a departed drone's place: the leader (LeaderCore) and every drone's AgentCore stepped
together, pure and deterministic (tests/agent/stepped.py). Drone 2 is landed; drone 3 heard only 2."""

from __future__ import annotations

import numpy as np

from agent.control.replan import Admission
from agent.leader import LeaderCore
from agent.runtime.joining import Stage
from agent.runtime.types import CommandKind, CommandMsg, CommandSender, GraphMsg, Phase
from agent.scenario import parse_scenario
from tests.agent.stepped import SteppedSwarm

SCN = parse_scenario({
    "name": "spare", "duration_s": 600, "rate_hz": 50,
    "leader": {"trajectory": {"type": "hover", "altitude_m": 10.0}},
    "drones": [{"id": 1, "offset_m": [0, 0, 0], "start_m": [0, 0, 0], "sees_leader": True},
               {"id": 2, "offset_m": [-3, -3, 0], "start_m": [-3, -3, 0], "neighbours": [1]},
               {"id": 3, "offset_m": [-6, -6, 0], "start_m": [-6, -6, 0], "neighbours": [2]},
               {"id": 4, "offset_m": [3, -6, 0], "start_m": [3, -9, 0], "neighbours": [1], "spare": True}]})


def wire(s: SteppedSwarm, leader: LeaderCore) -> list[CommandMsg | GraphMsg]:
    """Run one step with the leader's messages delivered; returns what the leader sent."""
    state, cmds = leader.step(s.now, s.now)
    for c in s.cores.values():
        c.on_leader(state, s.now)
        for m in cmds:
            c.on_graph(m, s.now) if isinstance(m, GraphMsg) else c.on_command(m, s.now)
    s.step()
    return cmds


def test_a_spare_takes_off_flies_in_and_the_departed_drones_follower_hears_it() -> None:
    s = SteppedSwarm(SCN)
    s.leader_on = False
    leader = LeaderCore(SCN, duration_s=1e9)
    s.listeners.append(leader.on_state)
    sent: list[CommandMsg | GraphMsg] = []
    min_sep = np.inf
    for _ in range(int(40 / s.dt)):
        sent += wire(s, leader)
        if leader.mode is CommandKind.START:
            break
    assert leader.mode is CommandKind.START and s.cores[4].sm.phase is Phase.READY   # the spare stayed down
    assert s.vehicles[4].p[2] == 0.0
    s.run(3.0)
    land_2 = CommandMsg(1, s.now, CommandKind.LAND, epoch=1, sender=CommandSender.GROUND, target=2)
    s.cores[2].on_command(land_2, s.now)
    for _ in range(int(60 / s.dt)):
        sent += wire(s, leader)
        air = [v.p for i, v in s.vehicles.items() if v.p[2] < -1.0 and s.cores[i].sm.phase is not Phase.LANDED]
        for a in range(len(air)):
            for b in range(a + 1, len(air)):
                min_sep = min(min_sep, float(np.linalg.norm(air[a] - air[b])))
        if leader.joining.stage[4] is Stage.JOINED and s.cores[3].neighbours.watched == {4}:
            break
    assert leader.joining.stage[4] is Stage.JOINED, (leader.joining.stage, s.phases())
    events = [e for e in leader.membership.book.events if isinstance(e, Admission)]
    assert [(e.drone_id, e.replaces, e.followers) for e in events] == [(4, 2, False), (4, 2, True)]
    targeted = [m for m in sent if isinstance(m, CommandMsg) and m.target == 4]
    assert {m.kind for m in targeted} == {CommandKind.TAKEOFF, CommandKind.START}
    assert s.cores[4].sm.phase is Phase.FORMATION and not s.cores[4].waiting_spare
    assert s.cores[3].neighbours.watched == {4}            # 3 heard only 2: now the spare in 2's place
    slot = np.array([-3.0, -3.0, -10.0])                   # drone 2's slot, the leader hovering at the origin
    assert np.linalg.norm(s.vehicles[4].p - slot) < 1.0
    assert min_sep >= 0.5, min_sep
    # The FORMATION table gives the spare drone 2's offset.
    table = [m for m in sent if isinstance(m, CommandMsg) and m.kind is CommandKind.FORMATION][-1].offsets_dict()
    assert table[4] == table[2] == (-3.0, -3.0, 0.0)


def test_a_spare_ignores_the_swarms_takeoff_and_start_but_not_a_land() -> None:
    s = SteppedSwarm(SCN)
    core = s.cores[4]
    assert core.waiting_spare
    core.on_command(CommandMsg(1, s.now, CommandKind.TAKEOFF, epoch=7), s.now)
    core.on_command(CommandMsg(2, s.now, CommandKind.START, epoch=7), s.now)
    assert core.mode is None
    core.on_command(CommandMsg(3, s.now, CommandKind.LAND, epoch=7), s.now)
    assert core.mode is CommandKind.LAND
    core.on_command(CommandMsg(4, s.now, CommandKind.TAKEOFF, epoch=7, target=4), s.now)
    assert core.mode is CommandKind.TAKEOFF and core.waiting_spare
    core.on_command(CommandMsg(5, s.now, CommandKind.START, epoch=7, target=4), s.now)
    assert core.mode is CommandKind.START and not core.waiting_spare


def test_a_spare_not_ready_or_of_another_build_is_not_admitted() -> None:
    leader = LeaderCore(SCN, duration_s=1e9, own_version="1.0")
    j = leader.joining
    assert j.why_not(4, {}, {}, "1.0") == "not heard"
    assert "runs 0.9" in (j.why_not(4, {4: Phase.READY}, {4: "0.9"}, "1.0") or "")
    assert "WAIT_HEALTHY" in (j.why_not(4, {4: Phase.WAIT_HEALTHY}, {4: "1.0"}, "1.0") or "")
    assert j.why_not(4, {4: Phase.READY}, {4: "1.0"}, "1.0") is None
