"""The drone's own state as its autopilot reports it: the newest samples, their ages, and the velocity
a law should fly on (agent/runtime/velocity_consistency.py).

Pure: samples arrive with their monotonic receive times; nothing here reads a clock.
"""

from __future__ import annotations

import math

import numpy as np

from agent.runtime.velocity_consistency import VelocityConsistency


class OwnState:
    """Newest own position (swarm frame) and velocity samples, with the consistency filter applied."""

    def __init__(self, velocity_consistency_s: float) -> None:
        self.p = np.full(3, np.nan)
        self.q = np.full(3, np.nan)
        self.p_t: float | None = None
        self.q_t: float | None = None
        self.changed_t: float | None = None
        """Last receive time at which position or velocity differed from the sample before."""
        self.velocity = VelocityConsistency(velocity_consistency_s)

    def on_position(self, p: np.ndarray, t: float) -> None:
        p = np.asarray(p, float)
        if self.changed_t is None or not same3(p, self.p):
            self.changed_t = t
        if self.p_t is not None:
            self.velocity.update(p, self.q, t - self.p_t)
        self.p, self.p_t = p, t

    def on_velocity(self, q: np.ndarray, t: float) -> None:
        q = np.asarray(q, float)
        if self.changed_t is None or not same3(q, self.q):
            self.changed_t = t
        self.q, self.q_t = q, t

    @property
    def bias(self) -> np.ndarray:
        """(3,) what the filter removes from the autopilot's velocity (and the feed-forward adds)."""
        row: np.ndarray = self.velocity.bias[0]
        return row

    def state(self, now: float) -> tuple[np.ndarray, np.ndarray, float | None]:
        """(p, q, age): position carried forward to `now` by its age; age of the older stream; q the
        autopilot's velocity made consistent with its position."""
        age = self.age(now)
        q = self.q - self.bias
        if age is None or self.p_t is None:
            return self.p, q, None
        return self.p + q * max(0.0, now - self.p_t), q, age

    def age(self, now: float) -> float | None:
        """Age of the older of the position and velocity samples (None before both exist)."""
        return None if self.p_t is None or self.q_t is None else now - min(self.p_t, self.q_t)

    def altitude(self) -> float | None:
        z = float(self.p[2])
        return -z if math.isfinite(z) else None

    def climb_rate(self) -> float | None:
        vz = float(self.q[2])
        return -vz if math.isfinite(vz) else None


def same3(a: np.ndarray, b: np.ndarray) -> bool:
    """np.array_equal for two 3-vectors: equal element by element (NaN is never equal)."""
    if a.shape != (3,) or b.shape != (3,):
        return bool(np.array_equal(a, b))
    x, y, z = a.tolist()
    u, v, w = b.tolist()
    return bool(x == u and y == v and z == w)
