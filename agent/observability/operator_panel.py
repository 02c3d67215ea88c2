"""The operator's panels of the live dashboard: a status table per drone and a 2-D map.

    drone | phase | PX4 mode | armed | battery | GPS | EKF | links | failsafe (cause) | clock | agent
    map: every drone's position on lat/lon (Rerun's map view), from the swarm frame about the swarm origin

Fed from the state messages (phase, position) and the diag messages (agent/io/messages.py DIAG 2: PX4's
mode, armed, battery, GPS, EKF, link ages, failsafe level and cause, clock offset, version); drawn at most
`rate_hz` so a 9-drone swarm's 450 messages a second cost one table and one point batch per draw.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from agent.io.messages import DiagMsg, StateMsg
from agent.runtime.types import Phase

LEVELS = {0: "none", 1: "degraded", 2: "hold", 3: "land"}
COLUMNS = ("drone", "phase", "PX4 mode", "armed", "battery", "GPS", "EKF", "links (ms)", "failsafe", "clock",
           "agent")
STALE_S = 2.0
"""A drone unheard for this long is marked stale in the table."""


def _num(x: float, fmt: str) -> str:
    return "?" if not math.isfinite(x) else format(x, fmt)


def status_row(i: int, state: StateMsg | None, diag: DiagMsg | None, age_s: float) -> list[str]:
    phase = Phase(state.flight_state).name if state is not None else "?"
    if age_s > STALE_S:
        phase = f"STALE {age_s:.0f} s"
    if diag is None:
        return [str(i), phase] + ["?"] * (len(COLUMNS) - 2)
    links = " ".join(f"{j}:{a:.0f}" for j, a in diag.link_age_ms) or "-"
    fs = LEVELS.get(diag.failsafe_level, str(diag.failsafe_level))
    if diag.failsafe_level:
        fs += f" ({diag.failsafe_cause})"
    if diag.warnings:
        fs += f"; warning: {diag.warnings}"
    return [str(i), phase, diag.px4_mode or "?", "yes" if diag.armed else "no",
            f"{_num(diag.battery_v, '.1f')} V {_num(diag.battery_pct, '.0f')} %",
            f"fix {diag.gps_fix}, {diag.satellites} sats", "ok" if diag.ekf_ok else "NOT OK", links, fs,
            f"{_num(diag.clock_offset_ms, '+.0f')} ms", diag.version or "?"]


def status_markdown(rows: Sequence[Sequence[str]]) -> str:
    head = "| " + " | ".join(COLUMNS) + " |\n|" + "---|" * len(COLUMNS) + "\n"
    return head + "".join("| " + " | ".join(c.replace("|", "/") for c in r) + " |\n" for r in rows)


class OperatorPanel:
    def __init__(self, rec: Any, origin: tuple[float, float, float], rate_hz: float = 2.0) -> None:
        self.rec = rec
        self.origin = origin
        self.period_s = 1.0 / rate_hz
        self.states: dict[int, tuple[float, StateMsg]] = {}
        self.diags: dict[int, DiagMsg] = {}
        self._last_draw = -math.inf

    def on_state(self, msg: StateMsg, wall: float) -> None:
        self.states[msg.drone_id] = (wall, msg)

    def on_diag(self, d: DiagMsg) -> None:
        self.diags[d.drone_id] = d

    def rows(self, now_wall: float) -> list[list[str]]:
        ids = sorted(set(self.states) | set(self.diags))
        out = []
        for i in ids:
            heard, st = self.states.get(i, (now_wall, None))
            out.append(status_row(i, st, self.diags.get(i), now_wall - heard))
        return out

    def draw(self, now_wall: float) -> bool:
        """Log the table and the map at most every period; True if it drew."""
        if now_wall - self._last_draw < self.period_s or not (self.states or self.diags):
            return False
        import pymap3d
        import rerun as rr

        self._last_draw = now_wall
        self.rec.set_time("wall", timestamp=now_wall)
        self.rec.log("status", rr.TextDocument(status_markdown(self.rows(now_wall)), media_type="text/markdown"))
        if self.states:
            ned = np.array([m.position for _, m in self.states.values()], float)
            lat, lon, _ = pymap3d.ned2geodetic(ned[:, 0], ned[:, 1], ned[:, 2], *self.origin)
            points = rr.GeoPoints(lat_lon=np.column_stack([lat, lon]), radii=rr.Radius.ui_points(8.0))
            self.rec.log("map/drones", points)
        return True
