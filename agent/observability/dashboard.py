"""`ddsmc dashboard`: the swarm's Zenoh keys streamed live into a Rerun viewer.

    <swarm>/drone/*/state  (StateMsg, agent/io/messages.py)   -> 3D position, velocity, phase, formation error
    <swarm>/drone/*/diag   (DiagMsg, agent/io/messages.py)    -> Φ̂, d̂, s, u_sw, command, loop jitter, link ages
    <swarm>/leader/state   (LeaderMsg)                        -> leader, desired slots
    <swarm>/command        (CommandMsg)                       -> formation offsets, swarm mode in the text log

Zenoh callbacks only append (key, payload) to a bounded deque; one loop at `rate_hz` decodes, feeds
the SwarmScene and sends columns. The dashboard is a plain subscriber: the agents publish with
CongestionControl.DROP whether it runs or not, so it cannot slow a controller down (a slow
dashboard drops its own backlog, counted in `Dashboard.dropped`).

Sinks (any combination): spawn a local viewer, connect to a viewer's gRPC URL, serve gRPC + the web
viewer (gRPC on `bind`, so a tablet on the field network can open it), save an .rrd.

On a TLS swarm (tls/ endpoints) the dashboard joins as the `ground` identity with its certificate from
`tls_dir`; the access-control list it builds names every drone of the formation (`drone_ids`).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from agent.clock_sync import CLOCK_OFFSET_MAX_S
from agent.config import DEFAULT_ORIGIN
from agent.io.keys import SwarmKeys
from agent.io.messages import (
    CommandKind,
    CommandMsg,
    DiagError,
    LeaderMsg,
    MessageError,
    StateMsg,
    decode,
    decode_diag,
)
from agent.observability.operator_panel import OperatorPanel
from agent.observability.reconvergence import Reconvergence
from agent.observability.scene import SwarmScene

log = logging.getLogger("ddsmc.dashboard")


@dataclass
class DashboardOptions:
    swarm: str
    flight_id: str
    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    tls_dir: str = "/etc/ddsmc/tls"
    drone_ids: Sequence[int] = ()
    """The formation's drones: the ACL of a TLS swarm names them."""
    bind: str = "127.0.0.1"
    """Address the served gRPC stream listens on (0.0.0.0: every interface)."""
    advertise: str | None = None
    """Host the web viewer's page tells the browser to fetch data from (default: `bind`, or this host's
    name when bound to every interface)."""
    spawn: bool = False
    connect_grpc: str | None = None
    web: bool = False
    web_port: int = 9090
    grpc_port: int = 9876
    save: str | None = None
    duration_s: float | None = None
    rate_hz: float = 10.0
    """Frames (trails, graph) per second."""
    flush_hz: float = 4.0
    """Sends to the viewer per second: each send is one send_columns per entity (~110 µs each, ~110
    entities for 9 drones), so this sets the dashboard's CPU; 4 Hz = 250 ms of added latency."""
    offsets: Mapping[int, Sequence[float]] = field(default_factory=dict)
    graph: Mapping[int, Sequence[int]] = field(default_factory=dict)
    origin: tuple[float, float, float] = DEFAULT_ORIGIN
    """The swarm origin (lat, lon, alt), for the map view."""


