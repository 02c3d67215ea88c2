"""Replay of a flight folder FLIGHT_DIR/drone-<id>/replay-*.jsonl (agent/io/log_format.py).

- `load_flight`: every drone's typed records, segments in order.
- `verify_drone`: re-run the drone's controller from its logged inputs (the same reset/step sequence)
  and compare every logged output with the recomputed one, field by field and bit for bit
  (DroneController is deterministic).
- `build_recording`: all drones merged onto the "wall" timeline as one Rerun recording, drawn as on
  board and on the dashboard (agent/observability/scene.py, draw_tick).
- `flight_arrays`: the flight as arrays (formation time, positions, leader, offsets, estimates,
  formation error) for reports (sitl/flight_report.py).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.formation import formation_error
from agent.io.log_format import (
    FaultRecord,
    GapRecord,
    LogFormatError,
    LogRecord,
    SegmentHeader,
    decode_value,
    drone_dirs,
    read_records,
    segments,
)
from agent.records.tick import ControlOutput, ControlStep, TickRecord
from agent.runtime.types import Phase


class ReplayError(RuntimeError):
    pass


@dataclass
class DroneLog:
    drone_id: int
    flight_id: str | None
    records: list[LogRecord]
    segments: int

    @property
    def ticks(self) -> list[TickRecord]:
        return [r for r in self.records if isinstance(r, TickRecord)]

    @property
    def header(self) -> SegmentHeader:
        h = self.records[0]
        assert isinstance(h, SegmentHeader)
        return h


def load_drone(drone_dir: str | Path) -> DroneLog:
    segs = segments(drone_dir)
    if not segs:
        raise ReplayError(f"{drone_dir}: no replay-*.jsonl segments")
    records: list[LogRecord] = []
    flight_id, drone_id = None, None
    for s in segs:
        try:
            recs = list(read_records(s))
        except LogFormatError as exc:
            raise ReplayError(str(exc)) from None
        if not recs or not isinstance(recs[0], SegmentHeader):
            raise ReplayError(f"{s}: does not start with a header")
        flight_id = flight_id or recs[0].flight_id
        drone_id = recs[0].drone_id if drone_id is None else drone_id
        records.extend(recs)
    assert drone_id is not None
    return DroneLog(int(drone_id), flight_id, records, len(segs))


def load_flight(flight_dir: str | Path) -> dict[int, DroneLog]:
    dirs = drone_dirs(flight_dir)
    if not dirs:
        raise ReplayError(f"{flight_dir}: no drone-<id> folders")
    logs = {i: load_drone(d) for i, d in dirs.items()}
    ids = {lg.flight_id for lg in logs.values()}
    if len(ids) > 1:
        warnings.warn(f"{flight_dir}: drones disagree on the flight id: {sorted(map(str, ids))}", stacklevel=2)
    return logs


def flight_id_of(logs: dict[int, DroneLog]) -> str:
    return next((lg.flight_id for lg in logs.values() if lg.flight_id), None) or "flight"


# -- verify ---------------------------------------------------------------------------------------
@dataclass
class VerifyResult:
    drone_id: int
    steps: int = 0
    verified: int = 0
    resets: int = 0
    mismatches: int = 0
    max_abs_diff: float = 0.0
    first_mismatch: str | None = None
    unverifiable: int = 0
    """Steps after a gap (dropped records, missing segment) until the next segment snapshot."""
    restored: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.mismatches == 0 and self.verified > 0


def _build_controller(info: Any) -> Any:
    from agent.control.drone import DroneController
    from agent.control.law import CommandLimits

    return DroneController(int(info["drone_id"]), info["kind"], decode_value(info["gains"]), float(info["dt"]),
                           CommandLimits(*info["limits"]))


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    """0.0 when bit-equal (NaN == NaN), else the largest absolute difference (inf for a NaN mismatch)."""
    if a.shape != b.shape:
        return math.inf
    num = ~(np.isnan(a) | np.isnan(b))
    # Bit-equal for numbers (incl. the sign of zero); NaN == NaN whatever its sign (JSON has one NaN).
    if np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a[num]), np.signbit(b[num])):
        return 0.0
    d = np.abs(a - b)
    d[np.isnan(a) != np.isnan(b)] = math.inf
    d[np.isnan(d)] = 0.0
    return float(d.max()) if float(d.max()) > 0 else 5e-324  # sign of zero differs: still not bit-equal


def verify_drone(lg: DroneLog) -> VerifyResult:
    res = VerifyResult(lg.drone_id)
    ctrl: Any = None
    broken = True  # nothing to verify until the controller is known
    last_n: int | None = None
    for r in lg.records:
        if isinstance(r, SegmentHeader):
            if ctrl is None or broken:
                ctrl = _build_controller(r.controller)
                ctrl.restore(decode_value(dict(r.snapshot)))
                res.restored += 1
                broken, last_n = False, None
        elif isinstance(r, GapRecord):
            broken = True
            res.notes.append(f"{r.dropped} records dropped by the onboard queue")
        elif isinstance(r, TickRecord) and r.control is not None:
            step = r.control
            res.steps += 1
            if last_n is not None and step.n != last_n + 1:
                broken = True
                res.notes.append(f"step {last_n + 1}..{step.n - 1} missing")
            last_n = step.n
            if broken or ctrl is None:
                res.unverifiable += 1
                continue
            if step.reset:
                ctrl.reset()
                res.resets += 1
            res.mismatches += _check_step(ctrl, step, res)
    if res.verified == 0 and not res.notes:
        res.notes.append("no verifiable step")
    return res


def _outputs(out: ControlOutput) -> dict[str, Any]:
    """Every output value by field name (diagnostics.<name> for the law's internals)."""
    values = {f.name: getattr(out, f.name) for f in dataclasses.fields(out) if f.name != "diagnostics"}
    values |= {f"diagnostics.{f.name}": getattr(out.diagnostics, f.name) for f in dataclasses.fields(out.diagnostics)}
    return values


def _check_step(ctrl: Any, step: ControlStep, res: VerifyResult) -> int:
    from agent.runtime.tick_values import control_output

    inp = step.inputs
    own = (np.array(inp.own[0]), np.array(inp.own[1]))
    nbs = {j: (np.array(p), np.array(q)) for j, (p, q) in inp.neighbours.items()}
    lead = None if inp.leader is None else (np.array(inp.leader[0]), np.array(inp.leader[1]))
    offsets = {i: np.array(d) for i, d in inp.offsets.items()}
    got = _outputs(control_output(ctrl.step(own, nbs, lead, offsets)))
    res.verified += 1
    bad = False
    for name, logged in _outputs(step.output).items():
        mine = got[name]
        if isinstance(logged, bool) or logged is None or mine is None:
            if mine != logged:
                bad = True
                res.first_mismatch = res.first_mismatch or f"step {step.n} ({name}): {mine} != {logged}"
            continue
        d = _diff(np.asarray(mine, float), np.asarray(logged, float))
        if d > 0:
            bad = True
            res.max_abs_diff = max(res.max_abs_diff, d)
            res.first_mismatch = res.first_mismatch or f"step {step.n} ({name}): |diff| {d:.3g}"
    return int(bad)


def verify_flight(flight_dir: str | Path) -> dict[int, VerifyResult]:
    return {i: verify_drone(lg) for i, lg in load_flight(flight_dir).items()}


# -- the merged recording -----------------------------------------------------------------------------
def merged_events(logs: dict[int, DroneLog]) -> list[tuple[float, int, int, TickRecord | FaultRecord | GapRecord]]:
    """(wall, drone, order, record) of every drone, sorted by wall time (ties keep log order)."""
    ev: list[tuple[float, int, int, TickRecord | FaultRecord | GapRecord]] = []
    for i, lg in logs.items():
        for n, r in enumerate(lg.records):
            if isinstance(r, TickRecord | FaultRecord | GapRecord):
                ev.append((r.wall, i, n, r))
    ev.sort(key=lambda e: (e[0], e[1], e[2]))
    return ev


def formation_start_wall(logs: dict[int, DroneLog]) -> float | None:
    """Wall time of the leader's trajectory t = 0, from the leader samples any drone heard.

    Judged on each receiving drone's own clock (tick wall time minus trajectory time minus the
    sample's age), never on the leader's stamp: the leader's clock may be off from the drones'."""
    best = None
    for lg in logs.values():
        for r in lg.ticks:
            ld = r.leader
            if ld is not None and ld.trajectory_t is not None and ld.trajectory_t >= 0:
                t0 = r.wall - ld.age_s - ld.trajectory_t
                best = t0 if best is None else min(best, t0)
                break
    return best


FRAME_PAD_S = 2.0
"""Seconds of context either side of the formation phase in a replay's view."""


def formation_window(logs: dict[int, DroneLog]) -> tuple[float, float] | None:
    """Wall-clock span (padded) in which any drone flew in FORMATION; None if none did."""
    walls = [r.wall for lg in logs.values() for r in lg.ticks if r.phase is Phase.FORMATION]
    if not walls:
        return None
    return min(walls) - FRAME_PAD_S, max(walls) + FRAME_PAD_S


def graph_of(logs: dict[int, DroneLog]) -> dict[int, tuple[int, ...]]:
    return {i: tuple(lg.header.neighbours) for i, lg in logs.items()}


def feed_scene(scene: Any, logs: dict[int, DroneLog], frame_hz: float = 10.0) -> int:
    """Every record of every drone into a SwarmScene in wall-time order; returns the rows fed."""
    from agent.observability.scene import draw_tick

    next_frame = None
    rows = 0
    for w, i, _, r in merged_events(logs):
        if next_frame is None:
            next_frame = w
        while w >= next_frame:
            scene.frame(next_frame)
            next_frame += 1.0 / frame_hz
            if len(scene.buf) > 20000:
                scene.flush()
        if isinstance(r, TickRecord):
            draw_tick(scene, r)
        elif isinstance(r, FaultRecord):
            scene.text(w, f"drone {i}: FAULT {r.what}: {r.detail}", "ERROR")
        else:
            scene.text(w, f"drone {i}: {r.dropped} log records dropped", "WARN")
        rows += 1
    if next_frame is not None:
        scene.frame(next_frame)
    scene.flush()
    return rows


def build_recording(flight_dir: str | Path, out_rrd: str | Path, spawn: bool = False) -> Path:
    """One .rrd with every drone's log merged (recording_id = flight id) and the dashboard blueprint."""
    import rerun as rr

    from agent.observability.blueprint import dashboard_blueprint
    from agent.observability.rrd import new_stream
    from agent.observability.scene import SwarmScene

    logs = load_flight(flight_dir)
    rec = new_stream(flight_id_of(logs))
    out_rrd = Path(out_rrd)
    out_rrd.parent.mkdir(parents=True, exist_ok=True)
    sinks: list[Any] = [rr.FileSink(str(out_rrd))]
    if spawn:
        port = _free_port()
        rec.spawn(port=port, connect=False)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
    rec.set_sinks(*sinks)  # one stream, both sinks: spawn() alone would replace the file sink
    window = formation_window(logs)
    rec.send_blueprint(dashboard_blueprint(window=window))
    scene = SwarmScene(rec, graph=graph_of(logs))
    feed_scene(scene, logs)
    if window is not None:  # the phase on the timeline: two swarm-level entries the time panel marks
        scene.text(window[0] + FRAME_PAD_S, "swarm: formation phase begins")
        scene.text(window[1] - FRAME_PAD_S, "swarm: formation phase ends")
        scene.flush()
    rec.flush()
    rec.disconnect()
    return out_rrd


# -- the flight as arrays --------------------------------------------------------------------------
@dataclass
class FlightArrays:
    ids: tuple[int, ...]
    t: np.ndarray
    """formation time (s), 0 = leader trajectory start"""
    positions: np.ndarray
    """(N, n, 3), what each drone reported"""
    leader: np.ndarray
    """(N, 3)"""
    offsets: np.ndarray
    """(N, n, 3)"""
    phi: np.ndarray | None
    d_hat: np.ndarray | None
    error: np.ndarray
    t0_wall: float


def _interp(tq: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, float).reshape(len(t), -1)
    return np.stack([np.interp(tq, t, v[:, k]) for k in range(v.shape[1])], axis=-1)


def _hold(tq: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    idx = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 1)
    return np.asarray(v)[idx]


def flight_arrays(logs: dict[int, DroneLog], dt: float | None = None) -> FlightArrays:
    t0 = formation_start_wall(logs)
    if t0 is None:
        raise ReplayError("no drone heard the leader's trajectory start: no formation flight to report")
    ids = tuple(sorted(logs))
    ticks = {i: logs[i].ticks for i in ids}
    steps = {i: [r for r in ticks[i] if r.control is not None] for i in ids}
    # One entry per leader sample (by sequence number), at its earliest receipt on any drone's clock.
    first: dict[int, tuple[float, tuple[float, ...]]] = {}
    for i in ids:
        for r in ticks[i]:
            ld = r.leader
            if ld is not None:
                w = r.wall - ld.age_s
                if ld.seq not in first or w < first[ld.seq][0]:
                    first[ld.seq] = (w, ld.position)
    lead = sorted(first.values())
    if not lead:
        raise ReplayError("no leader samples in the logs")
    end = min(ticks[i][-1].wall for i in ids if ticks[i])
    if dt is None:
        dt = float(logs[ids[0]].header.controller.get("dt", 0.02))
    tw = np.arange(t0, end, dt)
    if tw.size < 2:
        raise ReplayError("the flight log ends before the formation started")
    leader = _interp(tw, np.array([x[0] for x in lead]), np.array([x[1] for x in lead]))
    pos, off, phi, dh = [], [], [], []
    for i in ids:
        pos.append(_interp(tw, np.array([r.wall for r in ticks[i]]), np.array([r.report[0] for r in ticks[i]])))
        sw = np.array([r.wall for r in steps[i]]) if steps[i] else np.array([t0])
        offs = [np.array(r.control.inputs.offsets.get(i, (0.0, 0.0, 0.0))) for r in steps[i] if r.control]
        off.append(_hold(tw, sw, np.array(offs)) if offs else np.zeros((tw.size, 3)))
        diags = [r.control.output.diagnostics for r in steps[i] if r.control]
        if diags and all(d.phi is not None and d.d_hat is not None for d in diags):
            phi.append(_hold(tw, sw, np.array([d.phi for d in diags])))
            dh.append(_hold(tw, sw, np.array([d.d_hat for d in diags])))
    P, D = np.stack(pos, axis=1), np.stack(off, axis=1)
    err = formation_error(P, leader, D)
    have_est = len(phi) == len(ids)
    return FlightArrays(ids, tw - t0, P, leader, D, np.stack(phi, axis=1) if have_est else None,
                        np.stack(dh, axis=1) if have_est else None, err, t0)


# -- screenshot -------------------------------------------------------------------------------------
VULKAN_ICD_DIRS: tuple[Path, ...] = (Path("/usr/share/vulkan/icd.d"), Path("/etc/vulkan/icd.d"),
                                     Path("/usr/local/share/vulkan/icd.d"))
"""Where the Vulkan loader finds drivers (ICD manifests); Debian's mesa-vulkan-drivers puts lvp (CPU) here."""
MISSING_RENDERER = ("no Vulkan driver to render with (no ICD manifest in /usr/share/vulkan/icd.d): install "
                    "Debian's mesa-vulkan-drivers (sudo apt-get install mesa-vulkan-drivers) or a GPU driver")


def vulkan_drivers() -> list[Path]:
    """The Vulkan drivers' manifests installed on this machine."""
    return sorted(p for d in VULKAN_ICD_DIRS if d.is_dir() for p in d.glob("*.json"))


def screenshot(rrd: str | Path, png: str | Path, timeout_s: float = 60.0, settle_s: float = 2.0,
               at: float | None = None) -> Path:
    """Render an .rrd with its blueprint in a headless viewer (Mesa's CPU Vulkan driver), 1920x1080.

    Not `rerun --screenshot-to`: that shoots as soon as the first frame is painted, while the plots
    are still loading (empty axes). The viewer's control API lets us wait until the load finished,
    put the time cursor on the newest data, let a few frames paint, then save."""
    import sys
    import time

    from rerun.experimental import ViewerClient

    if not vulkan_drivers():
        # Without one the viewer dies with a Rust panic and a stack trace ("Failed to get render context").
        raise ReplayError(MISSING_RENDERER)
    exe = Path(sys.executable).with_name("rerun")
    png = Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    if png.exists():
        png.unlink()
    try:
        # An explicit free port: the default 9876 may be a running viewer (we would draw into it).
        viewer = ViewerClient.spawn(headless=True, port=_free_port(), hide_welcome_screen=True,
                                    executable_path=str(exe) if exe.exists() else None, detach_process=False)
    except Exception as exc:
        raise ReplayError(f"cannot start a headless rerun viewer ({exc}); is mesa-vulkan-drivers installed?") from exc
    try:
        viewer.open(str(Path(rrd).resolve()))
        deadline = time.monotonic() + timeout_s
        while viewer.get_state().loading:
            if time.monotonic() > deadline:
                raise ReplayError(f"{rrd}: still loading after {timeout_s:.0f} s")
            time.sleep(0.2)
        if at is None:
            viewer.set_time("wall", play_state="following")
        else:  # the end of the formation phase: the 3D view shows the formation, not the landed drones
            viewer.set_time("wall", timestamp=at, play_state="paused")
        time.sleep(settle_s)
        viewer.save_screenshot(str(png))
    finally:
        viewer.quit()
    if not png.exists():
        raise ReplayError(f"the viewer did not write {png}")
    return png


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
