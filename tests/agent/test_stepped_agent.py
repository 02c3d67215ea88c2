"""The whole agent stepped without sockets: flight sequence, stale data, failsafes, commands."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.control.trajectory import LeaderTrajectory
from agent.runtime.state_machine import ActionKind
from agent.runtime.types import NO_PATH, CommandKind, Phase
from agent.scenario import load_scenario, parse_scenario
from tests.agent.stepped import SteppedSwarm

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "configs/experiments/paper-gust-7.yaml"

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def scn():
    return load_scenario(PAPER)


def reasons(swarm: SteppedSwarm, drone: int) -> list[str]:
    return [f"{t.source.name}->{t.target.name}: {t.reason}" for t in swarm.outputs[drone].transitions]


def test_full_sequence_to_formation_converges_and_lands(scn):
    s = SteppedSwarm(scn, traj=LeaderTrajectory(kind="circle", altitude_m=10, speed_mps=1.0, radius_m=20))
    assert set(s.phases().values()) == {Phase.CONNECTING}
    s.run(0.1)
    assert set(s.phases().values()) == {Phase.READY}
    s.fly_to_formation()
    s.run(20.0)
    assert all(p is Phase.FORMATION for p in s.phases().values())
    assert s.error() < 0.1
    s.command(CommandKind.LAND)
    assert s.run(30, lambda sw: all(p is Phase.LANDED for p in sw.phases().values())), s.phases()
    assert not any(v.armed for v in s.vehicles.values())


def test_without_a_takeoff_command_nobody_arms(scn):
    s = SteppedSwarm(scn)
    s.run(3.0)
    assert set(s.phases().values()) == {Phase.READY}
    assert not any(v.armed for v in s.vehicles.values())


def test_start_from_the_ground_arms_climbs_and_enters_formation(scn):
    s = SteppedSwarm(scn)
    s.run(0.2)
    s.command(CommandKind.START)
    assert s.run(30, lambda sw: all(p is Phase.FORMATION for p in sw.phases().values())), s.phases()


def test_formation_setpoints_only_in_formation(scn):
    s = SteppedSwarm(scn)
    s.run(0.2)
    s.command(CommandKind.TAKEOFF)
    for _ in range(300):
        s.step()
        for out in s.outputs.values():
            assert (out.setpoint is not None) == (out.phase is Phase.FORMATION)


def test_stale_neighbour_is_dropped_but_a_remaining_path_keeps_formation(scn):
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.run(5.0)
    # Drone 5 listens to 3 and 2; cut 3 -> 5 only.
    s.filters.append(lambda rx, m: not (rx == 5 and m.drone_id == 3))
    s.run(1.0)
    assert s.phases()[5] is Phase.FORMATION
    assert s.outputs[5].control is not None
    assert s.cores[5].controller.snapshot()["sources"] == ["2"]


def test_losing_every_path_to_the_leader_holds_and_recovers(scn):
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.run(3.0)
    s.filters.append(lambda rx, m: m.drone_id != 1)   # nobody hears drone 1
    s.run(1.0)
    ph = s.phases()
    assert ph[1] is Phase.FORMATION
    assert all(ph[i] is Phase.FAILSAFE_HOLD for i in (2, 3, 4, 5)), ph
    assert s.vehicles[2].mode == "hold"
    assert s.outputs[2].hops_to_leader == NO_PATH
    assert "no path to the leader" in s.outputs[2].failsafe.reason
    assert "[1]" in s.outputs[2].failsafe.reason
    s.filters.clear()
    assert s.run(3.0, lambda sw: all(p is Phase.FORMATION for p in sw.phases().values())), s.phases()


def test_leader_loss_holds_the_whole_swarm_through_hop_counts(scn):
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.run(2.0)
    s.leader_on = False
    s.run(1.5)
    assert set(s.phases().values()) == {Phase.FAILSAFE_HOLD}, s.phases()
    assert "leader stale" in s.outputs[1].failsafe.reason


def test_cycle_does_not_keep_vouching_after_the_leader_is_lost():
    scn = parse_scenario({
        "name": "cycle", "duration_s": 10,
        "drones": [{"id": 1, "offset_m": [0, 0, 0], "sees_leader": True},
                   {"id": 2, "offset_m": [0, 2, 0], "neighbours": [1, 3]},
                   {"id": 3, "offset_m": [0, 4, 0], "neighbours": [2]}]})
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.run(1.0)
    s.filters.append(lambda rx, m: m.drone_id != 1)
    s.run(1.5)
    assert s.phases()[2] is Phase.FAILSAFE_HOLD and s.phases()[3] is Phase.FAILSAFE_HOLD, s.phases()


def test_stale_own_state_holds(scn):
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.run(1.0)
    s.own_state_on[4] = False
    s.run(0.5)
    assert s.phases()[4] is Phase.FAILSAFE_HOLD
    assert "own state stale" in s.outputs[4].failsafe.reason
    assert s.outputs[4].setpoint is None
    s.own_state_on[4] = True
    assert s.run(2.0, lambda sw: sw.phases()[4] is Phase.FORMATION)


def test_nan_own_position_holds_and_never_reaches_the_setpoint(scn):
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.nan_position.add(3)
    for _ in range(10):
        s.step()
        sp = s.outputs[3].setpoint
        assert sp is None or np.all(np.isfinite(sp))
    assert s.phases()[3] is Phase.FAILSAFE_HOLD
    assert "not finite" in s.outputs[3].failsafe.reason


def test_hold_that_does_not_recover_escalates_to_land(scn):
    s = SteppedSwarm(scn, hold_before_land_s=2.0)
    s.fly_to_formation()
    s.leader_on = False
    assert s.run(5.0, lambda sw: sw.phases()[1] is Phase.LANDING), s.phases()
    assert s.vehicles[1].mode == "land"


def test_swarm_hold_then_start_resumes(scn):
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.run(1.0)
    s.command(CommandKind.HOLD)
    s.run(0.1)
    assert set(s.phases().values()) == {Phase.HOLD}
    assert all(v.mode == "hold" for v in s.vehicles.values())
    s.run(2.0)
    assert set(s.phases().values()) == {Phase.HOLD}  # a commanded hold never resumes by itself
    s.command(CommandKind.START)
    s.run(0.1)
    assert set(s.phases().values()) == {Phase.FORMATION}


def test_formation_change_command_moves_the_swarm(scn):
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.run(10.0)
    new = {d.id: tuple(2.0 * np.array(d.offset_m)) for d in scn.drones}
    s.command(CommandKind.FORMATION, new)
    assert np.allclose(s.cores[5].offsets[5], new[5])
    s.run(15.0)
    assert s.error() < 0.1


def test_formation_command_missing_a_drone_is_rejected(scn):
    s = SteppedSwarm(scn)
    before = s.cores[1].offsets[1].copy()
    s.command(CommandKind.FORMATION, {1: (9.0, 9.0, 0.0)})
    assert np.allclose(s.cores[1].offsets[1], before)
    assert s.cores[1].rejected_commands == 1


def test_arm_rejected_retries_then_aborts(scn):
    s = SteppedSwarm(scn)
    s.vehicles[2].reject.add(ActionKind.ARM)
    s.run(0.2)
    s.command(CommandKind.TAKEOFF)
    assert s.run(20.0, lambda sw: sw.phases()[2] is Phase.ABORTED), s.phases()
    assert not s.vehicles[2].armed


def test_offboard_rejected_goes_to_failsafe_hold_and_retries(scn):
    s = SteppedSwarm(scn)
    s.run(0.2)
    s.command(CommandKind.TAKEOFF)
    assert s.run(30, lambda sw: all(p is Phase.HOVER for p in sw.phases().values()))
    s.vehicles[1].reject.add(ActionKind.START_OFFBOARD)
    s.command(CommandKind.START)
    s.run(0.5)
    assert s.phases()[1] is Phase.FAILSAFE_HOLD
    s.vehicles[1].reject.clear()
    assert s.run(3.0, lambda sw: sw.phases()[1] is Phase.FORMATION)


def test_shutdown_in_the_air_holds_or_lands(scn):
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    acts = s.cores[1].shutdown(s.now, "hold")
    assert [a.kind for a in acts] == [ActionKind.HOLD]
    assert s.cores[1].sm.phase is Phase.HOLD
    acts = s.cores[2].shutdown(s.now, "land")
    assert [a.kind for a in acts] == [ActionKind.LAND]
    assert s.cores[3].tick(s.inputs(3)).setpoint is not None
    assert s.cores[1].tick(s.inputs(1)).setpoint is None


def test_unexpected_disarm_in_flight_is_reported(scn):
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.vehicles[4].armed = False
    s.run(0.1)
    assert s.phases()[4] is Phase.LANDED
