"""Ground truth of a flight: what the vehicles really did, for judging a flight (never for flying it).

A vehicle backend (the stub's Launcher, or external vehicles with a truth stream of their own)
hands every observer a `TruthFrame` each time its state advances. Frames are immutable snapshots:
an observer may keep them, and reads no backend internals.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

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

