"""Ground truth of a flight: what the vehicles really did, for judging a flight (never for flying it).

A vehicle backend (the stub's Launcher, or external vehicles with a truth stream of their own)
hands every observer a `TruthFrame` each time its state advances. Frames are immutable snapshots:
an observer may keep them, and reads no backend internals.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sitl.metrics import formation_error

if TYPE_CHECKING:
    from agent.leader import LeaderCore
    from agent.scenario import Scenario

log = logging.getLogger("sitl.truth")

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class TruthFrame:
    """True states of every vehicle at one instant (rows in the order of `ids`)."""

    t: float | None
    """Monotonic instant the states are of (not when the frame was read); None when the backend
    is not paced in real time (Launcher.advance)."""
    sim_t: float
    """The backend's own clock for the same instant (the stub: physics steps x dt)."""
    ids: tuple[int, ...]
    position: FloatArray
    """(n, 3) swarm-frame NED."""
    velocity: FloatArray
    """(n, 3) NED."""
    modes: tuple[str, ...]
    """Each vehicle's autopilot flight mode (PX4 names: OFFBOARD, HOLD, LAND, ...)."""
    armed: tuple[bool, ...]
    setpoint_velocity: tuple[Vec3 | None, ...]
    """The offboard velocity setpoint each vehicle flies on (None: none, or not reported)."""
    setpoint_age_s: tuple[float, ...]
    """Backend seconds since each vehicle last received an offboard setpoint (inf: never or unknown)."""
    reported_position: FloatArray | None = None
    """(n, 3) swarm-frame NED: what each vehicle's estimator reports at that instant (what its agent
    flies on); None where the backend does not know it."""
    reported_age_s: FloatArray | None = None
    """(n,) seconds from each reported position's receipt to `t` (None: the backend reports the
    estimate of the same instant, or does not know it)."""

    def rows(self, ids: tuple[int, ...] | list[int]) -> list[int]:
        """Row index of each id in `ids` (KeyError for an id the backend does not fly)."""
        index = {i: k for k, i in enumerate(self.ids)}
        return [index[i] for i in ids]


Observer = Callable[[TruthFrame], None]
"""Called on the backend's own thread: it must be quick (keep the frame, return)."""


class Observers:
    """The observer list of one backend. An observer that raises is logged once and dropped: judging a
    flight must never stop the vehicles."""

    def __init__(self) -> None:
        self._fns: tuple[Observer, ...] = ()
        self._lock = threading.Lock()

    def __bool__(self) -> bool:
        return bool(self._fns)

    def add(self, fn: Observer) -> Callable[[], None]:
        """Register `fn`; returns the function that unregisters it."""
        with self._lock:
            self._fns = (*self._fns, fn)

        def remove() -> None:
            with self._lock:
                self._fns = tuple(f for f in self._fns if f is not fn)

        return remove

    def emit(self, frame: TruthFrame) -> None:
        for fn in self._fns:
            try:
                fn(frame)
            except Exception:
                log.exception("truth observer %r failed; removed", fn)
                with self._lock:
                    self._fns = tuple(f for f in self._fns if f is not fn)


class LatestTruth:
    """An observer that keeps the newest frame (read it from any thread)."""

    def __init__(self) -> None:
        self.frame: TruthFrame | None = None

    def __call__(self, frame: TruthFrame) -> None:
        self.frame = frame


class FormationTruth:
    """The flight's true formation error, sampled at the leader's ticks (the demo's figures).

    Register `observe` with the vehicles; call `sample(core)` every leader tick. Each sample compares
    the newest true state with the leader's reference *at the instant that state is of* (the frame's
    stamp), not at the moment the tick reads it (docs/decisions/0018), and uses the one definition
    of the error (sitl/metrics.py formation_error)."""

    def __init__(self, scenario: Scenario) -> None:
        self.ids = scenario.ids
        self.duration_s = scenario.duration_s
        self.formation = scenario.formation()
        self.observe = LatestTruth()
        self.t: list[float] = []
        self.errors: list[float] = []
        self.errors_estimate: list[float] = []
        """The same error on the positions the vehicles report (NaN where the backend cannot say)."""
        self.deviations: list[FloatArray] = []
        """Per sample, (n, 3): p_i - p0 - d_i of every drone (truth.npz `deviation`)."""
        self.deviations_estimate: list[FloatArray] = []
        """The same on the reported positions (NaN where unknown; truth.npz `deviation_estimate`)."""
        self.reported_ages: list[FloatArray] = []
        """Per sample, (n,): age of each reported position (0 where the backend has none)."""
        self.leader_velocity: list[FloatArray] = []
        self._rows: list[int] | None = None

    def sample(self, core: LeaderCore) -> None:
        frame = self.observe.frame
        if core.t0 is None or frame is None or frame.t is None:
            return
        t = frame.t - core.t0
        if t < 0.0 or (self.t and t <= self.t[-1]):
            return  # before t = 0, or the same physics step as the last sample (a stalled backend)
        # Up to and including the first sample at or after duration_s (the tick on which the leader
        # says LAND), so the t = duration row of the table exists even when a tick runs late.
        if self.t and self.t[-1] >= self.duration_s:
            return
        if self._rows is None:
            self._rows = frame.rows(self.ids)
        p = frame.position[self._rows]
        p0, q0 = core.traj.state(t)
        d = self.formation.offsets(t)
        self.t.append(t)
        self.errors.append(float(formation_error(p, p0, d)))
        rep = frame.reported_position
        self.errors_estimate.append(math.nan if rep is None else float(formation_error(rep[self._rows], p0, d)))
        self.deviations.append(p - p0 - d)
        self.deviations_estimate.append(np.full_like(p, math.nan) if rep is None else rep[self._rows] - p0 - d)
        age = frame.reported_age_s
        self.reported_ages.append(np.zeros(len(self.ids)) if age is None else np.asarray(age, float)[self._rows])
        self.leader_velocity.append(np.asarray(q0, float))

    def current(self) -> float | None:
        return self.errors[-1] if self.errors else None

    def arrays(self) -> dict[str, FloatArray]:
        """What truth.npz holds: t, error, error_estimate, ids, per-drone deviation and deviation_estimate
        (N, n, 3), reported_age (N, n), leader velocity (N, 3)."""
        return {"t": np.array(self.t), "error": np.array(self.errors),
                "error_estimate": np.array(self.errors_estimate), "ids": np.array(self.ids),
                "deviation": np.array(self.deviations).reshape(-1, len(self.ids), 3),
                "deviation_estimate": np.array(self.deviations_estimate).reshape(-1, len(self.ids), 3),
                "reported_age": np.array(self.reported_ages).reshape(-1, len(self.ids)),
                "leader_velocity": np.array(self.leader_velocity).reshape(-1, 3)}

    def save(self, path: Path) -> None:
        """truth.npz: the arrays above, by name."""
        a = self.arrays()
        np.savez(path, t=a["t"], error=a["error"], error_estimate=a["error_estimate"], ids=a["ids"],
                 deviation=a["deviation"], deviation_estimate=a["deviation_estimate"],
                 reported_age=a["reported_age"], leader_velocity=a["leader_velocity"])
