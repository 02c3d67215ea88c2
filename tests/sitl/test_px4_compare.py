"""The same MAVSDK scenario against the SITL stub and against real PX4 SITL (SIH), compared.

Runs only where the real PX4 SITL exists beside the repository checkout (shared/px4-sitl);
skipped elsewhere. Both vehicles fly at once (one PX4 instance, one stub vehicle), so the suite
costs one scenario (~110 s: two takeoffs, two offboard losses, two landings). Every known,
accepted difference is listed in KNOWN_DIFFERENCES and in docs/sitl.md; the tests assert those
differences are still exactly what is documented, so a PX4 or stub change that adds or removes
one fails here instead of silently drifting. `out/sitl-px4-compare.json` keeps both records,
`out/sitl-px4-compare.txt` the timings side by side.
"""

from __future__ import annotations

import asyncio
import itertools
import json
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port_block
from px4_runner import Px4Instance, SihTruth, px4_available
from px4_scenario import Record, figures, fly, truth_step, truth_timings

from sitl.estimate import PRESETS as ESTIMATE_PRESETS
from sitl.launcher import Launcher, line_specs
from sitl.modes import FlightMode
from sitl.plant import PlantParams, PointMassPlant
from sitl.truth import TruthFrame

REPO = Path(__file__).resolve().parents[2]

pytestmark = [
    pytest.mark.px4,
    pytest.mark.sitl,
    pytest.mark.skipif(not px4_available(), reason="no ../shared/px4-sitl here"),
]

KNOWN_DIFFERENCES = {
    # ack key: (stub result, PX4 result). PX4 accepts POSCTL without RC and deals with it in its
    # failsafe state machine; the stub has no manual modes and refuses them up front.
    "set_mode_posctl": (1, 0),
}
KNOWN_MODE_DIFFERENCES: dict[str, tuple[str, str]] = {}
"""None left: after a disarm both show the user's last mode that allows arming (Offboard here)."""


@pytest.fixture(scope="module")
def records(px4: Px4Instance) -> Iterator[dict[str, Record]]:
    base = free_port_block(1)
    launcher = Launcher(line_specs(1), base_port=base).start()
    stub_truth: list[tuple[float, float, float]] = []  # vehicle 1's home is the swarm origin
    stub_north: list[tuple[float, float]] = []

    def observe(f: TruthFrame) -> None:
        if f.t is not None:
            stub_truth.append((f.t, -float(f.position[0, 2]), float(f.velocity[0, 2])))
            stub_north.append((f.t, float(f.velocity[0, 0])))

    launcher.add_observer(observe)
    sih = SihTruth(px4)
    try:
        async def both() -> list[Record]:
            return await asyncio.gather(fly(launcher.urls[0], base), fly(px4.url, px4.port))

        stub, real = asyncio.run(asyncio.wait_for(both(), 260))
    finally:
        launcher.stop()
        sih.close()
    stub.truth, real.truth = truth_timings(stub, stub_truth), truth_timings(real, sih.samples)
    stub.truth["step_4s"], real.truth["step_4s"] = truth_step(stub, stub_north), truth_step(real, sih.north)
    out = REPO / "out"
    out.mkdir(exist_ok=True)
    # The true north velocities beside the records: the step's estimate bias, sample by sample.
    north = {"stub": [[t - stub.at["step"], v] for t, v in stub_north if 0.0 <= t - stub.at["step"] <= 8.0],
             "px4": [[t - real.at["step"], v] for t, v in sih.north if 0.0 <= t - real.at["step"] <= 8.0]}
    (out / "sitl-px4-compare.json").write_text(json.dumps({"stub": asdict(stub), "px4": asdict(real),
                                                           "true_north_after_step": north},
                                                          indent=1, default=str))
    (out / "sitl-px4-compare.txt").write_text(figures(stub, real) + "\n")
    yield {"stub": stub, "px4": real}


def _mode_name(custom_mode_hex: str) -> str:
    c = int(custom_mode_hex, 16)
    m = FlightMode.from_main_sub((c >> 16) & 0xFF, (c >> 24) & 0xFF)
    return m.name if m else custom_mode_hex


