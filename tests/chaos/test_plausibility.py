"""Plausibility before trust (issue 17, item 1): a lying neighbour, an own GPS jump and a relay that
keeps claiming a path cannot steer the swarm. Stepped swarms (no sockets) and Hypothesis on the
pure filters."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.runtime.core import AgentCore
from agent.runtime.neighbours import MAX_SEQ_JUMP
from agent.runtime.plausibility import OwnTrack, PeerTrack, PlausibilitySettings, physical_problem
from agent.runtime.types import NO_PATH, Phase, StateMsg
from tests.agent.stepped import SteppedSwarm, settings_for, three_drones

NORTH = np.array([1.0, 0.0, 0.0])


def _scn(chain: bool = False):
    return three_drones("plaus", third_hears=2 if chain else 1)


def test_a_neighbour_reporting_30_m_north_does_not_drag_the_swarm():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    s.run(2.0)
    start = {i: v.p.copy() for i, v in s.vehicles.items()}

    def lie(m: StateMsg) -> StateMsg:
        if m.drone_id != 1:
            return m
        return dataclasses.replace(m, position=tuple(np.array(m.position) + 30 * NORTH))

    s.tamper = lie
    s.run(20.0)
    for i in (2, 3):
        moved = float(np.linalg.norm(s.vehicles[i].p - start[i]))
        assert moved < 1.0, (i, moved)
        assert s.phases()[i] in (Phase.FAILSAFE_HOLD, Phase.LANDING), s.phases()
        assert any(e.drone_id == 1 for e in s.outputs[i].excluded)
        # Not a reference, still an obstacle: the guard keeps avoiding where it says it is.
        assert 1 in s.cores[i].proximity
    assert "no path to the leader" in s.cores[2].level_reason or "implausible" in s.cores[2].level_reason
    # The hold names the lie for what it is, not as a silent neighbour.
    holds = [tr.reason for tr in s.cores[2].sm.transitions] + [s.cores[2].level_reason]
    assert not any("neighbours [1] stale" in r for r in holds), holds


def test_an_own_gps_jump_of_25_m_holds_and_is_not_chased():
    s = SteppedSwarm(_scn())
    s.fly_to_formation()
    s.run(2.0)
    start = s.vehicles[2].p.copy()
    s.position_offset[2] = 25 * NORTH
    s.run(5.0)
    moved = float(np.linalg.norm(s.vehicles[2].p - start))
    assert moved < 0.5, moved
    assert s.phases()[2] is Phase.FAILSAFE_HOLD
    assert "own position jumped 25" in s.cores[2].level_reason
    # The glitch ends (the fix is back on the track): the drone may resume.
    s.position_offset.pop(2)
    s.run(2.0)
    assert s.cores[2].own_track.glitch_m is None


def test_a_relay_repeating_its_path_claim_after_the_leader_stopped_is_not_believed():
    s = SteppedSwarm(_scn(chain=True))
    s.fly_to_formation()
    s.run(2.0)
    frozen: dict[str, float] = {}

    def stuck_relay(m: StateMsg) -> StateMsg:
        if m.drone_id != 1:
            return m
        # Drone 1 keeps saying "FORMATION, 1 hop", on the leader state it last heard.
        t = frozen.setdefault("path_t", m.path_t)
        return dataclasses.replace(m, hops_to_leader=1, flight_state=Phase.FORMATION, path_t=t)

    s.tamper = stuck_relay
    s.leader_on = False
    stopped = s.now
    assert s.run(14.0, lambda s: s.phases()[2] is Phase.FAILSAFE_HOLD and s.phases()[3] is Phase.FAILSAFE_HOLD), \
        s.phases()
    assert s.now - stopped < 13.0


def test_a_drone_held_while_the_formation_flew_on_re_joins_instead_of_blaming_its_neighbours():
    """Issue 17: a drone held > slot_m / speed (10 s at 1 m/s) found its neighbours "implausibly far
    from their slots" (judged from its own, parked, position), so it never re-joined and landed."""
    from agent.control.trajectory import LeaderTrajectory

    # slot_m 2 m (10 m in flight): the same held-too-long case in 3 s instead of 10.
    s = SteppedSwarm(_scn(), traj=LeaderTrajectory(kind="line", altitude_m=10.0, speed_mps=1.0),
                     plausibility=PlausibilitySettings(slot_m=2.0))
    s.fly_to_formation()
    s.run(1.0)
    s.filters.append(lambda rx, m: not (rx == 3 and m.drone_id == 1))  # 3 loses its only source
    assert s.run(1.0, lambda s: s.phases()[3] is Phase.FAILSAFE_HOLD)
    s.run(3.0)  # the formation flies 3 m on; 3 stays parked
    assert s.phases()[3] is Phase.FAILSAFE_HOLD
    s.filters.clear()
    assert s.run(3.0, lambda s: s.phases()[3] is Phase.FORMATION), (s.phases(), s.cores[3].level_reason)
    assert not s.outputs[3].excluded


