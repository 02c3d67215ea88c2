"""Separation guard, geofence, setpoint limits and the failsafe ladder, without sockets."""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.control.trajectory import LeaderTrajectory
from agent.io.chaos_bus import ChaosBus, ChaosError, ChaosSpec, check_loopback
from agent.runtime.failsafe import Level
from agent.runtime.guard import Geofence, GuardSettings, TrackingDeficit, clamp, guard_setpoint
from agent.runtime.state_machine import ActionKind
from agent.runtime.types import CommandKind, Phase, StateMsg
from agent.scenario import load_scenario
from tests.agent.stepped import SteppedSwarm

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "configs/experiments/paper-gust-7.yaml"
pytestmark = pytest.mark.timeout(60)

finite = st.floats(-20, 20, allow_nan=False)
vec = st.tuples(finite, finite, finite).map(np.array)


@settings(max_examples=200, deadline=None)
@given(p=vec, pj=vec, v=vec, vj=vec)
def test_guarded_setpoint_satisfies_the_barrier_against_one_drone(p, pj, v, vj):
    s = GuardSettings(max_speed_mps=1e9, max_vertical_speed_mps=1e9)  # limits off: barrier alone
    r = guard_setpoint(v, p, [(pj, vj)], s)
    d = float(np.linalg.norm(p - pj))
    assert np.all(np.isfinite(r.velocity))
    if 1e-6 < d <= s.activate_m:
        n = (p - pj) / d
        floor = float(vj @ n) - s.gain * (d - s.min_separation_m - s.margin_m)
        assert float(r.velocity @ n) >= floor - 1e-9


@settings(max_examples=200, deadline=None)
@given(p=vec, pj=vec, v=vec, vj=vec, deficit=vec)
def test_the_barrier_holds_on_what_the_vehicle_will_do_with_its_tracking_deficit(p, pj, v, vj, deficit):
    s = GuardSettings(max_speed_mps=1e9, max_vertical_speed_mps=1e9)
    r = guard_setpoint(v, p, [(pj, vj)], s, tuple(deficit))
    d = float(np.linalg.norm(p - pj))
    if 1e-6 < d <= s.activate_m:
        n = (p - pj) / d
        floor = float(vj @ n) - s.gain * (d - s.min_separation_m - s.margin_m)
        assert float((r.velocity + deficit) @ n) >= floor - 1e-9


def test_a_formation_drifting_in_a_wind_is_not_driven_downwind_by_its_own_guards():
    """From a 7 m/s wind-step flight's tick record (0104): drone 1's law commands 6.5 m/s upwind (west);
    it and drone 2, 2.33 m behind it (west), both drift 3 m/s east. Judged on setpoints alone, drone 2
    "comes at" drone 1 at 3 m/s, so drone 1 was made to flee east at >= 1.75 m/s: every guard pushed
    the swarm downwind (16 m). With drone 1's deficit (+9.5 m/s east: it flies -6.5, moves +3) the
    gap is seen to hold, and the upwind command goes through."""
    s = GuardSettings()
    p1, p2 = np.array([0.0, 2.33, -10.0]), np.array([0.0, 0.0, -10.0])
    drift = np.array([0.0, 3.0, 0.0])
    want = np.array([0.0, -6.5, 0.0])
    blind = guard_setpoint(want, p1, [(p2, drift)], s)
    assert blind.velocity[1] >= 1.74  # the old behaviour: forced downwind
    seen = guard_setpoint(want, p1, [(p2, drift)], s, (0.0, 9.5, 0.0))
    assert seen.velocity[1] == pytest.approx(-6.5) and not seen.separation_active
    # A deficit that carries the drone *towards* the other makes the barrier stricter, not looser.
    pushed = guard_setpoint(np.zeros(3), p1, [(p2, np.zeros(3))], s, (0.0, -2.0, 0.0))
    assert pushed.velocity[1] >= 2.0 - s.gain * (2.33 - 1.5) - 1e-9 and pushed.separation_active


def test_the_tracking_deficit_is_what_the_velocity_loop_cannot_do_not_its_lag():
    def fly(drift: float) -> float:
        """A step to 2 m/s flown by PX4's loop (first order 0.55 s after 0.2 s dead time), plus `drift`."""
        td, v, out = TrackingDeficit(), 0.0, (0.0, 0.0, 0.0)
        for k in range(250):
            t = 0.02 * k
            out = td.update(t, (v + drift, 0.0, 0.0))
            td.sent(t, (2.0, 0.0, 0.0))
            v += 0.02 / 0.55 * ((2.0 if t >= 0.2 else 0.0) - v)
        return out[0]

    assert fly(0.0) == 0.0                          # the loop's own lag is no deficit
    assert fly(3.0) == pytest.approx(2.5, abs=0.1)  # a drift it cannot reject is (beyond the 0.5 m/s deadband)
    td = TrackingDeficit()
    td.update(0.0, (0.0, 0.0, 0.0))
    td.reset()
    assert td.value == (0.0, 0.0, 0.0)


