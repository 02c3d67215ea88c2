"""Virtual-leader trajectories p0(t), q0(t) in the swarm NED frame (pure functions of time).

Every trajectory starts at (0, 0, -altitude) and, when it moves, heads along heading_deg at t = 0.
The circle turns to the right (clockwise seen from above, as NED's +z is down).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LeaderTrajectory:
    kind: str = "hover"
    altitude_m: float = 10.0
    speed_mps: float = 0.0
    radius_m: float = 20.0
    heading_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("hover", "line", "circle"):
            raise ValueError(f"unknown trajectory type {self.kind!r}")

    def state(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(p0, q0) at time t (seconds since the trajectory started; t < 0 holds the start)."""
        t = max(0.0, float(t))
        h = np.deg2rad(self.heading_deg)
        fwd = np.array([np.cos(h), np.sin(h), 0.0])
        right = np.array([-np.sin(h), np.cos(h), 0.0])
        start = np.array([0.0, 0.0, -self.altitude_m])
        if self.kind == "hover":
            return start, np.zeros(3)
        if self.kind == "line":
            return start + fwd * self.speed_mps * t, fwd * self.speed_mps
        w = self.speed_mps / self.radius_m
        r = self.radius_m
        p = start + fwd * r * np.sin(w * t) + right * r * (1.0 - np.cos(w * t))
        q = fwd * self.speed_mps * np.cos(w * t) + right * self.speed_mps * np.sin(w * t)
        return p, q
