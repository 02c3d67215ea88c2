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
        # state() runs once per simulated step: the vectors that depend on the parameters only are
        # built here, by the same operations (and in the same order) state() used to apply per call.
        h = np.deg2rad(self.heading_deg)
        fwd = np.array([np.cos(h), np.sin(h), 0.0])
        right = np.array([-np.sin(h), np.cos(h), 0.0])
        # A zero radius keeps raising in state(), as before, rather than here.
        w = self.speed_mps / self.radius_m if self.kind == "circle" and self.radius_m != 0 else None
        for name, value in (("_fwd", fwd), ("_start", np.array([0.0, 0.0, -self.altitude_m])),
                            ("_fwd_v", fwd * self.speed_mps), ("_fwd_r", fwd * self.radius_m),
                            ("_right_r", right * self.radius_m), ("_right_v", right * self.speed_mps),
                            ("_w", w)):
            object.__setattr__(self, name, value)

    def state(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(p0, q0) at time t (seconds since the trajectory started; t < 0 holds the start)."""
        t = max(0.0, float(t))
        start: FloatArray = self._start  # type: ignore[attr-defined]
        if self.kind == "hover":
            return start.copy(), np.zeros(3)
        if self.kind == "line":
            # fwd * speed * t is (fwd * speed) * t: the product is left-associative.
            return start + self._fwd_v * t, self._fwd_v.copy()  # type: ignore[attr-defined]
        w = self.speed_mps / self.radius_m if self._w is None else self._w  # type: ignore[attr-defined]
        wt = w * t
        sin, cos = np.sin(wt), np.cos(wt)
        p = start + self._fwd_r * sin + self._right_r * (1.0 - cos)  # type: ignore[attr-defined]
        q = self._fwd_v * cos + self._right_v * sin  # type: ignore[attr-defined]
        return p, q