def test_two_drones_flying_head_on_never_come_closer_than_the_minimum():
    s = GuardSettings()
    p = [np.array([0.0, 0.0, -10.0]), np.array([10.0, 0.3, -10.0])]
    q = [np.zeros(3), np.zeros(3)]
    want = [np.array([3.0, 0.0, 0.0]), np.array([-3.0, 0.0, 0.0])]  # formation says: swap places
    dt, tau, closest = 0.02, 0.25, math.inf
    for _ in range(int(20 / dt)):
        sp = [guard_setpoint(want[i], p[i], [(p[1 - i], q[1 - i])], s).velocity for i in range(2)]
        for i in range(2):  # first-order velocity tracking, as the vehicles have
            q[i] = q[i] + (sp[i] - q[i]) * dt / tau
            p[i] = p[i] + q[i] * dt
        closest = min(closest, float(np.linalg.norm(p[0] - p[1])))
    # Both brake (each assumes the other will not), so they park a little outside min + margin.
    assert s.min_separation_m <= closest < s.min_separation_m + s.margin_m + 0.6


def test_geofence_keeps_a_drone_inside_and_pushes_it_back():
    fence = Geofence(north_m=(-5.0, 5.0), down_m=(-20.0, -2.0))
    s = GuardSettings(geofence=fence)
    p = np.array([0.0, 0.0, -10.0])
    for _ in range(2000):
        v = guard_setpoint(np.array([4.0, 0.0, 2.0]), p, [], s).velocity
        p = p + v * 0.02
    assert fence.contains(p) and p[0] == pytest.approx(5.0, abs=0.05) and p[2] == pytest.approx(-2.0, abs=0.05)
    outside = guard_setpoint(np.zeros(3), np.array([8.0, 0.0, -10.0]), [], s)
    assert outside.fence_active and outside.velocity[0] < 0


def test_limits_and_non_finite_input():
    v, ch = clamp(np.array([6.0, 8.0, -5.0]), 5.0, 2.0)
    assert ch and math.hypot(v[0], v[1]) == pytest.approx(5.0) and v[2] == -2.0
    r = guard_setpoint(np.array([np.nan, 0, 0]), np.zeros(3), [], GuardSettings())
    assert np.all(r.velocity == 0)


def test_formation_command_that_would_collide_is_overridden_by_the_guard():
    scn = load_scenario(PAPER)
    s = SteppedSwarm(scn, traj=LeaderTrajectory(kind="hover", altitude_m=10))
    s.fly_to_formation()
    s.run(8.0)
    offs = {d.id: tuple(d.offset_m) for d in scn.drones}
    offs[2] = offs[3]  # two drones told to share a place
    s.command(CommandKind.FORMATION, offs)
    closest = math.inf
    for _ in range(int(10 / s.dt)):
        s.step()
        closest = min(closest, float(np.linalg.norm(s.vehicles[2].p - s.vehicles[3].p)))
    assert closest >= 1.0, closest
    assert s.cores[2].guard_active_ticks > 0 and s.cores[3].guard_active_ticks > 0


def test_ladder_degraded_then_hold_then_land_with_reasons():
    scn = load_scenario(PAPER)
    s = SteppedSwarm(scn, hold_before_land_s=3.0)
    s.fly_to_formation()
    s.run(2.0)
    assert s.cores[5].level is Level.OK
    s.filters.append(lambda rx, m: not (rx == 5 and m.drone_id == 3))  # drone 5 stops hearing 3
    s.run(1.0)
    assert s.cores[5].level is Level.DEGRADED and s.phases()[5] is Phase.FORMATION
    assert "[3] stale" in s.cores[5].level_reason
    s.filters.append(lambda rx, m: not (rx == 5 and m.drone_id == 2))  # and 2: no path left
    s.run(1.0)
    assert s.cores[5].level is Level.HOLD and "no path to the leader" in s.cores[5].level_reason
    s.run(3.5)
    assert s.cores[5].level is Level.LAND and s.phases()[5] is Phase.LANDING
    assert [lv[2] for lv in s.cores[5].level_log][-3:] == [Level.DEGRADED, Level.HOLD, Level.LAND]
    assert s.phases()[1] is Phase.FORMATION  # the others fly on


def test_frozen_telemetry_while_moving_is_stale_own_state():
    scn = load_scenario(PAPER)
    s = SteppedSwarm(scn, traj=LeaderTrajectory(kind="circle", altitude_m=10, speed_mps=2.0, radius_m=20))
    s.fly_to_formation()
    s.run(3.0)
    frozen_p, frozen_q = s.vehicles[2].p.copy(), s.vehicles[2].q.copy()
    s.own_state_on[2] = False  # the harness stops feeding; we feed frozen values with fresh times
    for _ in range(int(1.0 / s.dt)):
        s.cores[2].on_position(frozen_p, s.now)
        s.cores[2].on_velocity(frozen_q, s.now)
        s.step()
    assert s.phases()[2] is Phase.FAILSAFE_HOLD
    assert "frozen" in s.cores[2].level_reason


