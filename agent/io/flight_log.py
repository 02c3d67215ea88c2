"""Onboard flight log: every control tick's inputs and outputs, written off the control thread.

    control thread                              writer thread (FlightLogger)
    RecordingController.step(...)  --record-->  deque  --> replay log  drone-<id>/replay-NNNNN.jsonl
    FlightLogger.log_tick(...)     --record-->         --> Rerun .rrd  drone-<id>/flight-NNNNN.rrd
                                                       --> diag message on <swarm>/drone/<id>/diag (optional)

The control thread only copies a few small arrays into a tuple and appends it to a bounded deque
(a few µs, never blocks, never does I/O). When the deque is full the record is dropped and counted;
the writer then writes a `gap` record so replay knows it cannot verify across it.

Replay log format (docs/observability.md has the full table): JSON lines, one record per line with
a kind `k`. Floats are written with Python's shortest round-trip repr, so a logged float64 reads back
bit-identical (NaN/Infinity as JSON5 literals, which json.loads reads) — what `ddsmc replay --verify`
needs. The writer flushes and fsyncs every `flush_interval_s` (0.5 s), so a crash (SIGKILL, power)
loses at most that much; a torn last line is skipped by the reader. The .rrd is flushed every
`rrd_flush_interval_s` (1 s): each flush sends one Arrow chunk per entity (~26 per drone), and that
per-chunk cost, not the rows, is most of the writer's CPU. The .rrd has no footer: rerun keeps the
footer's chunk index in memory until close, which grew an agent by 0.5 MB/min (observability/rrd.py,
`file_sink`). Segments rotate by size; every
segment starts with a header carrying the controller's configuration and a snapshot of its state
taken on the control thread between two steps, so each segment replays on its own.

The .rrd (for viewing) is written only when `import rerun` works: drones may run without the `viz`
extra and still keep the replay log.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import struct
import threading
import time
import zlib
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("ddsmc.flightlog")

# One encoder for every record: json.dumps with non-default separators builds a new JSONEncoder per
# call (~20 µs of the writer thread's ~60 µs per step record); the output is the same.
_to_json = json.JSONEncoder(separators=(",", ":")).encode

FORMAT = "ddsmc-flightlog"
FORMAT_VERSION = 1
REPLAY_GLOB = "replay-*.jsonl"
RRD_GLOB = "flight-*.rrd"
_DIAG_KEYS = ("phi", "d_hat", "s", "u_sw")
_VERDICT_PHASES = frozenset({"FORMATION", "FAILSAFE_HOLD"})


def drone_dir_name(drone_id: int) -> str:
    return f"drone-{drone_id}"


def new_flight_id(swarm: str, wall: float | None = None) -> str:
    """A flight id that sorts by time: <swarm>-YYYYmmddTHHMMSSZ (UTC)."""
    t = time.time() if wall is None else wall
    return f"{swarm}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime(t))}"


def flight_id_from_env(default: str | None = None) -> str | None:
    """The id the demo/leader tooling hands every agent of one flight (DDSMC_FLIGHT_ID)."""
    return os.environ.get("DDSMC_FLIGHT_ID") or default


# -- JSON encoding of controller snapshots (numpy arrays, nested dicts) ---------------------------
def encode_value(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return {"__nd__": str(x.dtype), "shape": list(x.shape), "data": x.ravel().tolist()}
    if isinstance(x, dict):
        return {str(k): encode_value(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [encode_value(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def decode_value(x: Any) -> Any:
    if isinstance(x, dict):
        if "__nd__" in x:
            return np.array(x["data"], dtype=x["__nd__"]).reshape(x["shape"])
        return {k: decode_value(v) for k, v in x.items()}
    if isinstance(x, list):
        return [decode_value(v) for v in x]
    return x


def controller_info(ctrl: Any) -> dict[str, Any]:
    """What replay needs to build an identical DroneController."""
    law = ctrl.law
    gains = law.gains.to_dict() if hasattr(law.gains, "to_dict") else dict(law.gains)
    return {"drone_id": int(ctrl.drone_id), "kind": str(ctrl.kind), "dt": float(ctrl.dt),
            "gains": encode_value(gains),
            "limits": [float(law.limits.max_speed_mps), float(law.limits.max_vertical_speed_mps)]}


# -- the diagnostics message the dashboard reads (own codec: agent/io/messages.py is not ours) ------
DIAG_MAGIC = b"DG"
DIAG_VERSION = 1
_DIAG = struct.Struct("<2sBHIdBd24d3dB")
_DIAG_LINK = struct.Struct("<Hd")
_CRC = struct.Struct("<I")


@dataclass(frozen=True)
class DiagMsg:
    drone_id: int
    seq: int
    t: float
    """sender wall clock"""
    phase: int
    jitter_ms: float
    phi: tuple[float, ...]
    d_hat: tuple[float, ...]
    s: tuple[float, ...]
    u_sw: tuple[float, ...]
    command: tuple[float, float, float]
    link_age_ms: tuple[tuple[int, float], ...] = ()


class DiagError(ValueError):
    pass


def diag_key(swarm: str, drone_id: int) -> str:
    return f"{swarm}/drone/{drone_id}/diag"


def encode_diag(m: DiagMsg) -> bytes:
    body = _DIAG.pack(DIAG_MAGIC, DIAG_VERSION, m.drone_id, m.seq, m.t, m.phase, m.jitter_ms, *m.phi, *m.d_hat,
                      *m.s, *m.u_sw, *m.command, len(m.link_age_ms))
    body += b"".join(_DIAG_LINK.pack(j, a) for j, a in m.link_age_ms)
    return body + _CRC.pack(zlib.crc32(body))


def decode_diag(buf: bytes | bytearray | memoryview) -> DiagMsg:
    data = bytes(buf)
    if len(data) < _DIAG.size + _CRC.size:
        raise DiagError(f"too short ({len(data)} bytes)")
    f = _DIAG.unpack_from(data)
    if f[0] != DIAG_MAGIC or f[1] != DIAG_VERSION:
        raise DiagError("bad magic or version")
    n = f[-1]
    if len(data) != _DIAG.size + n * _DIAG_LINK.size + _CRC.size:
        raise DiagError("length does not match link count")
    (crc,) = _CRC.unpack_from(data, len(data) - _CRC.size)
    if crc != zlib.crc32(data[:-_CRC.size]):
        raise DiagError("checksum mismatch")
    links = tuple(_DIAG_LINK.unpack_from(data, _DIAG.size + k * _DIAG_LINK.size) for k in range(n))
    v = f[7:34]
    return DiagMsg(f[2], f[3], f[4], f[5], f[6], tuple(v[0:6]), tuple(v[6:12]), tuple(v[12:18]), tuple(v[18:24]),
                   (v[24], v[25], v[26]), tuple((int(j), float(a)) for j, a in links))


def _finite_or_nan(x: float) -> float:
    return x if math.isfinite(x) else float("nan")


# -- the logger ---------------------------------------------------------------------------------
class FlightLogger:
    """Bounded queue + writer thread for one drone's flight log (see the module docstring)."""

    def __init__(self, root: str | Path, drone_id: int, flight_id: str, *, rrd: bool | None = None,
                 max_segment_bytes: int = 32 * 2**20, max_rrd_bytes: int = 64 * 2**20,
                 flush_interval_s: float = 0.5, rrd_flush_interval_s: float = 1.0, queue_size: int = 8192,
                 publish: Callable[[bytes], None] | None = None, diag_rate_hz: float = 10.0,
                 neighbours: tuple[int, ...] = (), clock: Callable[[], float] = time.monotonic,
                 wall: Callable[[], float] = time.time) -> None:
        """`root` is the flight folder; this drone writes into root/drone-<id>/.
        rrd: True = required (raises without rerun), None = if rerun imports, False = never."""
        self.flight_id = flight_id
        self.drone_id = drone_id
        self.dir = Path(root) / drone_dir_name(drone_id)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.clock = clock
        self.wall = wall
        self.max_segment_bytes = max_segment_bytes
        self.max_rrd_bytes = max_rrd_bytes
        self.flush_interval_s = flush_interval_s
        self.rrd_flush_interval_s = max(flush_interval_s, rrd_flush_interval_s)
        self._last_rrd_flush = -math.inf
        self.queue_size = queue_size
        self.publish = publish
        self.diag_period_s = 1.0 / diag_rate_hz if diag_rate_hz > 0 else math.inf
        self.neighbours = tuple(neighbours)
        self._q: deque[tuple[Any, ...]] = deque()
        self.dropped = 0
        self.written = 0
        self.write_errors = 0
        self._dropped_reported = 0
        self._rotate_requested = False
        self._ctrl: RecordingController | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._closed = False
        self._segment = -1
        self._seg_bytes = 0
        self._fh: Any = None
        self._ctrl_info: dict[str, Any] | None = None
        self._last_off: Any = None
        self._last_off_written: dict[str, list[float]] | None = None
        self._last_step: dict[str, Any] | None = None
        self._last_phase: str | None = None
        self._last_verdict: str | None = None
        self._last_tick_t: float | None = None
        self._diag_seq = 0
        self._last_diag_w = -math.inf
        self._rrd_enabled = False
        self._rrd_index = -1
        self._rec: Any = None
        self._buf: Any = None
        if rrd is not False:
            try:
                import rerun  # noqa: F401
                self._rrd_enabled = True
            except ImportError:
                if rrd:
                    raise
                log.info("rerun-sdk not installed: flight log without .rrd (replay log only)")
        self._open_segment(snapshot=None)
        if self._rrd_enabled:
            self._open_rrd()
        self._thread = threading.Thread(target=self._run, name=f"flightlog-{drone_id}", daemon=True)
        self._thread.start()

    # -- control-thread API (cheap, never blocks) -----------------------------------------------
    def put(self, rec: tuple[Any, ...]) -> bool:
        # len() + append are atomic under the GIL; a lock would cost more than the record itself.
        if len(self._q) >= self.queue_size:
            self.dropped += 1
            return False
        self._q.append(rec)
        return True

    def log_tick(self, now: float, out: Any, core: Any = None, wall: float | None = None,
                 jitter_s: float | None = None) -> None:
        """After each AgentCore.tick: phase, own state, setpoint, link ages, transitions, faults."""
        w = self.wall() if wall is None else wall
        if self._rotate_requested and self._ctrl is not None:
            # Between two steps here too: a drone that hovers for hours (no steps) still rotates.
            self._ctrl.take_snapshot(now, w)
        st = out.state
        nb_age: dict[int, float] = {}
        leader = None
        if core is not None:
            for j in core.neighbours.watched:
                sl = core.neighbours.slot(j)
                if sl is not None:
                    nb_age[j] = now - sl.recv_t
            ls = core.leader.fresh(now)
            if ls is not None:
                m = ls.msg
                leader = (m.seq, m.t, m.trajectory_t, m.position, m.velocity, now - ls.recv_t)
        sp = None if out.setpoint is None else _float_list(out.setpoint)
        a = out.assessment
        self.put(("tick", now, w, out.phase.name, st.seq, st.position, st.velocity, st.hops_to_leader,
                  st.controller_ok, st.saturated, sp, nb_age, leader, jitter_s, a.verdict.name, a.reason))
        for tr in out.transitions:
            self.put(("transition", tr.t, w, tr.source.name, tr.target.name, tr.reason))

    def log_transition(self, now: float, source: str, target: str, reason: str, wall: float | None = None) -> None:
        self.put(("transition", now, self.wall() if wall is None else wall, source, target, reason))

    def log_fault(self, now: float, what: str, detail: str = "", wall: float | None = None) -> None:
        self.put(("fault", now, self.wall() if wall is None else wall, what, detail))

    def request_rotation(self) -> None:
        self._rotate_requested = True

    def wants_snapshot(self) -> bool:
        return self._rotate_requested

    def close(self, timeout_s: float = 10.0) -> None:
        """Drain everything queued, fsync, close the files (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout_s)

    def __enter__(self) -> FlightLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writer thread --------------------------------------------------------------------------
    def _run(self) -> None:
        last_flush = time.monotonic()
        while True:
            stopping = self._stop.is_set()
            try:
                self._drain()
                if stopping or time.monotonic() - last_flush >= self.flush_interval_s:
                    self._flush(final=stopping)
                    last_flush = time.monotonic()
            except Exception:  # the log must never take the agent down; count and carry on
                self.write_errors += 1
                log.exception("flight log writer error")
            if stopping:
                break
            # Poll: the control thread never signals (that would cost it a lock); 50 ms keeps the
            # crash window at flush_interval_s + 50 ms.
            self._wake.wait(0.05)
        self._finish()

    def _drain(self) -> None:
        q = self._q
        n = 0
        while q:
            # Hand the GIL back every few records: a control tick waiting for it then waits for a
            # few records' encoding (~100 µs), not for Python's switch interval (the agent sets it
            # to 1 ms, see agent/app.py). One sleep(0) per record cost more than the records.
            n += 1
            if n % 4 == 0:
                time.sleep(0)
            rec = q.popleft()
            if self.dropped != self._dropped_reported:
                n = self.dropped - self._dropped_reported
                self._dropped_reported = self.dropped
                self._write({"k": "gap", "dropped": n, "w": self.wall()})
            self._handle(rec)

    def _handle(self, rec: tuple[Any, ...]) -> None:
        kind = rec[0]
        if kind == "step":
            r = self._step_record(rec)
            self._write(r)
            self._step_to_rrd(r)
        elif kind == "tick":
            r = self._tick_record(rec)
            self._write(r)
            self._tick_to_rrd(r)
            self._maybe_publish(r)
        elif kind == "reset":
            self._write({"k": "reset", "n": rec[1], "t": rec[2], "w": rec[3]})
        elif kind == "controller":
            _, t, w, info, snap = rec
            self._ctrl_info = info
            self._write({"k": "controller", "t": t, "w": w, **info, "snapshot": encode_value(snap)})
        elif kind == "snapshot":
            # Taken on the control thread between two steps: the new segment starts exactly here.
            _, t, w, snap = rec
            self._rotate_requested = False
            self._close_segment()
            self._open_segment(snapshot=snap, t=t, w=w)
        elif kind == "transition":
            _, t, w, src, dst, reason = rec
            self._write({"k": "transition", "t": t, "w": w, "src": src, "dst": dst, "reason": reason})
            self._text_to_rrd(w, f"drone {self.drone_id}: {src} -> {dst} ({reason})", "INFO")
        elif kind == "fault":
            _, t, w, what, detail = rec
            self._write({"k": "fault", "t": t, "w": w, "what": what, "detail": detail})
            self._text_to_rrd(w, f"drone {self.drone_id}: FAULT {what}: {detail}", "ERROR")

    def _step_record(self, rec: tuple[Any, ...]) -> dict[str, Any]:
        _, n, t, w, own, nbs, leader, offsets, out, valid, sat, diag_keys = rec
        r: dict[str, Any] = {"k": "step", "n": n, "t": t, "w": w, "own": _pq(own),
                             "nb": {str(j): _pq(v) for j, v in nbs.items()},
                             "leader": None if leader is None else _pq(leader)}
        if offsets is not self._last_off or self._last_off_written is None:
            off = {str(i): np.asarray(d, float).tolist() for i, d in offsets.items()}
            if off != self._last_off_written:
                r["off"] = off
                self._last_off_written = off
            self._last_off = offsets
        r["v"], r["xi"] = out[0], out[1]
        r["valid"], r["sat"] = valid, sat
        r["diag"] = {k: out[2 + i] for i, k in enumerate(diag_keys)}
        self._last_step = r
        return r

    def _tick_record(self, rec: tuple[Any, ...]) -> dict[str, Any]:
        (_, t, w, phase, seq, pos, vel, hops, ok, sat, sp, nb_age, leader, jitter_s, verdict, reason) = rec
        if jitter_s is None and self._last_tick_t is not None and self._ctrl_info is not None:
            jitter_s = (t - self._last_tick_t) - self._ctrl_info["dt"]
        self._last_tick_t = t
        r: dict[str, Any] = {"k": "tick", "t": t, "w": w, "phase": phase, "seq": seq, "p": list(pos),
                             "q": list(vel), "hops": hops, "ok": ok, "sat": sat, "setpoint": sp,
                             "nb_age": {str(j): a for j, a in nb_age.items()}, "jitter": jitter_s,
                             "verdict": verdict}
        if leader is not None:
            r["leader"] = {"seq": leader[0], "t": leader[1], "traj_t": leader[2], "p": list(leader[3]),
                           "q": list(leader[4]), "age": leader[5]}
        if verdict != self._last_verdict:
            # A verdict is a fault only where it acts (the core holds/lands on it in these phases);
            # on the ground every neighbour looks "stale" (not airborne), which is no fault.
            if verdict != "OK" and self._last_verdict is not None and phase in _VERDICT_PHASES:
                self._write({"k": "fault", "t": t, "w": w, "what": f"verdict {verdict}", "detail": reason})
                self._text_to_rrd(w, f"drone {self.drone_id}: {verdict}: {reason}", "WARN")
            self._last_verdict = verdict
        return r

    # -- files ----------------------------------------------------------------------------------
    def _write(self, r: dict[str, Any]) -> None:
        line = _to_json(r)
        self._fh.write(line + "\n")
        self.written += 1
        self._seg_bytes += len(line) + 1  # text-mode tell() is slow; ASCII JSON: chars == bytes
        if self._seg_bytes > self.max_segment_bytes and not self._rotate_requested:
            if self._ctrl_info is None:  # no controller logged here: nothing to snapshot
                self._close_segment()
                self._open_segment(snapshot=None)
            else:
                # Ask the control thread for a snapshot; the segment switches when it arrives.
                self._rotate_requested = True

    def _open_segment(self, snapshot: Any, t: float | None = None, w: float | None = None) -> None:
        self._segment += 1
        path = self.dir / f"replay-{self._segment:05d}.jsonl"
        self._fh = open(path, "w", encoding="utf-8")  # noqa: SIM115 - lives until rotation or close
        header: dict[str, Any] = {"k": "header", "format": FORMAT, "v": FORMAT_VERSION, "flight_id": self.flight_id,
                                  "drone_id": self.drone_id, "segment": self._segment,
                                  "t": self.clock() if t is None else t, "w": self.wall() if w is None else w,
                                  "rrd": self._rrd_enabled, "neighbours": list(self.neighbours)}
        if self._ctrl_info is not None:
            header["controller"] = self._ctrl_info
            header["snapshot"] = encode_value(snapshot)
        line = _to_json(header)
        self._fh.write(line + "\n")
        self._seg_bytes = len(line) + 1
        self._last_off_written = None  # every segment carries its own offsets
        self._fsync()

    def _close_segment(self) -> None:
        if self._fh is not None:
            self._fsync()
            self._fh.close()
            self._fh = None

    def _fsync(self) -> None:
        self._fh.flush()
        with contextlib.suppress(OSError):
            os.fsync(self._fh.fileno())

    def _flush(self, final: bool = False) -> None:
        self._fsync()
        now = time.monotonic()
        if not final and now - self._last_rrd_flush < self.rrd_flush_interval_s:
            return
        self._last_rrd_flush = now
        if self._buf is not None and len(self._buf):
            self._buf.flush(between=_yield_gil)
            # Start the flush, do not wait for it: Rerun's own writer thread gets the data to the file
            # within milliseconds, and nothing here needs to wait (the JSONL is the crash-safe log).
            self._rec.flush(timeout_sec=0.0)
            path = self.dir / f"flight-{self._rrd_index:05d}.rrd"
            if path.exists() and path.stat().st_size > self.max_rrd_bytes:
                self._close_rrd()
                self._open_rrd()

    def _finish(self) -> None:
        try:
            self._drain()
            self._flush(final=True)
        finally:
            self._close_segment()
            self._close_rrd()

    # -- rerun ------------------------------------------------------------------------------------
    def _open_rrd(self) -> None:
        from agent.observability.rrd import ColumnBuffer, log_static_drone, new_stream

        self._rrd_index += 1
        self._rec = new_stream(self.flight_id, self.dir / f"flight-{self._rrd_index:05d}.rrd")
        log_static_drone(self._rec, self.drone_id, self.neighbours)
        self._buf = ColumnBuffer(self._rec)

    def _close_rrd(self) -> None:
        if self._rec is not None:
            with contextlib.suppress(Exception):
                if self._buf is not None and len(self._buf):
                    self._buf.flush()
                self._rec.flush()
                self._rec.disconnect()
            self._rec = None
            self._buf = None

    def _tick_to_rrd(self, r: dict[str, Any]) -> None:
        b = self._buf
        if b is None:
            return
        i, w = self.drone_id, r["w"]
        b.point(f"world/drones/{i}", w, r["p"])
        b.scalars(f"series/velocity/{i}", w, r["q"])
        b.scalars(f"series/phase/{i}", w, float(_phase_value(r["phase"])))
        if r["jitter"] is not None:
            b.scalars(f"series/jitter_ms/{i}", w, r["jitter"] * 1e3)
        for j, a in r["nb_age"].items():
            b.scalars(f"series/link_age_ms/{i}/{j}", w, a * 1e3)
        lead = r.get("leader")
        off = self._last_off_written
        if lead is not None and off is not None and str(i) in off:
            p0 = np.array(lead["p"]) + np.array(lead["q"]) * lead["age"]
            slot = p0 + np.array(off[str(i)])
            b.point(f"world/slots/{i}", w, slot.tolist())
            b.scalars(f"series/formation_error/{i}", w, float(np.linalg.norm(np.array(r["p"]) - slot)))

    def _step_to_rrd(self, st: dict[str, Any]) -> None:
        b = self._buf
        if b is None:
            return
        i, w = self.drone_id, st["w"]
        b.scalars(f"series/command/{i}", w, st["v"])
        b.scalars(f"series/xi/{i}", w, st["xi"])
        for k, v in st["diag"].items():
            if k in _DIAG_KEYS:
                b.scalars(f"series/{k}/{i}", w, v)

    def _text_to_rrd(self, w: float, text: str, level: str) -> None:
        if self._buf is not None:
            self._buf.text("log", w, text, level)

    def _maybe_publish(self, r: dict[str, Any]) -> None:
        if self.publish is None or r["w"] - self._last_diag_w < self.diag_period_s:
            return
        self._last_diag_w = r["w"]
        st = self._last_step
        nan6 = (float("nan"),) * 6
        diag = st["diag"] if st is not None and st["t"] == r["t"] else {}
        self._diag_seq += 1
        phi, d_hat, s, u_sw = (tuple(diag.get(k, nan6)) for k in _DIAG_KEYS)
        msg = DiagMsg(self.drone_id, self._diag_seq, r["w"], _phase_value(r["phase"]),
                      _finite_or_nan(1e3 * r["jitter"]) if r["jitter"] is not None else float("nan"),
                      phi, d_hat, s, u_sw, tuple(r["setpoint"]) if r["setpoint"] is not None else (0.0, 0.0, 0.0),
                      tuple((int(j), 1e3 * a) for j, a in sorted(r["nb_age"].items())))
        try:
            self.publish(encode_diag(msg))
        except Exception:  # a closed session at shutdown: the dashboard is optional
            self.write_errors += 1


def _float_list(v: Any) -> list[float]:
    """A copy of a vector as a list (ndarray.tolist gives Python floats; a list is copied as is)."""
    return v.tolist() if isinstance(v, np.ndarray) else list(v)


def _pq(state: tuple[Any, Any]) -> list[float]:
    """(p, q) as the 6 floats of a step record."""
    return [*_float_list(state[0]), *_float_list(state[1])]


def _yield_gil() -> None:
    time.sleep(0)


def _phase_value(name: str) -> int:
    from agent.runtime.types import Phase

    return int(Phase[name])


# -- the controller wrapper --------------------------------------------------------------------
class RecordingController:
    """Drop-in for DroneController: forwards every call and logs inputs + outputs of each.

    Time comes from `set_time(now, wall)` when the caller sets it for the tick (stepped tests with
    a fake clock), otherwise from the logger's clocks."""

    def __init__(self, inner: Any, logger: FlightLogger) -> None:
        self.inner = inner
        self.logger = logger
        self._n = 0
        self._now: float | None = None
        self._wall: float | None = None
        self._keys: tuple[str, ...] | None = None
        self._n_diag = -1
        logger._ctrl = self
        logger.put(("controller", logger.clock(), logger.wall(), controller_info(inner), inner.snapshot()))

    def __getattr__(self, name: str) -> Any:
        # drone_id, kind, dt, law, restore(), ...: whatever the runtime reads goes to the real one.
        return getattr(self.inner, name)

    def set_time(self, now: float, wall: float | None = None) -> None:
        self._now, self._wall = now, wall

    def _times(self) -> tuple[float, float]:
        lg = self.logger
        now = self._now if self._now is not None else lg.clock()
        wall = self._wall if self._wall is not None else lg.wall()
        return now, wall

    def reset(self) -> None:
        self.inner.reset()
        self._n += 1
        now, wall = self._times()
        self.logger.put(("reset", self._n, now, wall))

    def snapshot(self) -> dict[str, Any]:
        return self.inner.snapshot()

    def take_snapshot(self, now: float, wall: float) -> None:
        """Control thread, between two calls: hand the logger the state a new segment starts from."""
        self.logger._rotate_requested = False
        self.logger.put(("snapshot", now, wall, self.inner.snapshot()))

    def step(self, own: tuple[Any, Any], neighbours: Mapping[int, tuple[Any, Any]], leader: tuple[Any, Any] | None,
             offsets: Mapping[int, Any]) -> Any:
        lg = self.logger
        now, wall = self._times()
        if lg.wants_snapshot():
            self.take_snapshot(now, wall)  # the state *before* this step starts the new segment
        cmd = self.inner.step(own, neighbours, leader, offsets)
        self._n += 1
        d = cmd.diagnostics
        keys = self._keys
        if keys is None or len(d) != self._n_diag:  # a law's diagnostics keys are fixed: look once
            keys = self._keys = tuple(k for k in ("phi", "d_hat", "s", "u_sw", "u_eq") if k in d)
            self._n_diag = len(d)
        # Outputs are copied (the vectorised laws reuse their arrays on the next step), as lists:
        # the per-drone path hands out lists, which np.concatenate would convert one by one (~15 µs
        # for 7, against ~4 µs for these copies). Inputs go by reference, uncopied: the runtime
        # builds new arrays and a new neighbour dict every tick and never writes into what it passed
        # (AgentCore.own_state, Slot.extrapolated); the writer thread flattens them. A caller that
        # reuses its input buffers must copy them first (replay --verify would show it).
        out = [_float_list(cmd.velocity), _float_list(cmd.xi), *(_float_list(d[k]) for k in keys)]
        lg.put(("step", self._n, now, wall, own, neighbours, leader, offsets, out, cmd.valid, cmd.saturated, keys))
        return cmd


# -- reading ----------------------------------------------------------------------------------
def read_records(path: str | Path) -> Iterator[dict[str, Any]]:
    """Records of one segment; a torn last line (crash mid-write) ends the segment quietly."""
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if not line.endswith("\n"):
                return  # the writer died mid-line
            try:
                yield json.loads(line)
            except json.JSONDecodeError:
                return


def segments(drone_dir: str | Path) -> list[Path]:
    return sorted(Path(drone_dir).glob(REPLAY_GLOB))


def drone_dirs(flight_dir: str | Path) -> dict[int, Path]:
    out: dict[int, Path] = {}
    for d in sorted(Path(flight_dir).glob("drone-*")):
        if d.is_dir() and d.name[6:].isdigit():
            out[int(d.name[6:])] = d
    return dict(sorted(out.items()))
