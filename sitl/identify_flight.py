"""`ddsmc identify URL`: fly the identification schedule on one vehicle and fit its plant.

The edge around sitl/identify.py (which is pure): it connects through the agent's own MAVSDK
adapter (agent/io/mavsdk_link.py), so the measured dead time includes exactly what the agent
sees: MAVLink both ways, MAVSDK's threads, the vehicle's controllers and estimator. Then:
arm, take off to `altitude_m`, offboard, fly `sitl.identify.excitation` at `rate_hz` while
recording every setpoint sent and every velocity sample received (monotonic clock), stop offboard
(the vehicle holds), land, and fit the plant to the estimate PX4 controls on.

On PX4 SITL (SIH) `truth_port` also records SIH's ground truth (sitl/px4.py `GroundTruth`): the fit
of the estimate-error model (sitl/estimate.py) comes from truth against estimate.

Fly it only where 10 m in every horizontal direction and 3 m of height are free (peak 3 m/s).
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
from sitl.estimate import EstimateParams, fit_estimate
from sitl.geo import DEFAULT_SWARM_ORIGIN, SwarmFrame
from sitl.identify import EXCITATION_S, PlantFit, excitation, fit_plant

log = logging.getLogger("ddsmc.identify")


@dataclass
class IdentificationRecord:
    url: str
    t_sp: list[float] = field(default_factory=list)
    sp: list[tuple[float, float, float]] = field(default_factory=list)
    t_v: list[float] = field(default_factory=list)
    v: list[tuple[float, float, float]] = field(default_factory=list)
    t_p: list[float] = field(default_factory=list)
    p: list[tuple[float, float, float]] = field(default_factory=list)
    truth: list[tuple[float, tuple[float, float, float], tuple[float, float, float]]] = field(default_factory=list)
    """(time, swarm-frame position, velocity) of the vehicle's ground truth, where it streams one."""

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t_v, v = np.array(self.t_v), np.array(self.v).reshape(-1, 3)
        ok = np.all(np.isfinite(v), axis=1)
        return np.array(self.t_sp), np.array(self.sp).reshape(-1, 3), t_v[ok], v[ok]

    def estimate_fit(self, dt: float = 0.02) -> EstimateParams | None:
        """The estimate-error model from truth against the recorded estimate (None without truth)."""
        if len(self.truth) < 100 or len(self.t_p) < 100:
            return None
        t_tr = np.array([s[0] for s in self.truth])
        grid = np.arange(max(t_tr[0], self.t_p[0], self.t_v[0]), min(t_tr[-1], self.t_p[-1], self.t_v[-1]), dt)

        def on_grid(t: list[float] | np.ndarray, x: np.ndarray) -> np.ndarray:
            return np.stack([np.interp(grid, t, x[:, c]) for c in range(3)], axis=1)

        p_true = on_grid(t_tr, np.array([s[1] for s in self.truth]))
        v_true = on_grid(t_tr, np.array([s[2] for s in self.truth]))
        p_est, v_est = on_grid(self.t_p, np.array(self.p)), on_grid(self.t_v, np.array(self.v))
        return fit_estimate(dt, p_true, v_true, p_est, v_est)


async def _wait(pred: Any, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            raise TimeoutError(f"{what} not within {timeout_s:.0f} s")
        await asyncio.sleep(0.05)


async def fly_identification(url: str, altitude_m: float = 8.0, rate_hz: float = 50.0,
                             connect_timeout_s: float = 30.0, truth_port: int | None = None) -> IdentificationRecord:
    rec = IdentificationRecord(url)
    link = MavsdkLink(url, DEFAULT_SWARM_ORIGIN)
    status: dict[str, bool] = {}
    pos: list[np.ndarray] = []
    recording = [False]
    truth = None
    if truth_port is not None:
        from sitl.px4 import GroundTruth

        truth = GroundTruth(truth_port - 19410, SwarmFrame(DEFAULT_SWARM_ORIGIN))

    def on_velocity(v: np.ndarray, t: float) -> None:
        if recording[0]:
            rec.t_v.append(t)
            rec.v.append((float(v[0]), float(v[1]), float(v[2])))

    def on_position(p: np.ndarray, t: float) -> None:
        pos[:] = [p]
        if recording[0]:
            rec.t_p.append(t)
            rec.p.append((float(p[0]), float(p[1]), float(p[2])))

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
            await _settle(pos, 15.0)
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
                n, e, d = excitation(t)
                link.set_velocity_now(np.array([n, e, d]))
                rec.t_sp.append(now - t0)
                rec.sp.append((n, e, d))
                k += 1
                await asyncio.sleep(max(0.0, t0 + k * dt - time.monotonic()))
            recording[0] = False
            rec.t_v = [t - t0 for t in rec.t_v]
            rec.t_p = [t - t0 for t in rec.t_p]
            if truth is not None:
                rec.truth = [(s.t - t0, s.position, s.velocity) for s in truth.record.truth
                             if t0 <= s.t <= t0 + EXCITATION_S + 2.0]
            await link.hold()
            await link.land()
            await _wait(lambda: not status.get("in_air", True), 60.0, "landed")
        finally:
            drain.cancel()
    finally:
        await link.close()
        if truth is not None:
            truth.close()
    return rec


async def _drain(link: MavsdkLink) -> None:
    # The adapter hands telemetry over when drained (the agent does it each tick); drain at 200 Hz
    # so the recorded receive times are within 5 ms of the callbacks' own stamps.
    while True:
        link.drain_telemetry()
        await asyncio.sleep(0.005)


async def _settle(pos: list[np.ndarray], timeout_s: float) -> None:
    """Wait until the hover is still (position moves < 5 cm over 1 s)."""
    end = time.monotonic() + timeout_s
    last = pos[0].copy()
    while time.monotonic() < end:
        await asyncio.sleep(1.0)
        if np.linalg.norm(pos[0] - last) < 0.05:
            return
        last = pos[0].copy()


def identify(url: str, out: Path, altitude_m: float = 8.0,
             truth_port: int | None = None) -> tuple[PlantFit, EstimateParams | None, IdentificationRecord]:
    rec = asyncio.run(fly_identification(url, altitude_m, truth_port=truth_port))
    t_sp, sp, t_v, v = rec.arrays()
    fit = fit_plant(t_sp, sp, t_v, v)
    est = rec.estimate_fit()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"url": url, "fit": fit.as_dict(), "rms_mps": fit.rms_mps,
                               "rms_vertical_mps": fit.rms_vertical_mps, "rms_start_mps": fit.rms_start_mps,
                               "evaluated": fit.evaluated, "estimate": None if est is None else est.__dict__,
                               "t_sp": rec.t_sp, "sp": rec.sp, "t_v": rec.t_v, "v": rec.v, "t_p": rec.t_p, "p": rec.p,
                               "truth": rec.truth}, indent=0, default=list))
    return fit, est, rec
