"""N PX4-like vehicles in one process: one thread, one select loop, one vectorised plant.

Long on purpose: the real-time loop, its physics step and the thread hand-offs of the fault hooks all
work on the loop's state (plant rows, cores, links); split apart they would read each other's privates.

Why one loop: the vehicles share 2 cores with the agents, so the stub must cost little. A single
thread waits in select() on every vehicle's socket until the next physics tick, then steps the
shared PointMassPlant for all vehicles at once (numpy over the vehicle axis), evaluates the
shared WindField at every vehicle's swarm-frame position, and lets each vehicle's MAVLink shell
send whatever telemetry is due. Nothing blocks, nothing is per-vehicle threaded.

Time: the physics runs at a fixed step dt = 1 / physics_hz, paced against the wall clock.
Sim time t = step * dt is what the vehicles, the wind and the telemetry timestamps see. If the
process stalls for longer than MAX_LAG_S, the loop re-anchors (sim time then lags wall time by
the stall, reported in `stats.lag_s`) instead of racing through a burst of steps; the sequence
of steps, and so the trajectory for a given setpoint sequence, stays deterministic.

Thread safety: `start()` runs the loop in a background thread. Every public method that
touches vehicle state hands a closure to the loop thread and waits for it, so tests (and the
control socket, sitl/control.py) can inject faults while the vehicles fly.

Truth: `add_observer(fn)` hands fn a TruthFrame (sitl/truth.py) after every physics advance, on the
loop thread: the vehicles' true states, modes and setpoints, stamped with the instant they are of.
"""

from __future__ import annotations

import logging
import math
import queue
import selectors
import socket
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from sitl.control import ControlServer
from sitl.estimate import PRESETS as ESTIMATE_PRESETS
from sitl.estimate import EstimateErrors, EstimateParams
from sitl.faults import FAULT_ATTR, FAULTS
from sitl.geo import DEFAULT_SWARM_ORIGIN, Geodetic, SwarmFrame
from sitl.link import PlantView, VehicleLink
from sitl.link.streams import stream_phase_offsets
from sitl.modes import FlightMode
from sitl.plant import PlantParams, PointMassPlant
from sitl.truth import Observer, Observers, TruthFrame
from sitl.vehicle import VehicleCore
from sitl.wind import Gust, WindField, WindParams

log = logging.getLogger("sitl.launcher")

FloatArray = NDArray[np.float64]
T = TypeVar("T")

DEFAULT_BASE_PORT = 14540
DEFAULT_SPACING_M = 3.0
CALM = WindParams(mean_mps=0.0, max_mps=0.0)
"""No wind at all. WindParams() is not calm: its default turbulence is 0.75 m/s."""


@dataclass(frozen=True)
class VehicleSpec:
    sysid: int
    home_ned: tuple[float, float, float]
    """Home (spawn point, on the ground) in the swarm frame; z is the ground's NED z."""
    plant: PlantParams = field(default_factory=PlantParams)
    params: dict[str, float] = field(default_factory=dict)
    """PX4 parameter overrides (e.g. {"COM_OF_LOSS_T": 0.5})."""


def line_specs(count: int, spacing_m: float = DEFAULT_SPACING_M,
               plant: PlantParams | None = None) -> list[VehicleSpec]:
    """`--count` mode: vehicles on a west-east line, `spacing_m` apart, vehicle 1 at the origin."""
    if count < 1:
        raise ValueError("count must be >= 1")
    return [VehicleSpec(i, (0.0, spacing_m * (i - 1), 0.0), plant or PlantParams()) for i in range(1, count + 1)]


@dataclass
class LoopStats:
    steps: int = 0
    lag_s: float = 0.0
    overruns: int = 0


