"""Rerun helpers shared by the onboard flight log, the live dashboard and replay.

One entity layout for every source, so an onboard .rrd, the live dashboard and a replayed flight
open with the same blueprint (agent/observability/blueprint.py) and land on the same timeline:

    world                          ViewCoordinates FRD (NED: x north, y east, z down), static
    world/leader                   Points3D, the virtual leader
    world/drones/<id>              Points3D, each drone's position (labelled with its id)
    world/slots/<id>               Points3D, desired slot p0 + d_i
    world/trails/<id>              LineStrips3D, the last TRAIL_S seconds of drone <id>
    world/trails/leader            LineStrips3D, the leader's trail
    world/links                    LineStrips3D, one segment per fresh link j -> i (communication graph)
    series/<metric>/<id>           Scalars: formation_error, velocity (3), command (3), xi (6), phi (6),
                                   d_hat (6), s (6), u_sw (6), jitter_ms, phase
    series/link_age_ms/<id>/<j>    Scalars, age of neighbour j's state as drone <id> used it
    log                            TextLog: state transitions and faults of every drone

Timeline: "wall" (a timestamp, sender wall-clock seconds). Every drone stamps with its own wall
clock (NTP/GPS-disciplined in the field), the only clock that the agents, the leader and the ground
station share; monotonic clocks are per machine.

Logging goes through `ColumnBuffer`: rows are collected in plain lists and sent with one
`send_columns` per entity per flush, because one `rr.log` call costs ~150 µs (library-facts.md) and
a 9-drone swarm at 50 Hz is ~450 state samples a second.

Rerun is optional on the drones: this module imports it only inside functions.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

APP_ID = "ddsmc"
TIMELINE = "wall"
TRAIL_S = 10.0

VECTOR_NAMES: dict[str, list[str]] = {
    "velocity": ["n", "e", "d"],
    "command": ["n", "e", "d"],
    "xi": ["p_n", "p_e", "p_d", "q_n", "q_e", "q_d"],
    "phi": ["p_n", "p_e", "p_d", "q_n", "q_e", "q_d"],
    "d_hat": ["p_n", "p_e", "p_d", "q_n", "q_e", "q_d"],
    "s": ["p_n", "p_e", "p_d", "q_n", "q_e", "q_d"],
    "u_sw": ["p_n", "p_e", "p_d", "q_n", "q_e", "q_d"],
}

# tab10: the same colour for a drone in the 3D view and in every plot.
_PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
            (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
LEADER_COLOR = (20, 20, 20)


def drone_color(drone_id: int) -> tuple[int, int, int]:
    return _PALETTE[(drone_id - 1) % len(_PALETTE)]


def file_sink(path: str | Path, footer: bool = False) -> Any:
    """A FileSink for a long-running writer: without the footer by default.

    The footer (rerun-sdk 0.41) is an index of every chunk written, which the sink keeps in memory
    until the file is closed: ~285 B per chunk, measured, i.e. +0.5 MB/min for one drone's onboard
    log (26 chunks a second) and the cause of the 30 min soak's memory growth (docs/decisions/0030).
    A footer-less file reads by scanning, exactly like the file of a writer that was killed (which
    never gets a footer either); short-lived writers (replay) may keep it for faster opening."""
    import rerun as rr

    return rr.FileSink(str(path), write_footer=footer)


def new_stream(recording_id: str, path: str | Path | None = None) -> Any:
    """A RecordingStream for one flight (recording_id = flight id), optionally into a file (no footer)."""
    import rerun as rr

    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    if path is not None:
        rec.set_sinks(file_sink(path))
    return rec


def log_static_world(rec: Any) -> None:
    import rerun as rr

    rec.log("world", rr.ViewCoordinates.FRD, static=True)
    rec.log("world/leader", rr.Points3D.from_fields(colors=[LEADER_COLOR], radii=[0.5], labels=["leader"]),
            static=True)
    rec.log("world/trails/leader", rr.LineStrips3D.from_fields(colors=[LEADER_COLOR], radii=[0.05]), static=True)
    rec.log("world/links", rr.LineStrips3D.from_fields(colors=[(120, 120, 120)], radii=[0.04]), static=True)


def log_static_drone(rec: Any, drone_id: int, neighbours: Iterable[int] = ()) -> None:
    """Colours, labels and series names of one drone (static: they never change)."""
    import rerun as rr

    c = drone_color(drone_id)
    rec.log(f"world/drones/{drone_id}", rr.Points3D.from_fields(colors=[c], radii=[0.35], labels=[str(drone_id)],
                                                                show_labels=True), static=True)
    rec.log(f"world/slots/{drone_id}", rr.Points3D.from_fields(colors=[(*c, 110)], radii=[0.2]), static=True)
    rec.log(f"world/trails/{drone_id}", rr.LineStrips3D.from_fields(colors=[c], radii=[0.04]), static=True)
    for metric in ("formation_error", "jitter_ms", "phase"):
        rec.log(f"series/{metric}/{drone_id}", rr.SeriesLines(colors=[c], names=[f"drone {drone_id}"]), static=True)
    for metric, names in VECTOR_NAMES.items():
        rec.log(f"series/{metric}/{drone_id}",
                rr.SeriesLines(colors=[c] * len(names), names=[f"{drone_id} {n}" for n in names]), static=True)
    for j in neighbours:
        rec.log(f"series/link_age_ms/{drone_id}/{j}",
                rr.SeriesLines(colors=[drone_color(j)], names=[f"{j}->{drone_id}"]), static=True)


class ColumnBuffer:
    """Rows collected per entity, sent as columns on `flush()` (cheap per row, one call per entity)."""

    def __init__(self, rec: Any, timeline: str = TIMELINE) -> None:
        self.rec = rec
        self.timeline = timeline
        self._scalars: dict[str, tuple[list[float], list[Sequence[float]]]] = defaultdict(lambda: ([], []))
        self._points: dict[str, tuple[list[float], list[Sequence[float] | np.ndarray]]] = defaultdict(lambda: ([], []))
        self._strips: dict[str, tuple[list[float], list[list[np.ndarray]]]] = defaultdict(lambda: ([], []))
        self._text: dict[str, tuple[list[float], list[str], list[str]]] = defaultdict(lambda: ([], [], []))
        self.rows = 0

    def __len__(self) -> int:
        return self.rows

    def scalars(self, path: str, t: float, values: float | Sequence[float]) -> None:
        ts, vs = self._scalars[path]
        ts.append(t)
        vs.append([float(v) for v in values] if isinstance(values, Sequence | np.ndarray) else [float(values)])
        self.rows += 1

    def point(self, path: str, t: float, position: Sequence[float] | np.ndarray) -> None:
        ts, ps = self._points[path]
        ts.append(t)
        ps.append(position)
        self.rows += 1

    def strips(self, path: str, t: float, strips: list[np.ndarray]) -> None:
        """One row holding several line strips (each an (k, 3) array); an empty list clears the entity."""
        ts, ss = self._strips[path]
        ts.append(t)
        ss.append(strips)
        self.rows += 1

    def text(self, path: str, t: float, text: str, level: str = "INFO") -> None:
        ts, xs, ls = self._text[path]
        ts.append(t)
        xs.append(text)
        ls.append(level)
        self.rows += 1

    def flush(self, between: Callable[[], None] | None = None) -> None:
        """Send every buffered row; `between()` runs after each entity (the onboard writer yields the
        GIL there so the control thread is never held up for a whole flush)."""
        import rerun as rr

        pause = between or (lambda: None)

        def index(ts: list[float]) -> list[Any]:
            return [rr.TimeColumn(self.timeline, timestamp=np.asarray(ts, float))]

        for path, (ts, vs) in self._scalars.items():
            widths = {len(v) for v in vs}
            if len(widths) == 1:
                self.rec.send_columns(path, indexes=index(ts), columns=rr.Scalars.columns(scalars=np.asarray(vs)))
            else:  # a width change (e.g. a neighbour set that changed): one call per row keeps it simple
                for t, v in zip(ts, vs, strict=True):
                    self.rec.send_columns(path, indexes=index([t]), columns=rr.Scalars.columns(scalars=np.asarray([v])))
            pause()
        for path, (ts, ps) in self._points.items():
            cols = rr.Points3D.columns(positions=np.asarray(ps, float).reshape(-1, 3)).partition([1] * len(ts))
            self.rec.send_columns(path, indexes=index(ts), columns=cols)
            pause()
        for path, (ts, ss) in self._strips.items():
            flat = [np.asarray(s, float).reshape(-1, 3) for row in ss for s in row]
            cols = rr.LineStrips3D.columns(strips=flat).partition([len(row) for row in ss])
            self.rec.send_columns(path, indexes=index(ts), columns=cols)
            pause()
        for path, (ts, xs, ls) in self._text.items():
            self.rec.send_columns(path, indexes=index(ts), columns=rr.TextLog.columns(text=xs, level=ls))
            pause()
        self._scalars.clear()
        self._points.clear()
        self._strips.clear()
        self._text.clear()
        self.rows = 0


# -- reading .rrd back (tests, tools) ----------------------------------------------------------------
def read_rrd(path: str | Path) -> dict[str, dict[str, list[Any]]]:
    """{entity path: {column name: values concatenated over chunks}} for every recording in the file.

    Rows of one entity come back in chunk order, which is not necessarily time order: sort by the
    "wall" column when order matters."""
    import warnings

    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    with warnings.catch_warnings():
        # A file whose writer was killed has no footer; the reader falls back to a scan (what we want).
        warnings.simplefilter("ignore")
        chunks = RrdReader(str(path)).stream().to_chunks()
    import pyarrow as pa

    for c in chunks:
        batch = c.to_record_batch()
        for name, col in zip(batch.schema.names, batch.columns, strict=True):
            if name == "rerun.controls.RowId":
                continue
            if pa.types.is_timestamp(col.type) or pa.types.is_duration(col.type):
                col = col.cast(pa.int64())  # nanoseconds: datetime would round to µs (or refuse)
            out[str(c.entity_path)][name].extend(col.to_pylist())
    return {k: dict(v) for k, v in out.items()}


def recording_ids(path: str | Path) -> list[str]:
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [s.recording_id for s in RrdReader(str(path)).recordings()]


def series(entities: dict[str, dict[str, list[Any]]], path: str) -> tuple[np.ndarray, np.ndarray]:
    """(wall seconds (N,), scalars (N, k)) of one series entity, sorted by time."""
    cols = entities[path]
    t = np.array([_seconds(x) for x in cols[TIMELINE]])
    v = np.array(cols["Scalars:scalars"], float)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _seconds(ns: int) -> float:
    return float(ns) * 1e-9