def test_a_drone_whose_clock_jumped_is_no_reference_but_stays_an_obstacle():
    """Drone 1's wall clock jumps 1 h ahead: its states are no formation reference and carry no path
    claim for drone 2 (both rest on that clock), but 2's guard still places it where it is; once the
    clock is back, 1 is a reference again at once (decision 0104)."""
    core = AgentCore(settings_for(_scn(), 2))
    wall, now = 1.7e9, 100.0

    def state(seq: int, stamp: float, north: float = 0.0) -> StateMsg:
        return StateMsg(1, seq, stamp, (north, 0.0, -10.0), (1.0, 0.0, 0.0), Phase.FORMATION, 1, True, False,
                        epoch=5, path_t=stamp)

    assert not core.on_peer(state(1, wall + 3600.0), now, 0.0, recv_wall=wall)
    assert core.neighbours.fresh(now) == {}
    obstacle = core.proximity[1].msg
    assert obstacle.position == (0.0, 0.0, -10.0) and obstacle.t == wall
    assert obstacle.hops_to_leader == NO_PATH and obstacle.path_t == 0.0
    assert not core.on_peer(state(2, wall + 3600.02, 0.02), now + 0.02, 0.0, recv_wall=wall + 0.02)
    assert core.proximity[1].msg.seq == 2 and core.proximity[1].recv_t == now + 0.02   # it keeps moving
    assert core.on_peer(state(3, wall + 0.04, 0.04), now + 0.04, 0.0, recv_wall=wall + 0.04)  # clock back
    assert set(core.neighbours.fresh(now + 0.04)) == {1}
    # A position outside the radius is refused outright, also as an obstacle.
    far = dataclasses.replace(state(4, wall + 3600.0), position=(5000.0, 0.0, -10.0))
    assert not core.on_peer(far, now + 0.06, 0.0, recv_wall=wall + 0.06)
    assert core.proximity[1].msg.seq == 3


def test_a_forged_far_stamp_holds_a_drones_obstacle_slot_for_one_second_at_most():
    core = AgentCore(settings_for(_scn(), 2))
    wall, now = 1.7e9, 100.0
    forged = StateMsg(1, 1 + MAX_SEQ_JUMP, wall + 3600.0, (0.0, 30.0, -10.0), (0, 0, 0), Phase.FORMATION, 1, True,
                      False, epoch=5)
    core.on_proximity(forged, now, wall)
    real = [StateMsg(1, k, wall + 0.1 * k, (0.0, 0.0, -10.0), (0, 0, 0), Phase.FORMATION, 1, True, False, epoch=5)
            for k in range(1, 15)]
    taken = [k for k, m in enumerate(real, 1) if core.on_proximity(m, now + 0.1 * k, wall + 0.1 * k)]
    assert taken and taken[0] <= 11   # the receiver's clock orders it: > RESTART_GAP_S (1 s) later wins
    assert core.proximity[1].msg.position == (0.0, 0.0, -10.0)


def test_physical_bounds_name_the_problem():
    ps = PlausibilitySettings(radius_m=100.0, max_speed_mps=10.0, clock_window_s=2.0)
    ok = StateMsg(1, 1, 50.0, (10, 0, -10), (1, 0, 0), Phase.FORMATION, 1, True, False)
    assert physical_problem(ok, 50.5, ps) is None
    assert "from the origin" in str(physical_problem(dataclasses.replace(ok, position=(200, 0, 0)), 50.0, ps))
    assert "speed" in str(physical_problem(dataclasses.replace(ok, velocity=(0, 11, 0)), 50.0, ps))
    assert "stamp" in str(physical_problem(ok, 53.0, ps))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-2, 2)), min_size=2, max_size=40),
       st.integers(1, 39), st.floats(3.5, 1000.0))
def test_own_track_never_follows_a_jump_and_never_flags_a_consistent_track(velocities, k_jump, size):
    dt = 0.02
    track = OwnTrack(jump_m=3.0)
    p = np.zeros(3)
    for k, v in enumerate(velocities):
        q = np.array(v)
        p = p + q * dt
        fix = p + (np.array([size, 0.0, 0.0]) if k >= k_jump else 0.0)
        used = track.accept(fix, q, k * dt)
        if k < k_jump:
            assert track.glitch_m is None and np.allclose(used, fix)
        else:
            # The jump is flagged and the position used stays on the true track.
            assert track.glitch_m is not None
            assert float(np.linalg.norm(used - p)) < 0.5


def test_peer_track_recovers_after_being_consistent():
    ps = PlausibilitySettings(jump_m=3.0, slot_m=10.0, recover_s=1.0)
    tr = PeerTrack(ps)
    offs = {1: np.zeros(3), 2: np.array([0.0, 3.0, 0.0])}
    own = np.array([0.0, 3.0, -10.0])
    for k in range(200):
        t = 0.02 * k
        lying = 50 <= k < 100
        pos = (30.0 if lying else 0.0, 0.0, -10.0)
        tr.on_state(StateMsg(1, k, t, pos, (0, 0, 0), Phase.FORMATION, 1, True, False), t)
        out = tr.judge(t, own, offs, 2, {1: np.array(pos)})
        if lying:
            assert 1 in out
        if k >= 100 + 51:
            assert 1 not in out