@pytest.mark.timeout(320)
def test_discovery_and_health(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    assert not s.errors and not p.errors
    for r in (s, p):
        assert r.t["connect"] < 3.0 and r.t["healthy"] < 6.0, r.t
    assert s.raw["heartbeat"] == p.raw["heartbeat"]  # type, autopilot, base/custom mode, status
    assert s.raw["sys_status"] == p.raw["sys_status"]
    assert s.raw["landed_state"] == p.raw["landed_state"] == 1
    assert s.raw["MIS_TAKEOFF_ALT"] == pytest.approx(p.raw["MIS_TAKEOFF_ALT"])
    assert s.raw["COM_OBL_RC_ACT_default"] == p.raw["COM_OBL_RC_ACT_default"] == 0
    assert s.raw["COM_OBL_RC_ACT"] == p.raw["COM_OBL_RC_ACT"] == 5  # INT32 param set, bytewise


@pytest.mark.timeout(320)
def test_modes_reported(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    differing = {k: (s.modes.get(k), p.modes[k]) for k in p.modes if s.modes.get(k) != p.modes[k]}
    assert differing == KNOWN_MODE_DIFFERENCES, (s.modes, p.modes)
    assert s.landed == p.landed


@pytest.mark.timeout(320)
def test_ack_results(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    differing = {k: (s.acks[k], p.acks[k]) for k in p.acks if s.acks.get(k) != p.acks[k]}
    assert differing == KNOWN_DIFFERENCES


def _switches(r: Record, key: str) -> list[tuple[float, str]]:
    return [(t, _mode_name(c)) for t, c in r.loss[key]["modes"]]


@pytest.mark.timeout(320)
@pytest.mark.parametrize(("key", "action"), [("loss", "HOLD"), ("default", "RTL")])
def test_offboard_loss_behaviour(records: dict[str, Record], key: str, action: str) -> None:
    """COM_OBL_RC_ACT 5 (Hold), then PX4's default 0 (no RC: Return); modes polled at ~10 Hz."""
    when = {}
    for name, r in records.items():
        modes = _switches(r, key)
        # Straight from Offboard to the action: PX4 puts no Hold (COM_FAIL_ACT_T) in front of it.
        assert [m for _, m in modes] == ["OFFBOARD", action], (name, modes)
        when[name] = modes[1][0]
        # COM_OF_LOSS_T = 1 s after the agent died (the stub's loop, on 2 busy cores, was once 0.4 s late).
        assert 0.8 <= when[name] <= 1.8, (name, modes)
        assert any("ailsafe" in t for t in r.loss[key]["texts"]), r.loss[key]["texts"]
    assert abs(when["stub"] - when["px4"]) < 0.6, when
    if action == "HOLD":
        # Stopped, not drifting on at 0.5 m/s ~5 s later. PX4's reported velocity wanders by tenths
        # of a m/s against its truth (0.2-0.54 m/s seen here), the stub's is the plant's.
        assert records["stub"].loss["speed_after"] < 0.05 and records["px4"].loss["speed_after"] < 0.8
    else:  # near home (inside RTL_MIN_DIST) Return lands at once ("RTL: land at destination", not always received)
        for r in records.values():
            assert r.landed["after_default_loss"] == "LANDING" and r.modes["after_default_loss"] == "RETURN_TO_LAUNCH"
            assert any("RTL: start return" in t for t in r.loss[key]["texts"]), r.loss[key]["texts"]


@pytest.mark.timeout(320)
def test_rearm_after_a_failsafe_landing_needs_a_mode_change(records: dict[str, Record]) -> None:
    for r in records.values():
        assert r.modes["after_disarm"] == "OFFBOARD" and not r.raw["armable_after_disarm"]
        assert r.modes["armable_again_in"] == "HOLD"
        assert r.modes["after_default_disarm"] == "OFFBOARD"


@pytest.mark.timeout(320)
def test_telemetry_rates(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    for msg in ("SYS_STATUS", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT", "ATTITUDE_QUATERNION", "GPS_RAW_INT"):
        assert s.raw["rates"][msg] == pytest.approx(p.raw["rates"][msg], rel=0.3, abs=0.7), msg
    assert s.raw["local_rate_after_20hz"] == pytest.approx(p.raw["local_rate_after_20hz"], rel=0.15)
    for key, hz in (("position_velocity_ned_50", 50), ("position_10", 10)):
        for r in (s, p):
            assert r.rates[key] == pytest.approx(hz, rel=0.15), (key, r.rates)


@pytest.mark.timeout(320)
def test_velocity_response_shape(records: dict[str, Record]) -> None:
    """The stub is its default plant (sitl/plant.py); PX4 is that plant flying on its EKF2 estimate,
    whose velocity error (sitl/estimate.py) moves both what it reports and where it truly goes: the
    loop regulates the estimate, and drag acts on the truth. Five runs of a 1 m/s step, 4 s: truly
    2.43-3.34 m, the reported velocity's integral 2.48-3.15 m, the mean bias over the step (reported
    minus true) -0.17..+0.18 m/s. The plant flown with that run's mean bias predicts both within
    0.27 m (the bias is not constant: it follows the acceleration, docs/sitl.md "The estimate")."""
    s, p = records["stub"], records["px4"]

    def plant_step(bias: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """The default plant through the step with a constant north velocity error: (t, reported v) at
        200 Hz over the 4 s, the true displacement at 4 s, and the velocity 3 s after the stop."""
        plant = PointMassPlant([PlantParams()], 1 / 200)
        error = np.array([[bias, 0.0, 0.0]])
        ts, vs = [], []
        for k in range(800):
            plant.step(np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 3)), velocity_error=error)
            ts.append((k + 1) / 200)
            vs.append(plant.velocity[0, 0] + bias)
        x4 = float(plant.position[0, 0])
        for _ in range(600):
            plant.step(np.zeros((1, 3)), np.zeros((1, 3)), velocity_error=error)
        return np.array(ts), np.array(vs), x4, float(plant.velocity[0, 0])

    def at(r: Record, t: float) -> tuple[float, float]:
        row = min(r.step, key=lambda x: abs(x[0] - t))
        return row[1], row[2]

    _, _, expected_4s, expected_creep = plant_step(0.0)
    assert at(s, 4.0)[0] == pytest.approx(expected_4s, abs=0.12)  # the stub is the plant
    assert s.step[-1][2] == pytest.approx(expected_creep, abs=0.05)

    a = np.array(p.step)
    tp, vp = a[:, 0], a[:, 2]
    inside = tp <= 4.0
    flown_on_estimate = float(np.trapezoid(vp[inside], tp[inside]))
    truth_4s = p.truth["step_4s"]
    bias = (flown_on_estimate - truth_4s) / 4.0
    t_m, v_m, truth_m, _ = plant_step(bias)
    grid = np.linspace(0.3, 4.0, 75)
    rms = float(np.sqrt(np.mean((np.interp(grid, tp, vp) - np.interp(grid, t_m, v_m)) ** 2)))
    why = {"bias_mps": bias, "rms_mps": rms, "px4_integral_of_reported_v": flown_on_estimate,
           "model_integral": float(np.trapezoid(v_m, t_m)), "px4_true_x": truth_4s, "model_true_x": truth_m,
           "px4_reported_x": at(p, 4.0)[0]}
    # The estimate: its bias within 3 sigma of the px4-sih preset's; the reported position on the
    # truth (GNSS-anchored: within 0.29 m in five runs).
    assert abs(bias) <= 3 * ESTIMATE_PRESETS["px4-sih"].velocity_sigma_mps[0], why
    assert at(p, 4.0)[0] == pytest.approx(truth_4s, abs=0.5), why
    # The loop: the plant with that bias goes where PX4 went and reports what PX4 reported.
    assert truth_m == pytest.approx(truth_4s, abs=0.4), why
    assert float(np.trapezoid(v_m, t_m)) == pytest.approx(flown_on_estimate, abs=0.4), why
    assert rms <= 0.2, why  # 0.02-0.12 m/s in five runs
    for r in (s, p):
        xs = [x for t, x, _ in r.step if 0.5 <= t <= 4.0]
        assert all(b >= a - 0.02 for a, b in itertools.pairwise(xs))  # monotone while commanded
        assert max(v for _, _, v in r.step) < 1.1  # no overshoot above 10 %
        assert abs(r.step[-1][2]) < 0.3  # and it stops when told
        assert 0.7 <= at(r, 4.0)[1] <= 1.05  # most of the commanded speed by 4 s


@pytest.mark.timeout(320)
def test_takeoff_land_disarm_timing(records: dict[str, Record]) -> None:
    """On each vehicle's ground truth (SIH's HIL_STATE_QUATERNION; the stub's plant): liftoff, climb,
    descent, touchdown and the land detector. What MAVSDK reports is compared only as a whole: just
    after boot PX4's height estimate wanders by metres (it crossed 1 m on the ground 1.9-2.8 s after
    arming in three of five runs and read 4.5-8.4 m hovering at 5 m)."""
    s, p = records["stub"], records["px4"]
    st, pt = s.truth, p.truth
    for key, tol in (("liftoff", 0.7), ("climb_1m", 0.9), ("climb_4m", 1.2), ("liftoff2", 0.7), ("climb_4m2", 1.2)):
        assert st[key] == pytest.approx(pt[key], abs=tol), (key, st[key], pt[key])
    # Descending, PX4 flies MPC_LAND_SPEED (0.7 m/s) on EKF2's vertical velocity, which runs biased
    # then: on its truth it sank at 0.44-0.72 m/s below 5 m (9 landings), the stub at 0.7.
    assert 0.5 * pt["land_4m_to_2m"] <= st["land_4m_to_2m"] <= 1.1 * pt["land_4m_to_2m"], (st, pt)
    for key in ("touchdown", "return_touchdown"):  # LAND from 5 m: PX4 8.7-13.3 s, the stub 9.0
        assert pt[key] - 5.0 <= st[key] <= pt[key] + 1.5, (key, st[key], pt[key])
    # PX4's land detector waits for its height estimate: 1.7-4.0 s after touchdown, once 7.8 s. The
    # stub's is 2 s of sim time; MAVSDK sees it up to ~0.8 s later when the loop stalls (full suite).
    assert 1.8 <= st["landed_after_touchdown"] <= 3.0, st
    assert 1.4 <= pt["landed_after_touchdown"] <= 8.5, pt
    for r in (s, p):
        assert r.t["disarm_after_touchdown"] == pytest.approx(2.0, abs=0.8)  # COM_DISARM_LAND
    assert s.t["takeoff"] == pytest.approx(p.t["takeoff"], rel=0.25)  # arm -> reported 4.7 m (8.6-11.1 s)
    for key in ("land", "default_loss_to_ground"):  # what MAVSDK sees: "landed" up to 8 s later on PX4
        assert p.t[key] - 8.0 <= s.t[key] <= p.t[key] + 1.5, (key, s.t[key], p.t[key])