def test_still_drone_in_hover_is_not_judged_frozen():
    scn = load_scenario(PAPER)
    s = SteppedSwarm(scn)
    s.fly_to_formation()
    s.run(15.0)  # hover leader: the formation settles and setpoints go to ~0
    assert all(p is Phase.FORMATION for p in s.phases().values())


def test_low_battery_lands():
    scn = load_scenario(PAPER)
    s = SteppedSwarm(scn, land_battery_pct=15.0)
    s.fly_to_formation()
    s.battery[4] = 40.0
    s.run(0.5)
    assert s.phases()[4] is Phase.FORMATION
    s.battery[4] = 12.0
    s.run(0.2)
    assert s.phases()[4] is Phase.LANDING and "battery 12 %" in s.cores[4].level_reason


def test_proximity_ignores_own_id_unknown_ids_and_replays():
    scn = load_scenario(PAPER)
    s = SteppedSwarm(scn)
    c = s.cores[1]
    m = StateMsg(4, 10, 1.0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), Phase.FORMATION, 2, True, False)
    assert c.on_proximity(m, 1.0)
    assert not c.on_proximity(m, 1.1)  # same seq: a replay
    assert not c.on_proximity(StateMsg(1, 11, 1.0, (0.0,) * 3, (0.0,) * 3, Phase.FORMATION, 2, True, False), 1.2)
    assert not c.on_proximity(StateMsg(99, 11, 1.0, (0.0,) * 3, (0.0,) * 3, Phase.FORMATION, 2, True, False), 1.2)


# -- the chaos bus wrapper ---------------------------------------------------------------------

def test_chaos_spec_is_strict_and_loopback_only():
    with pytest.raises(ChaosError, match="unknown"):
        ChaosSpec.parse({"los": 0.3})
    with pytest.raises(ChaosError, match="loss"):
        ChaosSpec.parse({"loss": 1.5})
    with pytest.raises(ChaosError):
        ChaosSpec.parse([1])
    check_loopback(["tcp/127.0.0.1:7447", "tcp/localhost:1"])
    with pytest.raises(ChaosError, match="not loopback"):
        check_loopback(["tcp/127.0.0.1:7447", "tcp/10.0.0.2:7447"])


class _Inner:
    def __init__(self) -> None:
        self.handlers: list = []
        self.sent: list = []

    def subscribe(self, key, handler, accept=None, **options):
        self.handlers.append(handler)

    def publish(self, key, msg):
        self.sent.append(msg)

    def close(self):
        pass


async def test_chaos_bus_loss_is_seeded_and_delay_shifts_receive_time(tmp_path):
    f = tmp_path / "chaos.json"
    f.write_text(json.dumps({"loss": 0.3, "seed": 1}))
    loop = asyncio.get_running_loop()
    inner = _Inner()
    bus = ChaosBus(inner, f, loop)
    got: list[float] = []
    bus.subscribe("k", lambda m, t: got.append(t))
    for k in range(2000):
        inner.handlers[0]("m", float(k))
    assert 0.25 < bus.dropped / 2000 < 0.35
    f.write_text(json.dumps({"delay_s": 0.2, "clock_jump_s": 100.0}))
    bus._checked = -1e9
    got.clear()
    t_in = loop.time()
    inner.handlers[0]("m", 0.0)
    assert got == []
    await asyncio.sleep(0.3)
    assert len(got) == 1 and got[0] - t_in >= 0.19  # receive time is the late hand-over
    m = StateMsg(4, 10, 1.0, (0.0,) * 3, (0.0,) * 3, Phase.FORMATION, 2, True, False)
    bus.publish("k", m)
    assert inner.sent[-1].t == 101.0


def test_agent_restarted_mid_air_holds_then_rejoins_on_start():
    from agent.runtime.core import AgentCore
    from tests.agent.stepped import settings_for

    scn = load_scenario(PAPER)
    s = SteppedSwarm(scn, traj=LeaderTrajectory(kind="hover", altitude_m=10))
    s.fly_to_formation()
    s.run(5.0)
    s.cores[4] = AgentCore(settings_for(scn, 4))  # a fresh process: CONNECTING, knows nothing
    s.vehicles[4].act(ActionKind.HOLD, None)  # PX4's offboard-loss failsafe parked it
    s.vehicles[4].reject = {ActionKind.TAKEOFF}  # as PX4 (and the SITL stub) refuse a takeoff in the air
    s.run(0.5)
    s.command(CommandKind.START)  # the leader re-sends its level every 0.5 s
    assert s.run(5.0, lambda sw: sw.phases()[4] is Phase.FORMATION), s.phases()
    assert s.vehicles[4].in_air
    s.run(10.0)
    assert s.error() < 0.2