class Launcher:
    """Owns the vehicles, their sockets, the plant and the wind; runs the real-time loop."""

    MAX_LAG_S = 0.25
    WIND_HZ = 50.0
    """Wind is re-evaluated at this rate and held in between (zero-order hold): the turbulence
    spectrum has no content near the physics rate, and it is the costliest numpy call per tick."""

    def __init__(self, specs: Sequence[VehicleSpec], base_port: int = DEFAULT_BASE_PORT,
                 physics_hz: float = 200.0, wind: WindParams | None = None, seed: int = 0,
                 host: str = "127.0.0.1", control_port: int | None = None,
                 swarm_origin: tuple[float, float, float] = DEFAULT_SWARM_ORIGIN,
                 record: bool = False, estimate: EstimateParams | None = None, estimate_hz: float = 50.0,
                 stream_phases: str | Sequence[float] = "random",
                 make_socket: Callable[[int], socket.socket] | None = None) -> None:
        """`estimate`: the vehicles report their state through this estimate-error process
        (sitl/estimate.py; the scenario's `estimate`, as the batch simulator draws it: the same
        stream for the same seed, stepped at `estimate_hz`, the scenario's control rate), and
        their velocity loop acts on it as PX4's does on its EKF; the plant's true state, which
        metrics are computed from, stays exact. None: they report the truth.

        `stream_phases`: where each vehicle's telemetry grid starts (`stream_phase_offsets`).
        "random" (the default): each vehicle on its own phase, drawn from `seed`, as independent
        autopilots are; "aligned": every vehicle samples in the same physics step; or one offset
        in seconds per vehicle.

        `make_socket(sysid)`: a new UDP socket for that vehicle (sitl/netns.py: made inside its drone's
        host namespace), bound here to `host`; default a plain one in this namespace."""
        if physics_hz < 50:
            raise ValueError("physics_hz must be >= 50")
        ids = [s.sysid for s in specs]
        if len(set(ids)) != len(ids) or any(not 1 <= i <= 255 for i in ids):
            raise ValueError("system ids must be unique and in 1..255")
        if base_port < 1 or base_port + max(ids, default=1) - 1 > 65535:
            raise ValueError(f"ports {base_port}..{base_port + max(ids, default=1) - 1} out of range")
        self.specs = list(specs)
        self.base_port = base_port
        self.host = host
        self.dt = 1.0 / physics_hz
        # Validated before any socket is bound: a bad value must not leave ports open.
        self.stream_phases = stream_phase_offsets(stream_phases, len(specs), self.dt, seed)
        self.physics_hz = physics_hz
        self.frame = SwarmFrame(swarm_origin)
        self.seed = seed
        if not (math.isfinite(estimate_hz) and 0 < estimate_hz <= physics_hz):
            raise ValueError(f"estimate_hz must be in (0, physics_hz], got {estimate_hz}")
        self.estimate_params = estimate or ESTIMATE_PRESETS["perfect"]
        self._estimate_every = max(1, round(physics_hz / estimate_hz))
        self._estimate_phase = 0
        self.estimate = EstimateErrors([self.estimate_params] * len(specs), self.dt * self._estimate_every, [seed])
        self._order_rng = np.random.default_rng([0x5E5, 0x0D, seed])  # service order, its own stream
        self.wind_params = wind or CALM
        self.wind = WindField(self.wind_params, seed)
        self._wind_every = max(1, round(physics_hz / self.WIND_HZ))
        self._wind_now = np.zeros((len(specs), 3))
        self.offsets = np.array([s.home_ned for s in specs], float)
        self.plant = PointMassPlant([s.plant for s in specs], self.dt)
        self.cores: list[VehicleCore] = []
        self.links: list[VehicleLink] = []
        self.homes: list[Geodetic] = []
        self._socks: list[socket.socket] = []
        for s in specs:
            home = self.frame.to_geodetic(s.home_ned)
            core = VehicleCore(s.sysid, s.params, home_alt_m=home.alt_m)
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if make_socket is None else make_socket(s.sysid)
            sock.bind((host, 0))  # ephemeral: never collides with a real PX4's 14580+i
            sock.setblocking(False)
            link = VehicleLink(core, home, sock, (host, self.port_of(s.sysid)))
            self.cores.append(core)
            self.links.append(link)
            self.homes.append(home)
            self._socks.append(sock)
        self._index = {s.sysid: i for i, s in enumerate(specs)}
        self.ids = tuple(s.sysid for s in specs)
        for link, phase in zip(self.links, self.stream_phases, strict=True):
            link.streams.set_phase(phase, 0.0)
        self.control = None if control_port is None else ControlServer(self, control_port)
        self.control_port = None if self.control is None else self.control.port
        self.stats = LoopStats()
        self.record = record
        self.trace: list[tuple[int, FloatArray, FloatArray, list[int]]] = []
        """Per physics step when record=True: (step, velocity setpoints (m,3) fed to the plant,
        positions (m,3) after the step, indices of vehicles held inert on the ground)."""
        self._last_publish = 0.0
        self._calls: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._loop_thread_id: int | None = None
        self._closed = False
        self._observers = Observers()
        self._anchor: float | None = None
        """Monotonic time of sim time 0 while the real-time loop runs (moved on a re-anchor)."""

    # -- addressing --------------------------------------------------------------------------
    def port_of(self, sysid: int) -> int:
        """PX4 SITL convention: vehicle with system id i sends to base_port + i - 1."""
        return self.base_port + sysid - 1

    def url_of(self, sysid: int) -> str:
        return f"udpin://0.0.0.0:{self.port_of(sysid)}"

    @property
    def urls(self) -> list[str]:
        return [self.url_of(s.sysid) for s in self.specs]

    # -- life cycle --------------------------------------------------------------------------
    def start(self) -> Launcher:
        """Run the loop in a daemon thread (tests, embedding)."""
        if self._thread is not None:
            raise RuntimeError("already started")
        self._thread = threading.Thread(target=self.run, name="sitl-launcher", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self.close()

    def request_stop(self) -> None:
        """Async-signal-safe: only sets a flag the loop polls at least every physics tick."""
        self._stop.set()

    def close(self) -> None:
        if self._closed or (self._thread is not None and self._thread.is_alive()):
            return
        self._closed = True
        for s in self._socks:
            s.close()
        if self.control is not None:
            self.control.close()

    def __enter__(self) -> Launcher:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- the loop ----------------------------------------------------------------------------
    def run(self) -> None:
        """Blocking real-time loop until stop()/request_stop()."""
        self._loop_thread_id = threading.get_ident()
        sel = selectors.DefaultSelector()
        for link, sock in zip(self.links, self._socks, strict=True):
            sel.register(sock, selectors.EVENT_READ, (sock, link))
        control = self.control
        if control is not None:
            sel.register(control.sock, selectors.EVENT_READ, None)
        dt = self.dt
        step = self.stats.steps  # continue after advance(), if any
        t0 = time.monotonic() - step * dt
        self._anchor = t0
        self._publish(step)
        try:
            while not self._stop.is_set():
                wall = time.monotonic() - t0
                target = int(wall / dt)
                if target - step > self.MAX_LAG_S / dt:
                    # Stalled (debugger, overloaded host): re-anchor rather than burst.
                    skipped = target - step - 1
                    t0 += skipped * dt
                    self._anchor = t0
                    self.stats.lag_s += skipped * dt
                    self.stats.overruns += 1
                    log.warning("physics loop stalled %.3f s; sim time now lags wall time", skipped * dt)
                    target = step + 1
                stepped = step < target
                while step < target:
                    self._physics_step(step)
                    step += 1
                if stepped:
                    self.stats.steps = step
                    self._publish(step)
                while True:
                    try:
                        self._calls.get_nowait()()
                    except queue.Empty:
                        break
                timeout = (step + 1) * dt - (time.monotonic() - t0)
                for key, _ in sel.select(max(0.0, timeout)):
                    if key.data is not None:
                        self._drain(*key.data)
                    elif control is not None:
                        control.serve()
        finally:
            sel.close()
            self._loop_thread_id = None
            self._anchor = None
            log.info("launcher stopped after %d steps", step)
            if self._thread is None:
                self.close()

    def advance(self, seconds: float) -> None:
        """Step physics and telemetry as fast as possible, without wall-clock pacing.

        For tests and batch use on a launcher whose loop is not running: the same step function
        as the real-time loop, so what is true here is true in real time too.
        """
        if self._thread is not None and self._thread.is_alive():
            raise RuntimeError("advance() only on a launcher whose loop is not running")
        for _ in range(round(seconds / self.dt)):
            self._physics_step(self.stats.steps)
            self.stats.steps += 1
            self._publish(self.stats.steps)

    def _drain(self, sock: socket.socket, link: VehicleLink) -> None:
        for _ in range(256):  # bounded: a flood on one socket must not starve the physics
            try:
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:
                log.debug("recv on vehicle %d: %s", link.sysid, e)
                return
            link.on_datagram(data)

    def _physics_step(self, step: int) -> None:
        plant = self.plant
        t = step * self.dt
        # PX4 flies its estimate: every mode's position control, target and home is in the frame
        # the estimator reports (the same sample the links publish); only ground contact is physical.
        pos_l = (plant.position + self.estimate.position_error).tolist()
        vel_l = (plant.velocity + self.estimate.velocity_error).tolist()
        height_l = (-plant.position[:, 2]).tolist()
        rows: list[tuple[float, float, float]] = []
        inert: list[int] = []
        for i, core in enumerate(self.cores):
            p = (pos_l[i][0], pos_l[i][1], pos_l[i][2])
            v = (vel_l[i][0], vel_l[i][1], vel_l[i][2])
            core.update(t, p, v, height_l[i])
            c = core.control(t, p, v, height_l[i])
            if c is None:
                inert.append(i)
                rows.append((0.0, 0.0, 0.0))
            else:
                rows.append(c)
        vsp = np.array(rows)
        if step % self._wind_every == 0:
            self._wind_now = self.wind.velocity(plant.position + self.offsets, t)
        if (step - self._estimate_phase) % self._estimate_every == 0:
            self.estimate.step(plant.velocity)
        before = plant.position.copy()  # step() may update in place in future versions
        plant.step(vsp, self._wind_now, velocity_error=self.estimate.velocity_error)
        # Ground contact: NED z = 0 is the ground under each vehicle's home; z > 0 is underground.
        under = plant.position[:, 2] > 0.0
        if under.any():
            plant.position[under, 2] = 0.0
            plant.velocity[under, 2] = np.minimum(plant.velocity[under, 2], 0.0)
        if inert:
            # Idle on the ground: no sliding in the wind, no integrator wind-up before takeoff.
            plant.position[inert] = before[inert]
            plant.hold_still(np.array([i in inert for i in range(len(self.cores))]))
        if self.record:
            self.trace.append((step, vsp, plant.position.copy(), inert))

    def _publish(self, step: int) -> None:
        """After the physics advanced to `step`: truth to the observers, then each vehicle's telemetry."""
        t = step * self.dt
        if self._observers:
            self._observers.emit(self._truth(step))
        plant = self.plant
        pos, vel = plant.position, plant.velocity
        # What the autopilot's estimator reports, shared by every message of that sample (GPS,
        # local position): as the batch simulator's p + e_p, q + e_v.
        pos, vel = pos + self.estimate.position_error, vel + self.estimate.velocity_error
        pos_l, vel_l, acc_l = pos.tolist(), vel.tolist(), plant.acceleration_command.tolist()
        dt_batt = t - self._last_publish
        self._last_publish = t
        # Vehicles served from a random start each step: real vehicles have an autopilot each, and
        # none is always served last (in a fixed order the last one's agent always has the longest
        # sample-to-setpoint delay; docs/decisions/0022).
        n_links = len(self.links)
        start = int(self._order_rng.integers(n_links)) if n_links > 1 else 0
        for i in (*range(start, n_links), *range(start)):
            link = self.links[i]
            view = PlantView((pos_l[i][0], pos_l[i][1], pos_l[i][2]), (vel_l[i][0], vel_l[i][1], vel_l[i][2]),
                             (acc_l[i][0], acc_l[i][1], acc_l[i][2]))
            link.tick(t, view, dt_batt)

    def _truth(self, step: int) -> TruthFrame:
        t = step * self.dt
        sps = [c.offboard_sp for c in self.cores]
        return TruthFrame(
            t=None if self._anchor is None else self._anchor + t, sim_t=t, ids=self.ids,
            position=self.plant.position + self.offsets, velocity=self.plant.velocity.copy(),
            modes=tuple(c.mode.name for c in self.cores), armed=tuple(c.armed for c in self.cores),
            setpoint_velocity=tuple(None if sp is None else sp.velocity for sp in sps),
            setpoint_age_s=tuple(math.inf if sp is None else t - sp.t for sp in sps),
            reported_position=self.plant.position + self.offsets + self.estimate.position_error)

    def restart_estimate(self, seed: int) -> None:
        """Start the estimate-error process again from `seed` (thread-safe): the batch simulator's
        draws for that seed from here on, so a flight from formation t = 0 flies the batch's errors."""
        def restart() -> None:
            self.estimate = EstimateErrors([self.estimate_params] * len(self.specs), self.dt * self._estimate_every,
                                           [seed])
            self._estimate_phase = self.stats.steps
        self._call(restart)

    def add_observer(self, fn: Observer) -> Callable[[], None]:
        """Call fn(TruthFrame) on the loop thread after every physics advance (sitl/truth.py); returns
        the function that removes it. fn must be quick: it runs between physics steps."""
        return self._observers.add(fn)

    # -- cross-thread calls ------------------------------------------------------------------
    def _call(self, fn: Callable[[], T], timeout_s: float = 5.0) -> T:
        if self._loop_thread_id in (None, threading.get_ident()):
            return fn()
        fut: Future[T] = Future()

        def run() -> None:
            try:
                fut.set_result(fn())
            except Exception as e:
                fut.set_exception(e)

        self._calls.put(run)
        return fut.result(timeout_s)

    def _i(self, sysid: int) -> int:
        if sysid not in self._index:
            raise KeyError(f"no vehicle with system id {sysid}")
        return self._index[sysid]

    # -- fault hooks and inspection (Python API) ---------------------------------------------
    def set_fault(self, sysid: int, fault: str, on: bool = True) -> None:
        """Switch one of sitl.faults.FAULTS on or off for a vehicle."""
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; known: {sorted(FAULTS)}")
        i = self._i(sysid)

        def apply() -> None:
            setattr(self.links[i].faults, FAULT_ATTR[fault], bool(on))
            log.warning("vehicle %d: fault %s %s", sysid, fault, "ON" if on else "off")

        self._call(apply)

    def kill(self, sysid: int) -> None:
        """Power loss: the link goes silent for good and the motors stop (it falls and lies)."""
        i = self._i(sysid)

        def apply() -> None:
            self.links[i].faults.killed = True
            self.cores[i].cut_power()
            log.warning("vehicle %d: killed", sysid)

        self._call(apply)

    def _pos(self, i: int) -> tuple[float, float, float]:
        """Where vehicle i's estimator says it is (PX4 holds and returns on its estimate)."""
        x, y, z = (self.plant.position[i] + self.estimate.position_error[i]).tolist()
        return (x, y, z)

    def pilot_takeover(self, sysid: int, mode: FlightMode = FlightMode.POSCTL) -> None:
        """The pilot flips the vehicle's RC mode switch to `mode` (Position by default)."""
        i = self._i(sysid)
        self._call(lambda: self.cores[i].rc_mode_switch(mode, self._pos(i)))

    def px4_return(self, sysid: int, why: str = "geofence breached") -> None:
        """PX4 switches the vehicle to Return by itself, as its own failsafes do."""
        i = self._i(sysid)
        self._call(lambda: self.cores[i].return_by_itself(self._pos(i), why))

    def set_battery(self, sysid: int, pct: float) -> None:
        """The pack's charge falls (or is) `pct` %: what SYS_STATUS / BATTERY_STATUS report from now on."""
        if not 0.0 <= pct <= 100.0:
            raise ValueError(f"battery percentage must be in 0..100, got {pct}")
        i = self._i(sysid)

        def apply() -> None:
            self.links[i].battery.remaining_pct = float(pct)
            log.warning("vehicle %d: battery %.0f %%", sysid, pct)

        self._call(apply)

    def set_wind(self, params: WindParams, seed: int | None = None) -> None:
        """Replace the wind field on the fly (sim time, and so gust times, keep running)."""

        def apply() -> None:
            self.wind_params = params
            if seed is not None:
                self.seed = seed
            self.wind = WindField(params, self.seed)
            self._wind_now = self.wind.velocity(self.plant.position + self.offsets, self.sim_time)
            log.warning("wind changed: %s", params)

        self._call(apply)

    def add_gust(self, peak_mps: float, duration_s: float, direction_deg: float | None = None,
                 in_s: float = 0.0) -> None:
        t = self.sim_time + in_s
        self.set_wind(self.wind_params.updated(gusts=(*self.wind_params.gusts,
                                                      Gust(t, duration_s, peak_mps, direction_deg))))

    def set_param(self, sysid: int, name: str, value: float) -> None:
        i = self._i(sysid)
        if not self._call(lambda: self.cores[i].set_param(name, value)):
            raise KeyError(f"unknown parameter {name}")

    @property
    def sim_time(self) -> float:
        return self.stats.steps * self.dt

    def state(self, sysid: int) -> dict[str, Any]:
        """A snapshot of one vehicle (local NED, swarm NED, mode, ...)."""
        i = self._i(sysid)

        def snap() -> dict[str, Any]:
            core, link = self.cores[i], self.links[i]
            pos = self.plant.position[i].tolist()
            return {
                "sysid": sysid, "t": self.sim_time, "mode": core.mode.name, "armed": core.armed,
                "landed_state": core.landed_state.name, "failsafe": core.failsafe, "failsafe_t": core.failsafe_t,
                "setpoint_t": None if core.offboard_sp is None else core.offboard_sp.t,
                "local_ned": pos, "velocity_ned": self.plant.velocity[i].tolist(),
                "swarm_ned": (np.array(pos) + self.offsets[i]).tolist(),
                "home": [self.homes[i].lat_deg, self.homes[i].lon_deg, self.homes[i].alt_m],
                "url": self.url_of(sysid),
                "faults": {k: getattr(link.faults, FAULT_ATTR[k]) for k in FAULTS} | {"killed": link.faults.killed},
                "stream_hz": {str(m): hz for m, hz in link.streams.rates().items()},
                "rx": link.stats.as_dict(),
            }

        return self._call(snap)

