"""The swarm as the dashboard shows it, fed sample by sample: live from Zenoh (the dashboard), one
drone's tick records on board (its .rrd), or every drone's logged records merged (replay).

Pure bookkeeping (latest positions, trails, leader, offsets, link ages) plus a ColumnBuffer; the
caller decides the clock: `frame(w)` draws trails and the communication graph for wall time w
(call it at ~10 Hz; trails and graph lines are whole shapes, re-sent each frame), `flush()` sends.
`draw_tick(scene, record)` is how a tick record looks, the same on board and in replay. A drone's
formation error is agent/formation.py's, as everywhere.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from agent.formation import formation_error
from agent.observability.rrd import TRAIL_S, ColumnBuffer, log_static_drone, log_static_world
from agent.records.tick import TickRecord
from agent.runtime.types import Phase

LINK_TIMEOUT_S = 0.5
"""A link older than this is drawn as gone (the agents' own neighbour timeout)."""


class SwarmScene:
    def __init__(self, rec: Any, trail_s: float = TRAIL_S, link_timeout_s: float = LINK_TIMEOUT_S,
                 graph: Mapping[int, Iterable[int]] | None = None, trail_hz: float = 5.0) -> None:
        self.rec = rec
        self.buf = ColumnBuffer(rec)
        self.trail_s = trail_s
        self.link_timeout_s = link_timeout_s
        self.graph = {i: tuple(js) for i, js in (graph or {}).items()}
        self.trail_period = 1.0 / trail_hz
        self.pos: dict[int, tuple[float, np.ndarray]] = {}
        self.trails: dict[int, deque[tuple[float, np.ndarray]]] = {}
        self.leader_state: tuple[float, np.ndarray, np.ndarray] | None = None
        self.leader_trail: deque[tuple[float, np.ndarray]] = deque()
        self.offsets: dict[int, np.ndarray] = {}
        self.own_offsets: dict[int, np.ndarray] = {}
        """What each drone itself uses as its offset (from its log); wins over the swarm command."""
        self.links: dict[int, dict[int, tuple[float, float]]] = {}
        """links[i][j] = (wall time of the report, age s) for drone i hearing j."""
        self.phases: dict[int, str] = {}
        log_static_world(rec)

    # -- inputs ----------------------------------------------------------------------------------
    def _known(self, i: int) -> None:
        if i not in self.trails:
            self.trails[i] = deque()
            log_static_drone(self.rec, i, self.graph.get(i, ()))

    def set_offsets(self, offsets: Mapping[int, Sequence[float]]) -> None:
        self.offsets = {int(i): np.asarray(d, float) for i, d in offsets.items()}

    def set_own_offset(self, i: int, d: Sequence[float]) -> None:
        self.own_offsets[i] = np.asarray(d, float)

    def offset_of(self, i: int) -> np.ndarray | None:
        return self.own_offsets.get(i, self.offsets.get(i))

    def leader(self, w: float, p: Sequence[float], q: Sequence[float]) -> None:
        if self.leader_state is not None and w <= self.leader_state[0]:
            return  # several drones relay the same leader sample in replay: keep one
        pa = np.asarray(p, float)
        self.leader_state = (w, pa, np.asarray(q, float))
        self.buf.point("world/leader", w, pa)
        _push_trail(self.leader_trail, w, pa, self.trail_s, self.trail_period)

    def leader_at(self, w: float) -> np.ndarray | None:
        if self.leader_state is None:
            return None
        lw, p, q = self.leader_state
        return p + q * max(0.0, w - lw)

    def drone_state(self, i: int, w: float, p: Sequence[float], q: Sequence[float],
                    phase: str | None = None) -> float | None:
        """Draw a drone's state; its formation error when it is in FORMATION (else None)."""
        self._known(i)
        pa = np.asarray(p, float)
        self.pos[i] = (w, pa)
        _push_trail(self.trails[i], w, pa, self.trail_s, self.trail_period)
        self.buf.point(f"world/drones/{i}", w, pa)
        self.buf.scalars(f"series/velocity/{i}", w, [float(x) for x in q])
        if phase is not None:
            self.phases[i] = phase
            self.buf.scalars(f"series/phase/{i}", w, float(Phase[phase]))
        p0, d = self.leader_at(w), self.offset_of(i)
        if p0 is not None and d is not None:
            self.buf.point(f"world/slots/{i}", w, p0 + d)
            # Only in formation: before it the drones climb to their slots, after it they land while the
            # leader flies on, and the error against its slot is meaningless (a 15 m ramp after landing).
            if self.phases.get(i) == Phase.FORMATION.name:
                err = float(formation_error(pa[None], p0, d[None]))
                self.buf.scalars(f"series/formation_error/{i}", w, err)
                return err
        return None

    def controller(self, i: int, w: float, command: Sequence[float], xi: Sequence[float] | None = None,
                   diag: Mapping[str, Sequence[float]] | None = None) -> None:
        self._known(i)
        self.buf.scalars(f"series/command/{i}", w, list(command))
        if xi is not None:
            self.buf.scalars(f"series/xi/{i}", w, list(xi))
        for k, v in (diag or {}).items():
            if k in ("phi", "d_hat", "s", "u_sw"):
                self.buf.scalars(f"series/{k}/{i}", w, list(v))

    def timing(self, i: int, w: float, jitter_ms: float | None, link_age_ms: Mapping[int, float]) -> None:
        self._known(i)
        if jitter_ms is not None and np.isfinite(jitter_ms):
            self.buf.scalars(f"series/jitter_ms/{i}", w, float(jitter_ms))
        row = self.links.setdefault(i, {})
        for j, a in link_age_ms.items():
            self.buf.scalars(f"series/link_age_ms/{i}/{j}", w, float(a))
            row[int(j)] = (w, float(a) * 1e-3)

    def scalar(self, path: str, w: float, value: float) -> None:
        self.buf.scalars(path, w, value)

    def text(self, w: float, text: str, level: str = "INFO") -> None:
        self.buf.text("log", w, text, level)

    # -- per frame ---------------------------------------------------------------------------------
    def fresh_links(self, w: float) -> list[tuple[int, int]]:
        """(j, i) for every link i hears j whose last known age, carried to w, is within the timeout.
        Without any link report (no diag messages) the configured graph is drawn between present drones."""
        out = []
        for i, row in self.links.items():
            for j, (tw, age) in row.items():
                if age + max(0.0, w - tw) <= self.link_timeout_s:
                    out.append((j, i))
        if not self.links:
            out = [(j, i) for i, js in self.graph.items() for j in js]
        return sorted(p for p in out if p[0] in self.pos and p[1] in self.pos)

    def frame(self, w: float) -> None:
        for i, tr in self.trails.items():
            if len(tr) >= 2:
                self.buf.strips(f"world/trails/{i}", w, [np.array([p for _, p in tr])])
        if len(self.leader_trail) >= 2:
            self.buf.strips("world/trails/leader", w, [np.array([p for _, p in self.leader_trail])])
        segs = [np.stack([self.pos[j][1], self.pos[i][1]]) for j, i in self.fresh_links(w)]
        self.buf.strips("world/links", w, segs)

    def flush(self, between: Callable[[], None] | None = None) -> None:
        self.buf.flush(between)


def draw_tick(scene: SwarmScene, rec: TickRecord) -> None:
    """One drone's tick record into the scene, on its wall-clock stamp."""
    i, w = rec.drone_id, rec.wall
    lead = rec.leader
    if lead is not None:
        # Stamped when this drone received it, on its clock; a sample heard by several drones (replay)
        # or on several ticks (a stale leader) is kept once.
        scene.leader(w - lead.age_s, lead.position, lead.velocity)
    step = rec.control
    if step is not None and i in step.inputs.offsets:
        scene.set_own_offset(i, step.inputs.offsets[i])
    scene.drone_state(i, w, rec.report[0], rec.report[1], rec.phase.name)
    scene.timing(i, w, 1e3 * rec.late_s, {j: 1e3 * h.age_s for j, h in rec.neighbours.items()})
    if step is not None:
        out = step.output
        d = out.diagnostics
        scene.controller(i, w, out.velocity, out.xi,
                         {k: v for k, v in (("phi", d.phi), ("d_hat", d.d_hat), ("s", d.s), ("u_sw", d.u_sw))
                          if v is not None})
    for tr in rec.transitions:
        scene.text(w, f"drone {i}: {tr.source.name} -> {tr.target.name} ({tr.reason})", "INFO")
    fs = rec.failsafe
    if fs.level != fs.previous_level:
        scene.text(w, f"drone {i}: failsafe {fs.previous_level.name} -> {fs.level.name} ({fs.cause})",
                   "INFO" if fs.level < fs.previous_level else "WARN")


def _push_trail(tr: deque[tuple[float, np.ndarray]], w: float, p: np.ndarray, trail_s: float, period: float) -> None:
    if not tr or w - tr[-1][0] >= period:
        tr.append((w, p))
    while tr and w - tr[0][0] > trail_s:
        tr.popleft()
