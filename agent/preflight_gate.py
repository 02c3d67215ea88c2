"""`ddsmc preflight`'s findings inside the agent: judged once before it may arm (`mavlink.preflight`).

The parameters are read through the agent's own MAVSDK system (one link, one MAVSDK instance: a second
instance on the same udpin port would silently share its traffic), while the control loop already runs
in WAIT_HEALTHY; battery, GPS, EKF and the clock come from the agent's VehicleWatch. The verdict is
taken once the vehicle is healthy, its parameters are read and its battery, GPS and SYSTEM_TIME have
reported (or STREAMS_WAIT_S after the parameters): the same rows `ddsmc preflight` prints (agent/px4_preflight.py).
With `block`, a blocking row keeps the drone out of READY (agent/runtime/state_machine.py: ABORTED, exit 3);
with `warn` every row that is not ok is logged and the drone flies; `off` judges nothing.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from typing import Any, Literal

from agent.config import SwarmPlan
from agent.io.px4_probe import read_params
from agent.io.vehicle_watch import VehicleWatch
from agent.px4_preflight import Px4Snapshot, Row, evaluate
from agent.version import version

log = logging.getLogger("ddsmc.preflight")

Mode = Literal["block", "warn", "off"]
STREAMS = frozenset({"battery", "gps", "clock"})
"""The streams whose first sample the verdict waits for (a missing one is judged as such)."""
STREAMS_WAIT_S = 10.0
"""After the parameters, how long the verdict waits for STREAMS."""


def snapshot(params: dict[str, float | None], watch: VehicleWatch) -> Px4Snapshot:
    """What `ddsmc preflight` would have read, from the agent's own telemetry."""
    info, seen = watch.info(), watch.seen
    ekf = info.ekf_ok if "health" in seen else False
    off = watch.clock.offset_s
    return Px4Snapshot(
        params=params,
        battery_v=info.battery_v if "battery" in seen else None,
        battery_pct=info.battery_pct if "battery" in seen else None,
        gps_fix=info.gps_fix if "gps" in seen else None,
        satellites=info.satellites if "gps" in seen else None,
        health={k: ekf for k in ("is_local_position_ok", "is_global_position_ok", "is_home_position_ok")},
        clock_offset_s=off if math.isfinite(off) else None)


def blocking_text(rows: list[Row]) -> str:
    """The blocking rows in one line (the transition's reason): '' when there are none."""
    return "; ".join(f"{r.check} {r.value} (expected {r.expected})" for r in rows if r.blocking)


class PreflightGate:
    def __init__(self, plan: SwarmPlan, mode: Mode, watch: VehicleWatch) -> None:
        self.plan = plan
        self.mode = mode
        self.watch = watch
        self.verdict: str | None = "" if mode == "off" else None
        """None: not judged yet; '': may arm; otherwise the blocking findings."""
        self.rows: list[Row] = []
        self._params: dict[str, float | None] | None = None
        self._params_t: float | None = None
        self._task: asyncio.Task[None] | None = None

    @property
    def blocked(self) -> bool:
        return bool(self.verdict)

    def start(self, system: Any, clock: Callable[[], float]) -> None:
        """Read the parameters in the background (the control loop keeps ticking in WAIT_HEALTHY)."""
        if self.mode == "off":
            return

        async def read() -> None:
            self.params_read(await read_params(system), clock())

        self._task = asyncio.create_task(read(), name="preflight-params")

    def params_read(self, params: dict[str, float | None], now: float) -> None:
        self._params, self._params_t = params, now

    def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()

    def poll(self, now: float, healthy: bool) -> str | None:
        """The verdict for this tick (judged once, the first tick everything it needs is in)."""
        if self.verdict is not None or self._params is None or not healthy:
            return self.verdict
        waited = self._params_t is not None and now - self._params_t >= STREAMS_WAIT_S
        if not self.watch.seen >= STREAMS and not waited:
            return None
        self.rows = evaluate(snapshot(self._params, self.watch), self.plan, version())
        d = self.plan.drone_id
        for r in self.rows:
            if r.level != "ok":
                level = logging.ERROR if r.blocking and self.mode == "block" else logging.WARNING
                log.log(level, "drone %d: preflight %s: %s %s (expected %s)", d, r.level.upper(), r.check, r.value,
                        r.expected)
        text = blocking_text(self.rows)
        self.verdict = text if self.mode == "block" else ""
        if self.verdict:
            log.error("drone %d: preflight red: refusing to arm (%s)", d, text)
        else:
            log.info("drone %d: preflight %s", d, "green" if not text else f"not blocking ({self.mode}): {text}")
        return self.verdict
