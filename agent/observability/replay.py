"""Replay of a flight folder FLIGHT_DIR/drone-<id>/replay-*.jsonl (agent/io/flight_log.py).

- `load_flight`: every drone's records, segments in order.
- `verify_drone`: re-run the drone's controller from its logged inputs (same reset/step sequence)
  and compare every logged output bit for bit (DroneController is deterministic).
- `build_recording`: all drones merged onto the "wall" timeline as one Rerun recording (the
  dashboard's entities and blueprint).
- `flight_arrays` / `write_report`: the error table and PNG plots, as the experiment CLI writes them.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.io.flight_log import decode_value, drone_dirs, read_records, segments

OUTPUT_FIELDS = ("v", "xi")


class ReplayError(RuntimeError):
    pass


@dataclass
class DroneLog:
    drone_id: int
    flight_id: str | None
    records: list[dict[str, Any]]
    segments: int

    def of(self, kind: str) -> list[dict[str, Any]]:
        return [r for r in self.records if r["k"] == kind]


def load_drone(drone_dir: str | Path) -> DroneLog:
    segs = segments(drone_dir)
    if not segs:
        raise ReplayError(f"{drone_dir}: no replay-*.jsonl segments")
    records: list[dict[str, Any]] = []
    flight_id, drone_id = None, None
    for s in segs:
        recs = list(read_records(s))
        if not recs or recs[0].get("k") != "header":
            raise ReplayError(f"{s}: does not start with a header")
        flight_id = flight_id or recs[0]["flight_id"]
        drone_id = recs[0]["drone_id"] if drone_id is None else drone_id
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
    return next(lg.flight_id for lg in logs.values() if lg.flight_id) or "flight"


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


def _build_controller(info: dict[str, Any]) -> Any:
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
    offsets: dict[int, np.ndarray] = {}
    broken = True  # nothing to verify until the controller is known
    last_n: int | None = None
    for r in lg.records:
        k = r["k"]
        if k == "header":
            offsets = {}  # each segment re-states its offsets in its first step
            if "controller" in r and (ctrl is None or broken):
                ctrl = _build_controller(r["controller"])
                if r.get("snapshot") is not None:
                    ctrl.restore(decode_value(r["snapshot"]))
                    res.restored += 1
                broken, last_n = False, None
        elif k == "controller":
            ctrl = _build_controller(r)
            ctrl.restore(decode_value(r["snapshot"]))
            broken, last_n = False, None
        elif k == "gap":
            broken = True
            res.notes.append(f"{r['dropped']} records dropped by the onboard queue")
        elif k in ("reset", "step"):
            if k == "step":
                res.steps += 1
                if "off" in r:
                    offsets = {int(i): np.array(d) for i, d in r["off"].items()}
            if last_n is not None and r["n"] != last_n + 1:
                broken = True
                res.notes.append(f"call {last_n + 1}..{r['n'] - 1} missing")
            last_n = r["n"]
            if broken or ctrl is None:
                res.unverifiable += k == "step"
                continue
            if k == "reset":
                ctrl.reset()
                res.resets += 1
                continue
            res.mismatches += _check_step(ctrl, r, offsets, res)
    if res.verified == 0 and not res.notes:
        res.notes.append("no verifiable step")
    return res


def _check_step(ctrl: Any, r: dict[str, Any], offsets: dict[int, np.ndarray], res: VerifyResult) -> int:
    own = np.array(r["own"])
    nbs = {int(j): (np.array(v[:3]), np.array(v[3:])) for j, v in r["nb"].items()}
    lead = None if r["leader"] is None else (np.array(r["leader"][:3]), np.array(r["leader"][3:]))
    cmd = ctrl.step((own[:3], own[3:]), nbs, lead, offsets)
    res.verified += 1
    pairs = [("velocity", cmd.velocity, r["v"]), ("xi", cmd.xi, r["xi"])]
    pairs += [(f"diag.{key}", cmd.diagnostics.get(key, np.array([])), v) for key, v in r["diag"].items()]
    bad = False
    for name, got, logged in pairs:
        d = _diff(np.asarray(got, float), np.asarray(logged, float))
        if d > 0:
            bad = True
            res.max_abs_diff = max(res.max_abs_diff, d)
            if res.first_mismatch is None:
                res.first_mismatch = f"call {r['n']} ({name}): |diff| {d:.3g}"
    if cmd.valid != r["valid"] or cmd.saturated != r["sat"]:
        bad = True
        if res.first_mismatch is None:
            res.first_mismatch = f"call {r['n']}: valid/saturated flags differ"
    return int(bad)


def verify_flight(flight_dir: str | Path) -> dict[int, VerifyResult]:
    return {i: verify_drone(lg) for i, lg in load_flight(flight_dir).items()}


# -- the merged recording -----------------------------------------------------------------------------
def merged_events(logs: dict[int, DroneLog]) -> list[tuple[float, int, int, dict[str, Any]]]:
    """(wall, drone, order, record) of every drone, sorted by wall time (ties keep log order)."""
    ev = []
    for i, lg in logs.items():
        for n, r in enumerate(lg.records):
            if "w" in r and r["k"] in ("tick", "step", "transition", "fault", "gap"):
                ev.append((float(r["w"]), i, n, r))
    ev.sort(key=lambda e: (e[0], e[1], e[2]))
    return ev


def formation_start_wall(logs: dict[int, DroneLog]) -> float | None:
    """Wall time of the leader's trajectory t = 0, from the leader samples any drone heard.

    Judged on each receiving drone's own clock (tick wall time minus trajectory time minus the
    sample's age), never on the leader's stamp: the leader's clock may be off from the drones'."""
    best = None
    for lg in logs.values():
        for r in lg.records:
            ld = r.get("leader") if r["k"] == "tick" else None
            if ld and ld["traj_t"] >= 0:
                t0 = r["w"] - ld["age"] - ld["traj_t"]
                best = t0 if best is None else min(best, t0)
                break
    return best


def graph_of(logs: dict[int, DroneLog]) -> dict[int, tuple[int, ...]]:
    out = {}
    for i, lg in logs.items():
        h = lg.records[0]
        out[i] = tuple(int(j) for j in h.get("neighbours", ()))
    return out


def feed_scene(scene: Any, logs: dict[int, DroneLog], frame_hz: float = 10.0) -> int:
    """Every record of every drone into a SwarmScene in wall-time order; returns the rows fed."""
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
        k = r["k"]
        if k == "tick":
            ld = r.get("leader")
            if ld is not None:
                # Stamped when this drone received it (its clock); a sample heard by several drones is
                # kept once (SwarmScene.leader drops samples not newer than the last).
                scene.leader(w - ld["age"], ld["p"], ld["q"])
            scene.drone_state(i, w, r["p"], r["q"], r["phase"])
            scene.timing(i, w, None if r["jitter"] is None else 1e3 * r["jitter"],
                         {int(j): 1e3 * a for j, a in r["nb_age"].items()})
        elif k == "step":
            if "off" in r and str(i) in r["off"]:
                scene.set_own_offset(i, r["off"][str(i)])
            scene.controller(i, w, r["v"], r["xi"], r["diag"])
        elif k == "transition":
            scene.text(w, f"drone {i}: {r['src']} -> {r['dst']} ({r['reason']})", "INFO")
        elif k == "fault":
            scene.text(w, f"drone {i}: FAULT {r['what']}: {r['detail']}", "ERROR")
        elif k == "gap":
            scene.text(w, f"drone {i}: {r['dropped']} log records dropped", "WARN")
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
    rec.send_blueprint(dashboard_blueprint())
    scene = SwarmScene(rec, graph=graph_of(logs))
    feed_scene(scene, logs)
    rec.flush()
    rec.disconnect()
    return out_rrd


# -- report ---------------------------------------------------------------------------------------
@dataclass
class FlightArrays:
    ids: tuple[int, ...]
    t: np.ndarray
    """formation time (s), 0 = leader trajectory start"""
    positions: np.ndarray
    """(N, n, 3)"""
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
    ticks = {i: logs[i].of("tick") for i in ids}
    steps = {i: logs[i].of("step") for i in ids}
    heard = sorted({(ld["seq"], r["w"] - ld["age"], tuple(ld["p"])) for i in ids for r in ticks[i]
                    if (ld := r.get("leader"))})
    # One entry per leader sample (by sequence number), at its earliest receipt.
    first: dict[int, tuple[float, tuple[float, ...]]] = {}
    for seq, w, p in heard:
        if seq not in first or w < first[seq][0]:
            first[seq] = (w, p)
    lead = sorted(first.values())
    if not lead:
        raise ReplayError("no leader samples in the logs")
    end = min(max(r["w"] for r in ticks[i]) for i in ids if ticks[i])
    if dt is None:
        h = logs[ids[0]].records[0]
        dt = float(h.get("controller", {}).get("dt", 0.02)) if "controller" in h else 0.02
        ctrl = logs[ids[0]].of("controller")
        if ctrl:
            dt = float(ctrl[0]["dt"])
    tw = np.arange(t0, end, dt)
    if tw.size < 2:
        raise ReplayError("the flight log ends before the formation started")
    lt = np.array([x[0] for x in lead])
    leader = _interp(tw, lt, np.array([x[1] for x in lead]))
    pos, off, phi, dh = [], [], [], []
    for i in ids:
        w = np.array([r["w"] for r in ticks[i]])
        pos.append(_interp(tw, w, np.array([r["p"] for r in ticks[i]])))
        sw = np.array([r["w"] for r in steps[i]]) if steps[i] else np.array([t0])
        cur = np.zeros(3)
        offs = []
        for r in steps[i]:
            if "off" in r and str(i) in r["off"]:
                cur = np.array(r["off"][str(i)])
            offs.append(cur)
        off.append(_hold(tw, sw, np.array(offs)) if offs else np.zeros((tw.size, 3)))
        if steps[i] and "phi" in steps[i][0]["diag"]:
            phi.append(_hold(tw, sw, np.array([r["diag"]["phi"] for r in steps[i]])))
            dh.append(_hold(tw, sw, np.array([r["diag"]["d_hat"] for r in steps[i]])))
    from sitl.metrics import formation_error

    P, D = np.stack(pos, axis=1), np.stack(off, axis=1)
    err = formation_error(P, leader, D)
    have_est = len(phi) == len(ids)
    return FlightArrays(ids, tw - t0, P, leader, D, np.stack(phi, axis=1) if have_est else None,
                        np.stack(dh, axis=1) if have_est else None, err, t0)


def write_report(flight_dir: str | Path, out_dir: str | Path | None = None,
                 scenario: Any = None) -> dict[str, Any]:
    """metrics.json, report.md (error table) and error/trajectories/estimates PNGs into out_dir."""
    from sitl.metrics import ERROR_TIMES_S, flight_metrics
    from sitl.report import error_row, markdown_table, plot_error, plot_estimates, plot_trajectories

    flight_dir = Path(flight_dir)
    out = Path(out_dir) if out_dir is not None else flight_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    logs = load_flight(flight_dir)
    fid = flight_id_of(logs)
    fa = flight_arrays(logs)
    events: list[float] = []
    changes: list[float] = []
    gusts: list[float] = []
    if scenario is not None:
        events = list(scenario.event_times())
        changes = [c.t_s for c in scenario.formation_changes]
        gusts = [g.t_s for g in scenario.wind.all_gusts()]
    m = flight_metrics(fa.t, fa.error[None], [0], events, changes, gusts, float(fa.t[-1]))
    m["flight_id"] = fid
    m["drones"] = list(fa.ids)
    m["duration_s"] = float(fa.t[-1])
    (out / "metrics.json").write_text(json.dumps(m, indent=2))
    plot_error(out / "error.png", fa.t, {fid: fa.error}, f"formation error, {fid}", events=events)
    plot_trajectories(out / "trajectories.png", fa.positions, fa.leader, fa.offsets, fa.ids, f"trajectories, {fid}")
    if fa.phi is not None and fa.d_hat is not None:
        plot_estimates(out / "estimates.png", fa.t, fa.phi, fa.d_hat, fa.ids, f"estimates, {fid}")
    table = markdown_table(["flight", *[f"t={t} s" for t in ERROR_TIMES_S]], [[fid, *error_row(m)]])
    md = [f"# Flight {fid}", "", f"{len(fa.ids)} drones, {fa.t[-1]:.1f} s of formation flight.", "",
          "Formation error (m):", "", table, "",
          f"settle time: {m['settle_time_s']} s, steady error: {m['steady_error_m']}, diverged: {m['diverged']}", "",
          "![error](error.png)", "", "![trajectories](trajectories.png)", ""]
    if fa.phi is not None:
        md += ["![estimates](estimates.png)", ""]
    (out / "report.md").write_text("\n".join(md))
    m["report_dir"] = str(out)
    m["table"] = table
    return m


# -- screenshot -------------------------------------------------------------------------------------
def screenshot(rrd: str | Path, png: str | Path, timeout_s: float = 60.0, settle_s: float = 2.0) -> Path:
    """Render an .rrd with its blueprint in a headless viewer (Mesa's CPU Vulkan driver), 1920x1080.

    Not `rerun --screenshot-to`: that shoots as soon as the first frame is painted, while the plots
    are still loading (empty axes). The viewer's control API lets us wait until the load finished,
    put the time cursor on the newest data, let a few frames paint, then save."""
    import sys
    import time

    from rerun.experimental import ViewerClient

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
        viewer.set_time("wall", play_state="following")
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
