"""The onboard flight log: every tick record, written off the control thread.

    control thread                     writer thread
    FlightLog.put(TickRecord)  ---->   deque  --> ReplayLog   drone-<id>/replay-NNNNN.jsonl (agent/io/log_format.py)
    FlightLog.fault(...)                      --> each sink   the .rrd (agent/observability/onboard_rrd.py),
                                                              the diag message (agent/io/diag.py)

The control thread only appends a reference to an immutable record to a bounded deque (no copy, no
I/O, never blocks; what it costs: docs/decisions/0031). When the deque is full the record is
dropped and counted; the writer then writes a gap record so replay knows it cannot verify across it.
The writer flushes and fsyncs every `flush_interval_s` (0.5 s), so a crash (SIGKILL, power) loses at
most that much.

Segments rotate by size. Every segment starts with a header holding the controller's configuration
and its state, which the control thread hands over between two ticks (`wants_snapshot()` ->
`snapshot(...)`), so each segment replays on its own.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Protocol

from agent.io.durable import fsync_dir
from agent.io.log_format import (
    FORMAT,
    FORMAT_VERSION,
    FaultRecord,
    GapRecord,
    LogRecord,
    SegmentHeader,
    drone_dir_name,
    encode_value,
    to_line,
)
from agent.records.tick import TickRecord
from agent.version import version

log = logging.getLogger("ddsmc.flightlog")


class Sink(Protocol):
    """A consumer of the records, run on the writer thread (it may be slow; it must not raise often)."""

    def tick(self, rec: TickRecord) -> None: ...
    def fault(self, rec: FaultRecord) -> None: ...
    def flush(self, final: bool) -> None: ...
    def resume(self) -> None:
        """Writes succeed again after a failure (a full disk): a sink whose file died starts a new one."""
    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class _Snapshot:
    t: float
    wall: float
    state: Mapping[str, Any]


class ReplayLog:
    """The JSONL segments of one drone (writer thread only)."""

    def __init__(self, drone_dir: Path, header: Callable[[int, float, float, Mapping[str, Any]], SegmentHeader],
                 max_segment_bytes: int) -> None:
        self.dir = drone_dir
        self._header = header
        self.max_segment_bytes = max_segment_bytes
        self.segment = -1
        self.bytes = 0
        self.written = 0
        self._fh: IO[str] | None = None

    @property
    def full(self) -> bool:
        return self.bytes > self.max_segment_bytes

    def open(self, t: float, wall: float, snapshot: Mapping[str, Any]) -> None:
        self.close()
        self.segment += 1
        self._fh = open(self.dir / f"replay-{self.segment:05d}.jsonl", "w", encoding="utf-8")  # noqa: SIM115
        self.bytes = 0
        self.write(self._header(self.segment, t, wall, snapshot))
        self.sync()
        fsync_dir(self.dir)  # the new file's name is on disk too

    def write(self, rec: LogRecord) -> None:
        assert self._fh is not None
        line = to_line(rec)
        self._fh.write(line + "\n")
        self.written += 1
        self.bytes += len(line) + 1  # text-mode tell() is slow; ASCII JSON: chars == bytes

    def sync(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            with contextlib.suppress(OSError):
                os.fsync(self._fh.fileno())

    def close(self) -> None:
        fh, self._fh = self._fh, None
        if fh is not None:
            try:
                fh.flush()
                os.fsync(fh.fileno())
            finally:
                with contextlib.suppress(OSError):
                    fh.close()  # a full disk must not leave the segment open


class FlightLog:
    """Bounded queue + writer thread for one drone's flight log (see the module docstring).

    `root` is the flight folder; this drone writes into root/drone-<id>/. `controller` and `snapshot`
    (AgentCore.controller_info / controller_snapshot) go into the first segment's header. rrd: True =
    required (raises without rerun), None = if rerun imports, False = never; `rrd_rate_hz`: ticks drawn
    into it per second (None: every tick; agent/observability/onboard_rrd.py). `publish`: where the
    diag messages go (a Zenoh put), None = none."""

    def __init__(self, root: str | Path, drone_id: int, flight_id: str, controller: Mapping[str, Any],
                 snapshot: Mapping[str, Any], *, neighbours: Sequence[int] = (), rrd: bool | None = None,
                 publish: Callable[[bytes], None] | None = None, diag_rate_hz: float = 10.0,
                 vehicle: Callable[[], Any] | None = None,
                 max_segment_bytes: int = 32 * 2**20, max_rrd_bytes: int = 64 * 2**20, rrd_rate_hz: float | None = None,
                 flush_interval_s: float = 0.5, rrd_flush_interval_s: float = 1.0, queue_size: int = 8192,
                 clock: Callable[[], float] = time.monotonic, wall: Callable[[], float] = time.time) -> None:
        self.flight_id = flight_id
        self.drone_id = drone_id
        self.dir = Path(root) / drone_dir_name(drone_id)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.neighbours = tuple(neighbours)
        self.controller = dict(controller)
        self.clock, self.wall = clock, wall
        self.flush_interval_s = flush_interval_s
        self.queue_size = queue_size
        self.dropped = 0
        self.write_errors = 0
        self.problem: str | None = None
        self._written_at_failure = 0
        """Why the log is not being written right now (e.g. the disk is full); None when it is."""
        self._dropped_reported = 0
        self._rotate_requested = False
        self._q: deque[TickRecord | FaultRecord | _Snapshot] = deque()
        self.sinks: list[Sink] = []
        self.rrd = False
        if rrd is not False:
            try:
                from agent.observability.onboard_rrd import RrdSink

                self.sinks.append(RrdSink(self.dir, drone_id, flight_id, self.neighbours, max_rrd_bytes,
                                          max(flush_interval_s, rrd_flush_interval_s), rrd_rate_hz))
                self.rrd = True
            except ImportError:
                if rrd:
                    raise
                log.info("rerun-sdk not installed: flight log without .rrd (replay log only)")
        if publish is not None and diag_rate_hz > 0:
            from agent.io.diag import DiagSink

            self.sinks.append(DiagSink(publish, diag_rate_hz, vehicle))
        self.replay = ReplayLog(self.dir, self._header, max_segment_bytes)
        self.replay.open(clock(), wall(), encode_value(snapshot))
        self._stop = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"flightlog-{drone_id}", daemon=True)
        self._thread.start()

    @property
    def written(self) -> int:
        return self.replay.written

    # -- control-thread API (cheap, never blocks) -----------------------------------------------
    def put(self, rec: TickRecord) -> bool:
        return self._put(rec)

    def fault(self, t: float, what: str, detail: str = "", wall: float | None = None) -> None:
        self._put(FaultRecord(t, self.wall() if wall is None else wall, what, detail))

    def wants_snapshot(self) -> bool:
        """The current segment is full: hand over the controller's state (`snapshot`) before the next tick."""
        return self._rotate_requested

    def snapshot(self, t: float, wall: float, state: Mapping[str, Any]) -> None:
        """The controller's state between two ticks: the next segment starts from it."""
        self._rotate_requested = False
        self._put(_Snapshot(t, wall, state))

    def _put(self, item: TickRecord | FaultRecord | _Snapshot) -> bool:
        # len() + append are atomic under the GIL; a lock would cost more than the record itself.
        if len(self._q) >= self.queue_size:
            self.dropped += 1
            return False
        self._q.append(item)
        return True

    def close(self, timeout_s: float = 10.0) -> None:
        """Drain everything queued, fsync, close the files (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._thread.join(timeout_s)

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writer thread --------------------------------------------------------------------------
    def _header(self, segment: int, t: float, wall: float, snapshot: Mapping[str, Any]) -> SegmentHeader:
        return SegmentHeader(FORMAT, FORMAT_VERSION, self.flight_id, self.drone_id, segment, t, wall, self.rrd,
                             self.neighbours, self.controller, snapshot, version())

    def _run(self) -> None:
        last_flush = time.monotonic()
        while True:
            stopping = self._stop.is_set()
            synced = False
            try:
                self._drain()
                if stopping or time.monotonic() - last_flush >= self.flush_interval_s:
                    self._flush(final=stopping)
                    last_flush, synced = time.monotonic(), True
            except Exception as exc:  # the log must never take the agent down; count and carry on
                self._failed(exc)
            else:
                # Recovered only when records written since the failure reached the disk.
                if synced and self.problem is not None and self.replay.written > self._written_at_failure:
                    log.warning("flight log writes again after %d errors", self.write_errors)
                    self.problem = None
                    for s in self.sinks:
                        s.resume()
            if stopping:
                break
            # Poll: the control thread never signals (that would cost it a lock); 50 ms keeps the
            # crash window at flush_interval_s + 50 ms. Draining in a quiet window instead made 9
            # phase-locked agents' writers wake together (docs/decisions/0032).
            self._stop.wait(0.05)
        self._finish()

    def _drain(self) -> None:
        q = self._q
        n = 0
        while q:
            # Hand the GIL back every few records: a control tick waiting for it then waits for a
            # few records' encoding, not for Python's switch interval (the agent sets it to 1 ms).
            n += 1
            if n % 4 == 0:
                time.sleep(0)
            item = q.popleft()
            try:
                if self.dropped != self._dropped_reported:
                    self.replay.write(GapRecord(self.wall(), self.dropped - self._dropped_reported))
                    self._dropped_reported = self.dropped
                self._handle(item)
            except Exception as exc:  # one record lost; the next ones still go (the writer keeps pace)
                self._failed(exc)

    def _handle(self, item: TickRecord | FaultRecord | _Snapshot) -> None:
        if isinstance(item, _Snapshot):
            self._rotate_requested = False  # records queued before it may have asked again
            self.replay.open(item.t, item.wall, encode_value(item.state))
            return
        lost: Exception | None = None
        try:
            self.replay.write(item)
        except Exception as exc:  # e.g. a full disk: the sinks (the diag to the ground) still get the record
            lost = exc
        if isinstance(item, TickRecord):
            for s in self.sinks:
                s.tick(item)
        else:
            for s in self.sinks:
                s.fault(item)
        if lost is not None:
            raise lost
        if self.replay.full:
            self._rotate_requested = True  # the control thread hands over a snapshot between two ticks

    def _flush(self, final: bool = False) -> None:
        self.replay.sync()
        for s in self.sinks:
            s.flush(final)

    def _failed(self, exc: Exception) -> None:
        """One error of the writer: counted; reported once per run of errors (a full disk would
        otherwise put a traceback per record into a journal on the same disk)."""
        self.write_errors += 1
        self._written_at_failure = self.replay.written
        if self.problem is None:
            self.problem = f"flight log not written: {type(exc).__name__}: {exc}"
            if isinstance(exc, OSError):
                log.error("%s (records are lost until writes succeed again)", self.problem)
            else:
                log.exception("%s", self.problem)

    def _finish(self) -> None:
        # Every step on its own: whatever fails, the segment and every sink are closed.
        for step in (self._drain, lambda: self._flush(final=True), self.replay.close):
            try:
                step()
            except Exception as exc:
                self._failed(exc)
        for s in self.sinks:
            with contextlib.suppress(Exception):
                s.close()
        fsync_dir(self.dir)
