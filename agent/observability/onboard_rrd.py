"""A drone's own Rerun recording, drawn from its tick records on the flight log's writer thread.

The same scene as the dashboard and replay (agent/observability/scene.py), for one drone, into
drone-<id>/flight-NNNNN.rrd. Flushed every `flush_interval_s` (1 s): each flush sends one Arrow chunk
per entity, and that per-chunk cost, not the rows, is most of the writer's CPU. No footer: rerun
keeps the footer's chunk index in memory until close, which grew an agent by 0.5 MB/min
(agent/observability/rrd.py, `file_sink`). Files rotate by size. Importing this module needs rerun
(drones without the `viz` extra keep the replay log only).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rerun  # noqa: F401 - fail at import without the viz extra (FlightLog then writes no .rrd)

from agent.io.durable import fsync_dir, fsync_file
from agent.io.log_format import FaultRecord
from agent.observability.rrd import new_stream
from agent.observability.scene import SwarmScene, draw_tick
from agent.records.slots import RateSlots
from agent.records.tick import TickRecord


def _yield_gil() -> None:
    time.sleep(0)


def _marks_an_event(rec: TickRecord) -> bool:
    """The record carries something the .rrd's text log shows: a phase transition or a failsafe change."""
    return bool(rec.transitions) or rec.failsafe.level != rec.failsafe.previous_level


class RrdSink:
    """`rate_hz`: ticks drawn per second of wall time (one per 1/rate_hz slot, the first in it), plus
    every tick that carries a transition or a failsafe change; None = every tick. The .rrd is for
    viewing: the JSONL next to it has every tick, and `ddsmc replay` draws them all."""

    def __init__(self, drone_dir: Path, drone_id: int, flight_id: str, neighbours: Sequence[int],
                 max_bytes: int, flush_interval_s: float, rate_hz: float | None = None) -> None:
        self.dir = drone_dir
        self.drone_id = drone_id
        self.flight_id = flight_id
        self.graph = {drone_id: tuple(neighbours)}
        self.max_bytes = max_bytes
        self.flush_interval_s = flush_interval_s
        self.index = -1
        self._last_flush = -math.inf
        self._stream: Any = None
        self.scene: SwarmScene | None = None
        self.slots = RateSlots(rate_hz)
        self._open()

    @property
    def path(self) -> Path:
        return self.dir / f"flight-{self.index:05d}.rrd"

    def _open(self) -> None:
        self.index += 1
        self._stream = new_stream(self.flight_id, self.path)
        self.scene = SwarmScene(self._stream, graph=self.graph)

    def tick(self, rec: TickRecord) -> None:
        if self.scene is None:
            return
        if self.slots.due(rec.wall) or _marks_an_event(rec):
            draw_tick(self.scene, rec)

    def fault(self, rec: FaultRecord) -> None:
        if self.scene is not None:
            self.scene.text(rec.wall, f"drone {self.drone_id}: FAULT {rec.what}: {rec.detail}", "ERROR")

    def flush(self, final: bool) -> None:
        now = time.monotonic()
        if self.scene is None or (not final and now - self._last_flush < self.flush_interval_s):
            return
        self._last_flush = now
        if len(self.scene.buf):
            self.scene.flush(between=_yield_gil)
            # Start the flush, do not wait for it: Rerun's own writer thread gets the data to the file
            # within milliseconds, and nothing here needs to wait (the JSONL is the crash-safe log).
            self._stream.flush(timeout_sec=0.0)
            if not final and self.path.exists() and self.path.stat().st_size > self.max_bytes:
                self.close()
                self._open()

    def resume(self) -> None:
        """Rerun's file writer stops for good at its first failed write (a full disk): after the disk
        has room again the recording goes on in a new file, the dead one closed as far as it can be."""
        with contextlib.suppress(Exception):
            self.close()
        self._open()

    def close(self) -> None:
        if self.scene is not None:
            with contextlib.suppress(Exception):
                if len(self.scene.buf):
                    self.scene.flush()
                self._stream.flush()
                self._stream.disconnect()
            self.scene = None
            fsync_file(self.path)  # a finished .rrd is on disk, its name too
            fsync_dir(self.dir)