class Dashboard:
    """Pure of sockets: `on_sample` from any thread, `pump(now)` from one loop."""

    def __init__(self, rec: Any, swarm: str, offsets: Mapping[int, Sequence[float]] | None = None,
                 graph: Mapping[int, Sequence[int]] | None = None, backlog: int = 50_000,
                 origin: tuple[float, float, float] = DEFAULT_ORIGIN) -> None:
        self.rec = rec
        self.swarm = swarm
        self.scene = SwarmScene(rec, graph=graph)
        self.panel = OperatorPanel(rec, origin)
        self._now = 0.0
        self._unsent: list[float] = []
        self.stream_latency_s: deque[float] = deque(maxlen=100_000)
        """Per drone state: its sender's wall stamp -> the flush that handed it to the viewer's stream. The
        part of "drone publish -> drawn" this process owns (Zenoh + decode + batching; same or synced clocks)."""
        if offsets:
            self.scene.set_offsets(offsets)
        self._inbox: deque[tuple[str, bytes]] = deque()
        self.backlog = backlog
        self.received = 0
        self.malformed = 0
        self.dropped = 0
        self._mode: CommandKind | None = None
        self._offsets: dict[int, tuple[float, float, float]] | None = None
        self._prefix = f"{swarm}/"
        self._versions: dict[int, str] = {}
        self._clock_ok: dict[int, bool] = {}
        self.reconvergence = Reconvergence()
        self.reconverged_s: list[float] = []
        """Each formation change's reconvergence time (agent/observability/reconvergence.py), as drawn."""

    def on_sample(self, key: str, payload: bytes) -> None:
        if len(self._inbox) >= self.backlog:
            self.dropped += 1
            return
        self._inbox.append((key, payload))

    def pump(self, now_wall: float, flush: bool = True) -> int:
        """Decode everything received, draw a frame at now_wall, send if `flush`."""
        n = 0
        q = self._inbox
        self._now = now_wall
        while q:
            key, payload = q.popleft()
            self._handle(key, payload)
            n += 1
        self.scene.frame(now_wall)
        if flush:
            self.scene.flush()
            self.panel.draw(now_wall)
            sent = time.time()
            self.stream_latency_s.extend(sent - t for t in self._unsent)
            self._unsent.clear()
        return n

    def _handle(self, key: str, payload: bytes) -> None:
        self.received += 1
        try:
            if key.endswith("/diag"):
                d = decode_diag(payload)
                self.panel.on_diag(d)
                if d.version and self._versions.get(d.drone_id) != d.version:
                    self._versions[d.drone_id] = d.version
                    self.scene.text(d.t, f"drone {d.drone_id}: agent {d.version}")
                off_ok = not abs(d.clock_offset_ms) > 1e3 * CLOCK_OFFSET_MAX_S  # NaN (unmeasured) counts as ok
                if self._clock_ok.setdefault(d.drone_id, True) is not off_ok:
                    self._clock_ok[d.drone_id] = off_ok
                    self.scene.text(d.t, f"drone {d.drone_id}: clock {d.clock_offset_ms:+.0f} ms off GPS time"
                                    if not off_ok else f"drone {d.drone_id}: clock back within bound")
                self.scene.controller(d.drone_id, d.t, d.command, None,
                                      {"phi": d.phi, "d_hat": d.d_hat, "s": d.s, "u_sw": d.u_sw})
                self.scene.timing(d.drone_id, d.t, d.jitter_ms, dict(d.link_age_ms))
                return
            msg = decode(payload)
        except (MessageError, DiagError):
            self.malformed += 1
            return
        if isinstance(msg, StateMsg):
            self.panel.on_state(msg, self._now)
            self._unsent.append(msg.t)
            err = self.scene.drone_state(msg.drone_id, msg.t, msg.position, msg.velocity, msg.flight_state.name)
            took = None if err is None else self.reconvergence.error(msg.drone_id, msg.t, err)
            if took is not None:
                self.reconverged_s.append(took)
                self.scene.scalar("series/reconvergence_s", msg.t, took)
                self.scene.text(msg.t, f"swarm: reconverged {took:.2f} s after the formation change "
                                       f"(every drone within {self.reconvergence.below_m:g} m of its slot)")
        elif isinstance(msg, LeaderMsg):
            self.scene.leader(msg.t, msg.position, msg.velocity)
        elif isinstance(msg, CommandMsg):
            if msg.kind is CommandKind.FORMATION:
                offs = msg.offsets_dict()
                if offs != self._offsets:  # the leader re-sends them periodically: log changes only
                    self._offsets = offs
                    self.reconvergence.table(msg.t)
                    self.scene.set_offsets(offs)
                    self.scene.text(msg.t, f"swarm: formation offsets for drones {sorted(offs)}")
            elif msg.kind is not self._mode:  # mode commands repeat as a level: log changes only
                self._mode = msg.kind
                self.scene.text(msg.t, f"swarm command {msg.kind.name}")


def open_stream(opts: DashboardOptions) -> tuple[Any, str | None]:
    """The RecordingStream with every requested sink; returns (stream, gRPC URL if served)."""
    import rerun as rr

    from agent.observability.blueprint import dashboard_blueprint
    from agent.observability.rrd import file_sink, new_stream

    rec = new_stream(opts.flight_id)
    sinks: list[Any] = []
    url = None
    if opts.web:
        # newest_first: a viewer that connects late (a tablet opened mid-flight) gets the live data first,
        # not the whole backlog oldest-first (which Rerun's top bar shows as a latency of the backlog's age).
        sinks.append(rr.GrpcServerSink(bind_ip=opts.bind, port=opts.grpc_port, newest_first=True))
        url = grpc_url(opts)
    if opts.spawn:
        rec.spawn(port=opts.grpc_port, connect=False, default_blueprint=dashboard_blueprint())
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{opts.grpc_port}/proxy"))
    if opts.connect_grpc:
        sinks.append(rr.GrpcSink(opts.connect_grpc))
    if opts.save:
        sinks.append(file_sink(opts.save))  # no footer: a ground station runs for hours
    if not sinks:
        raise ValueError("no sink: give --spawn, --connect-grpc URL, --web or --save FILE.rrd")
    rec.set_sinks(*sinks)
    rec.send_blueprint(dashboard_blueprint())
    if opts.web:
        rr.serve_web_viewer(web_port=opts.web_port, open_browser=False, connect_to=url)
    return rec, url


