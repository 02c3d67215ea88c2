"""The chaos runner's judging of the issue-17 rows, on hand-made records (no flight): a diag warning
that must come in exactly one run and go again, the ground tool's acting times, the target's movement."""

from __future__ import annotations

import numpy as np

from agent.commands.swarm import GroundSession
from agent.runtime.types import CommandKind, Phase
from sitl.chaos.runner import ChaosFlight, FaultPlan, Sample
from sitl.chaos.truth_checks import keepout_clear, target_moved
from sitl.modes import FlightMode


def _plan(**kw: object) -> FaultPlan:
    return FaultPlan("row", "expected", lambda fl: None, target=4, **kw)  # type: ignore[arg-type]


def _flight() -> ChaosFlight:
    return ChaosFlight([], drones=5, out="/tmp/unused-chaos-judging")


def test_a_diag_warning_must_come_in_one_run_and_go_again():
    fl = _flight()
    key = "flight log not written"
    w = f"{key}: OSError: [Errno 28] No space left on device"
    fl.diags = [(10.0 + 0.1 * k, 4, w if 3 <= k < 20 else "") for k in range(40)] + [(11.0, 3, w)]
    reasons: list[str] = []
    txt = fl._diag_warned(_plan(diag_warning=key), 10.0, 14.0, reasons)
    assert reasons == [] and "1 run(s) from +0.30 s to +1.90 s" in txt
    fl.diags += [(13.5, 4, w)]  # it comes back: a second report
    fl.diags.sort()
    reasons = []
    fl._diag_warned(_plan(diag_warning=key), 10.0, 14.0, reasons)
    assert reasons and "2 runs" in reasons[0]
    reasons = []
    fl._diag_warned(_plan(diag_warning=key), 10.0, 11.5, reasons)  # still on when the window ends
    assert reasons and "still on" in reasons[0]
    reasons = []
    fl._diag_warned(_plan(diag_warning=key), 20.0, 24.0, reasons)  # the diag stopped
    assert reasons == ["no diag from drone 4 in the window"]


def test_every_drone_must_act_on_the_ground_command_in_time():
    fl = _flight()
    g = GroundSession(CommandKind.LAND, epoch=7)
    g.sent_t = 100.0
    g.acted_t = {1: 100.3, 2: 100.4, 3: 101.9, 4: 100.2}
    fl.ground = [g]
    reasons: list[str] = []
    fl._ground_acted(2.0, [1, 2, 3, 4, 5], reasons)
    assert reasons == ["drones [5] never acted on the ground's command"]
    g.acted_t[5] = 102.5
    reasons = []
    txt = fl._ground_acted(2.0, [1, 2, 3, 4, 5], reasons)
    assert reasons and "2.50 s" in reasons[0] and "worst 2.50 s" in txt
    g.acted_t[5] = 101.0
    reasons = []
    fl._ground_acted(2.0, [1, 2, 3, 4, 5], reasons)
    assert reasons == []


def test_the_target_may_not_move_farther_than_its_bound_while_the_fault_lasts():
    def sample(t: float, north: float) -> Sample:
        p = np.zeros((5, 3))
        p[3, 0] = north
        return Sample(t, t, p, [FlightMode.HOLD] * 5, [None] * 5, [0.0] * 5, np.zeros(3), np.zeros((5, 3)),
                      {i: Phase.FAILSAFE_HOLD for i in range(1, 6)})

    win = [sample(0.1 * k, 0.05 * k) for k in range(40)]  # 5 cm per sample: 1.5 m at the clear (3 s)
    reasons: list[str] = []
    moved = target_moved(_plan(target_moved_max_m=1.0), win, 3.0, [1, 2, 3, 4, 5], reasons)
    assert moved is not None and abs(moved - 1.5) < 1e-9 and reasons
    reasons = []
    target_moved(_plan(target_moved_max_m=2.0), win, 3.0, [1, 2, 3, 4, 5], reasons)
    assert reasons == []


def test_recovery_is_timed_from_when_the_way_to_each_slot_leaves_the_parked_drones_keep_out():
    # Drone 2 parked at the origin; drone 4's slot sweeps past it 0.6 m off, east at 1 m/s, while drone 4
    # itself waits 2 m west of the origin (the guard holds it there) until t = 6 s, then sits on its slot.
    def sample(t: float) -> Sample:
        p = np.zeros((5, 3))
        d = np.zeros((5, 3))
        d[[0, 2, 4], 0] = 10.0  # the other slots (and drones) far away
        p[[0, 2, 4], 0] = 10.0
        d[3] = (0.6, -3.0 + t, 0.0)
        p[3] = (0.6, -2.0, 0.0) if t < 6.0 else d[3]
        return Sample(t, t, p, [FlightMode.OFFBOARD] * 5, [None] * 5, [0.0] * 5, np.zeros(3), d,
                      {i: Phase.FORMATION for i in range(1, 6)})

    after = [sample(0.1 * k) for k in range(80)]
    clear = keepout_clear(after, 0.0, 1, [0, 2, 3, 4])
    # The slot alone leaves the keep-out at t ~ 4.37 s; the way from the waiting drone to it passes
    # 0.6 m from the obstacle until the drone moves at 6 s.
    assert clear is not None and abs(clear - 5.9) < 0.11
    assert keepout_clear(after, 0.0, 1, [0, 2, 4]) is None  # nobody else's way comes near
