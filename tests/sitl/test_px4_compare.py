"""The same MAVSDK scenario against the SITL stub and against real PX4 SITL (SIH), compared.

Runs only where the real PX4 SITL exists beside the repository checkout (shared/px4-sitl);
skipped elsewhere. Both vehicles fly at once (one PX4 instance, one stub vehicle), so the suite
costs one flight (~60 s). Every known, accepted difference is listed in KNOWN_DIFFERENCES and in
docs/sitl.md; the tests assert those differences are still exactly what is documented, so a PX4
or stub change that adds or removes one fails here instead of silently drifting.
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
from px4_runner import px4_available, px4_instances
from px4_scenario import Record, fly

from sitl.launcher import Launcher, line_specs
from sitl.modes import FlightMode
from sitl.plant import PlantParams, PointMassPlant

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
KNOWN_MODE_DIFFERENCES = {
    # After the auto-disarm that ends a landing, PX4 reports the mode the user last asked for
    # before the failsafe (here OFFBOARD, from before the offboard loss); the stub stays in LAND.
    "after_disarm": ("LAND", "OFFBOARD"),
}


@pytest.fixture(scope="module")
def px4(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, int]]:
    """One real PX4 SITL+SIH instance at PX4's default home; yields (MAVSDK url, udp port)."""
    try:
        with px4_instances(tmp_path_factory.mktemp("px4"), [None]) as (inst,):
            yield inst.url, inst.port
    except LookupError as e:
        pytest.skip(str(e))


@pytest.fixture(scope="module")
def records(px4: tuple[str, int]) -> Iterator[dict[str, Record]]:
    base = free_port_block(1)
    launcher = Launcher(line_specs(1), base_port=base).start()
    try:
        async def both() -> list[Record]:
            return await asyncio.gather(fly(launcher.urls[0], base), fly(*px4))

        stub, real = asyncio.run(asyncio.wait_for(both(), 140))
    finally:
        launcher.stop()
    out = REPO / "out"
    out.mkdir(exist_ok=True)
    (out / "sitl-px4-compare.json").write_text(json.dumps({"stub": asdict(stub), "px4": asdict(real)},
                                                          indent=1, default=str))
    yield {"stub": stub, "px4": real}


def _mode_name(custom_mode_hex: str) -> str:
    c = int(custom_mode_hex, 16)
    m = FlightMode.from_main_sub((c >> 16) & 0xFF, (c >> 24) & 0xFF)
    return m.name if m else custom_mode_hex


@pytest.mark.timeout(200)
def test_discovery_and_health(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    assert not s.errors and not p.errors
    for r in (s, p):
        assert r.t["connect"] < 3.0 and r.t["healthy"] < 6.0, r.t
    assert s.raw["heartbeat"] == p.raw["heartbeat"]  # type, autopilot, base/custom mode, status
    assert s.raw["sys_status"] == p.raw["sys_status"]
    assert s.raw["landed_state"] == p.raw["landed_state"] == 1
    assert s.raw["MIS_TAKEOFF_ALT"] == pytest.approx(p.raw["MIS_TAKEOFF_ALT"])
    assert s.raw["COM_OBL_RC_ACT"] == p.raw["COM_OBL_RC_ACT"] == 5  # INT32 param set, bytewise


@pytest.mark.timeout(200)
def test_modes_reported(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    differing = {k: (s.modes.get(k), p.modes[k]) for k in p.modes if s.modes.get(k) != p.modes[k]}
    assert differing == KNOWN_MODE_DIFFERENCES, (s.modes, p.modes)
    assert s.landed == p.landed


@pytest.mark.timeout(200)
def test_ack_results(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    differing = {k: (s.acks[k], p.acks[k]) for k in p.acks if s.acks.get(k) != p.acks[k]}
    assert differing == KNOWN_DIFFERENCES


@pytest.mark.timeout(200)
def test_offboard_loss_behaviour(records: dict[str, Record]) -> None:
    for r in records.values():
        modes = [(t, _mode_name(c)) for t, c in r.loss["modes"]]
        hold = [t for t, m in modes if m == "HOLD"]
        assert modes[0][1] == "OFFBOARD" and hold, modes
        assert 0.8 <= hold[0] <= 2.6, modes  # COM_OF_LOSS_T = 1 s (+ PX4's detection delay)
        assert any("ailsafe" in t for t in r.loss["texts"]), r.loss["texts"]
        assert r.loss["speed_after"] < 0.45  # braking or stopped, not drifting on at 0.5 m/s (PX4 brakes gently)


@pytest.mark.timeout(200)
def test_telemetry_rates(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    for msg in ("SYS_STATUS", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT", "ATTITUDE_QUATERNION", "GPS_RAW_INT"):
        assert s.raw["rates"][msg] == pytest.approx(p.raw["rates"][msg], rel=0.3, abs=0.7), msg
    assert s.raw["local_rate_after_20hz"] == pytest.approx(p.raw["local_rate_after_20hz"], rel=0.15)
    for key, hz in (("position_velocity_ned_50", 50), ("position_10", 10)):
        for r in (s, p):
            assert r.rates[key] == pytest.approx(hz, rel=0.15), (key, r.rates)


@pytest.mark.timeout(200)
def test_velocity_response_shape(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    plant = PointMassPlant([PlantParams()], 1 / 200)
    for _ in range(800):
        plant.step(np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 3)))
    expected_4s = plant.position[0, 0]

    def at(r: Record, t: float) -> tuple[float, float]:
        row = min(r.step, key=lambda x: abs(x[0] - t))
        return row[1], row[2]

    x4_stub, x4_px4 = at(s, 4.0)[0], at(p, 4.0)[0]
    assert x4_stub == pytest.approx(expected_4s, abs=0.12)  # the stub is the plant
    # PX4 is acceleration/jerk-limited and converges slowly: always well behind the stub's plant,
    # by an amount that varies run to run (2.2-3.2 m after 4 s seen; the stub: 3.7 m).
    assert 1.8 <= x4_px4 <= x4_stub - 0.1  # 3.23 m seen once under full CPU load
    # 3 s after the zero setpoint the stub has stopped; PX4 SIH still creeps (0.02-0.17 m/s seen).
    for r, creep in ((s, 0.05), (p, 0.3)):
        xs = [x for t, x, _ in r.step if 0.5 <= t <= 4.0]
        assert all(b >= a - 0.02 for a, b in itertools.pairwise(xs))  # monotone while commanded
        assert max(v for _, _, v in r.step) < 1.1  # no overshoot above 10 %
        assert abs(r.step[-1][2]) < creep  # and it stops when told
        assert 0.7 <= at(r, 4.0)[1] <= 1.05  # most of the commanded speed by 4 s


@pytest.mark.timeout(200)
def test_takeoff_land_disarm_timing(records: dict[str, Record]) -> None:
    s, p = records["stub"], records["px4"]
    for r in (s, p):
        assert r.t["disarm_after_touchdown"] == pytest.approx(2.0, abs=0.8)  # COM_DISARM_LAND
    # Same order of magnitude; the exact numbers (docs/sitl.md) differ: PX4 ramps its takeoff and
    # its land detector takes longer to confirm touchdown.
    assert 0.3 < s.t["takeoff"] / p.t["takeoff"] < 1.5
    assert 0.3 < s.t["land"] / p.t["land"] < 1.5
