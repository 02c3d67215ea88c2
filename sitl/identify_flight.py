"""`ddsmc identify URL`: fly the identification schedule on one vehicle and fit its velocity loop.

The edge around sitl/identify.py (which is pure): it connects through the agent's own MAVSDK
adapter (agent/io/mavsdk_link.py), so the measured dead time includes exactly what the agent
sees: MAVLink both ways, MAVSDK's threads, the vehicle's controllers and estimator. Then:
arm, take off to `altitude_m`, offboard, fly `sitl.identify.excitation` at `rate_hz` while
recording every setpoint sent and every velocity sample received (monotonic clock), stop offboard
(the vehicle holds), land, and fit.

Fly it only where a 1 m/s excursion of ~3 m north/south and ~1 m east/west is safe.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.io.mavsdk_link import MavsdkLink
from sitl.geo import DEFAULT_SWARM_ORIGIN
from sitl.identify import EXCITATION_S, PlantFit, excitation, fit_plant

log = logging.getLogger("ddsmc.identify")


@dataclass
class IdentificationRecord:
    url: str
    t_sp: list[float] = field(default_factory=list)
    sp: list[tuple[float, float]] = field(default_factory=list)
    t_v: list[float] = field(default_factory=list)
    v: list[tuple[float, float]] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t_v, v = np.array(self.t_v), np.array(self.v)
        ok = np.all(np.isfinite(v), axis=1)
        return np.array(self.t_sp), np.array(self.sp), t_v[ok], v[ok]


async def _wait(pred: Any, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            raise TimeoutError(f"{what} not within {timeout_s:.0f} s")
        await asyncio.sleep(0.05)


async def fly_identification(url: str, altitude_m: float = 5.0, rate_hz: float = 50.0,
                             connect_timeout_s: float = 30.0) -> IdentificationRecord:
    rec = IdentificationRecord(url)
    link = MavsdkLink(url, DEFAULT_SWARM_ORIGIN)
    status: dict[str, bool] = {}
    pos: list[np.ndarray] = []
    recording = [False]

    def on_velocity(v: np.ndarray, t: float) -> None:
        if recording[0]:
            rec.t_v.append(t)
            rec.v.append((float(v[0]), float(v[1])))

    def on_position(p: np.ndarray, _t: float) -> None:
        pos[:] = [p]

    try:
        await link.connect(connect_timeout_s)
        await link.start_telemetry(rate_hz, on_position, on_velocity, lambda k, val: status.__setitem__(k, val))
        drain = asyncio.create_task(_drain(link))
        try:
            await _wait(lambda: status.get("healthy", False) and bool(pos), 60.0, "vehicle healthy")
            await link.arm()
            await link.takeoff(altitude_m)
            await _wait(lambda: status.get("in_air", False), 30.0, "airborne")
            await asyncio.sleep(max(0.0, altitude_m / 1.0))  # PX4 climbs at ~1 m/s (MPC_TKO_SPEED)
            await _settle(link, pos, 15.0)
            await link.start_offboard()
            dt = 1.0 / rate_hz
            t0 = time.monotonic()
            recording[0] = True
            k = 0
            while True:
                now = time.monotonic()
                t = now - t0
                if t > EXCITATION_S + 2.0:
                    break
                n, e = excitation(t)
                link.set_velocity_now(np.array([n, e, 0.0]))
                rec.t_sp.append(now - t0)
                rec.sp.append((n, e))
                k += 1
                await asyncio.sleep(max(0.0, t0 + k * dt - time.monotonic()))
            recording[0] = False
            rec.t_v = [t - t0 for t in rec.t_v]
            await link.hold()
            await link.land()
            await _wait(lambda: not status.get("in_air", True), 60.0, "landed")
        finally:
            drain.cancel()
    finally:
        await link.close()
    return rec


async def _drain(link: MavsdkLink) -> None:
    # The adapter hands telemetry over when drained (the agent does it each tick); drain at 200 Hz
    # so the recorded receive times are within 5 ms of the callbacks' own stamps.
    while True:
        link.drain_telemetry()
        await asyncio.sleep(0.005)


async def _settle(link: MavsdkLink, pos: list[np.ndarray], timeout_s: float) -> None:
    """Wait until the hover is still (position moves < 5 cm over 1 s)."""
    end = time.monotonic() + timeout_s
    last = pos[0].copy()
    while time.monotonic() < end:
        await asyncio.sleep(1.0)
        if np.linalg.norm(pos[0] - last) < 0.05:
            return
        last = pos[0].copy()


def identify(url: str, out: Path, altitude_m: float = 5.0) -> tuple[PlantFit, IdentificationRecord]:
    rec = asyncio.run(fly_identification(url, altitude_m))
    t_sp, sp, t_v, v = rec.arrays()
    fit = fit_plant(t_sp, sp, t_v, v)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"url": url, "fit": fit.as_dict(), "rms_mps": fit.rms_mps,
                               "rms_nominal_mps": fit.rms_nominal_mps, "evaluated": fit.evaluated,
                               "t_sp": rec.t_sp, "sp": rec.sp, "t_v": rec.t_v, "v": rec.v}, indent=0))
    return fit, rec