def check_can_listen(host: str, port: int) -> None:
    """ValueError naming the address if a TCP server cannot listen on host:port (not this machine's, in use)."""
    import socket

    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise ValueError(f"cannot listen on {host}:{port} for the web viewer: {exc.strerror} "
                             "(--bind: an address of this machine, or 0.0.0.0)") from None


def advertised_host(opts: DashboardOptions) -> str:
    import socket

    if opts.advertise:
        return opts.advertise
    if opts.bind in ("0.0.0.0", "::"):
        return socket.gethostname()
    return f"[{opts.bind}]" if ":" in opts.bind else opts.bind


def grpc_url(opts: DashboardOptions) -> str:
    return f"rerun+http://{advertised_host(opts)}:{opts.grpc_port}/proxy"


def web_url(opts: DashboardOptions) -> str:
    """What an operator opens (the page is served on every interface; its data comes from `grpc_url`)."""
    from urllib.parse import quote

    return f"http://{advertised_host(opts)}:{opts.web_port}/?url={quote(grpc_url(opts), safe='')}"


def run_dashboard(opts: DashboardOptions, stop: threading.Event | None = None,
                  on_ready: Callable[[Dashboard], None] | None = None) -> Dashboard:
    """Subscribe, stream until `duration_s` or `stop` (Ctrl-C also stops), close everything."""
    import zenoh

    from agent.config import ZenohSpec
    from agent.io.zenoh_bus import NodeIdentity, zenoh_config
    from agent.io.zenoh_security import GROUND_CN, tls_file_problems, uses_tls

    stop = stop or threading.Event()
    spec = ZenohSpec(listen=list(opts.listen), connect=list(opts.connect), tls_dir=opts.tls_dir)
    if uses_tls([*spec.listen, *spec.connect]) and not opts.drone_ids:
        raise ValueError("a TLS swarm needs its drone ids for the access-control list (give the formation file)")
    identity = NodeIdentity(opts.swarm, GROUND_CN, tuple(opts.drone_ids)) if opts.drone_ids else None
    if identity is not None and uses_tls([*spec.listen, *spec.connect]):
        # Zenoh reads them only when a link comes up, and then retries forever: say so now.
        problems = [p for p in tls_file_problems(GROUND_CN, spec.tls_dir) if "missing" in p]
        if problems:
            raise ValueError("; ".join(problems))
    if opts.web:
        check_can_listen(opts.bind, opts.grpc_port)  # Rerun only logs a failed bind and serves nothing
    try:  # Zenoh first: a bad TLS set-up (missing or unreadable files) must fail before any sink exists
        session = zenoh.open(zenoh_config(spec, identity))
    except zenoh.ZError as exc:
        raise ValueError(f"cannot join the swarm: {exc}") from None
    try:
        rec, _ = open_stream(opts)
    except BaseException:
        session.close()
        raise
    dash = Dashboard(rec, opts.swarm, opts.offsets, opts.graph, origin=opts.origin)
    subs = []
    try:
        def cb(sample: Any) -> None:  # Zenoh thread: no decoding here, just hand over
            dash.on_sample(str(sample.key_expr), sample.payload.to_bytes())

        keys = SwarmKeys(opts.swarm)
        for key in (keys.all_states, keys.all_diags, keys.leader_state, keys.command):
            subs.append(session.declare_subscriber(key, cb))
        if on_ready is not None:
            on_ready(dash)
        t_end = None if opts.duration_s is None else time.monotonic() + opts.duration_s
        period = 1.0 / opts.rate_hz
        every = max(1, round(opts.rate_hz / opts.flush_hz))
        nxt = time.monotonic()
        k = 0
        with contextlib.suppress(KeyboardInterrupt):
            while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
                dash.pump(time.time(), flush=k % every == 0)
                k += 1
                nxt += period
                stop.wait(max(0.0, nxt - time.monotonic()))
        dash.pump(time.time())
    finally:
        for s in subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        session.close()  # an open session with subscribers hangs the interpreter at exit
        rec.flush()
        rec.disconnect()
    lat = sorted(dash.stream_latency_s)
    if lat:
        log.info("dashboard: publish -> viewer stream p50 %.0f ms, p99 %.0f ms", 1e3 * lat[len(lat) // 2],
                 1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))])
    log.info("dashboard: %d samples, %d malformed, %d dropped", dash.received, dash.malformed, dash.dropped)
    return dash
