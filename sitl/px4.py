"""Real PX4 SITL (SIH) beside the project: start instances from a PX4 build, read their ground truth.

For flights against the real autopilot (`ddsmc demo --px4 DIR`, `ddsmc identify --truth`, the optional
`-m px4` tests). A PX4 build folder is either PX4's own (`build/px4_sitl_default/{bin,etc}`) or a
flattened copy with `bin/px4` and `etc/` (../shared/px4-sitl). Instance i runs SIH's quadrotor
headless, sends MAVLink to 127.0.0.1:14540+i (MAVSDK: `udpin://0.0.0.0:14540+i`), has system id
i+1, and powers up where PX4_HOME_LAT/LON/ALT say (read by PX4's px4-rc.sihsim), so a swarm's
vehicles start metres apart as on a field.

Ground truth: PX4's SIH startup opens a MAVLink link for a display (udp 19450+i -> 127.0.0.1:19410+i)
that streams HIL_STATE_QUATERNION from SIH's ground-truth topics. `GroundTruth` listens there and
asks that link for 50 Hz of truth, and of the estimate (LOCAL_POSITION_NED, GLOBAL_POSITION_INT,
ATTITUDE), so truth and estimate arrive on one link and one clock.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sitl.geo import SwarmFrame
from sitl.truth import Observer, Observers, TruthFrame

READY_TIMEOUT_S = 40.0
MAX_INSTANCES = 9
"""PX4 maps instances above 9 onto one shared port."""


class Px4Error(RuntimeError):
    """A PX4 build that cannot be used, or an instance that did not come up."""


@dataclass(frozen=True)
class Px4Build:
    binary: Path
    etc: Path

    @classmethod
    def find(cls, folder: str | Path) -> Px4Build:
        root = Path(folder).expanduser().resolve()
        for base in (root, root / "build" / "px4_sitl_default"):
            if (base / "bin" / "px4").is_file() and (base / "etc" / "init.d-posix").is_dir():
                return cls(base / "bin" / "px4", base / "etc")
        raise Px4Error(f"{root}: no PX4 SITL build (expected bin/px4 and etc/init.d-posix, or "
                       "build/px4_sitl_default/ with them)")

    def bin_dir(self, into: Path) -> Path:
        """A bin folder with the binary and real symlinks for its px4-* command aliases, which is what
        PX4's startup scripts call (a read-only or flattened build may hold them as plain files)."""
        bindir = into / "bin"
        bindir.mkdir(parents=True, exist_ok=True)
        target = bindir / "px4"
        if not target.exists():
            shutil.copy2(self.binary, target)
            target.chmod(0o755)
        for f in self.binary.parent.iterdir():
            if f.name.startswith("px4-") and not (bindir / f.name).exists():
                if f.name.endswith(".sh"):
                    shutil.copy2(f, bindir / f.name)
                else:
                    (bindir / f.name).symlink_to("px4")
        return bindir


@dataclass(frozen=True)
class Px4Instance:
    instance: int
    log: Path
    work: Path
    bindir: Path

    @property
    def port(self) -> int:
        return 14540 + self.instance

    @property
    def url(self) -> str:
        return f"udpin://0.0.0.0:{self.port}"

    @property
    def system_id(self) -> int:
        return self.instance + 1

    @property
    def truth_port(self) -> int:
        return 19410 + self.instance

    def set_param(self, name: str, value: float | int) -> None:
        """PX4's own `param set` through its client (the instance's shell socket)."""
        cmd = [str(self.bindir / "px4-param"), "--instance", str(self.instance), "set", name, str(value)]
        out = subprocess.run(cmd, cwd=self.work, capture_output=True, text=True, timeout=10)
        if out.returncode != 0:
            raise Px4Error(f"PX4 {self.instance}: param set {name} {value} failed: {out.stdout}{out.stderr}")


def _port_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("0.0.0.0", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_instances(n: int) -> list[int]:
    """n PX4 instance numbers (1..9) that nobody on this machine is using (lock file and every port)."""
    found = []
    for i in range(MAX_INSTANCES, 0, -1):
        ports = (14540 + i, 14580 + i, 18570 + i, 19450 + i, 19410 + i, 14280 + i, 13030 + i)
        if not Path(f"/tmp/px4_lock-{i}").exists() and all(_port_free(p) for p in ports):
            found.append(i)
            if len(found) == n:
                return sorted(found)
    raise Px4Error(f"only {len(found)} free PX4 SITL instance slots on this machine, need {n}")


@contextmanager
def px4_instances(build: Px4Build, workdir: Path, homes: Sequence[tuple[float, float, float] | None],
                  params: Mapping[str, float | int] | None = None,
                  ready_timeout_s: float = READY_TIMEOUT_S) -> Iterator[list[Px4Instance]]:
    """One PX4 SITL+SIH per entry of `homes` (lat, lon, AMSL; None = PX4's default home), all ready
    ("Ready for takeoff") with `params` set; stopped, and their sockets removed, on exit."""
    workdir.mkdir(parents=True, exist_ok=True)
    bindir = build.bin_dir(workdir)
    insts = free_instances(len(homes))
    procs: list[tuple[subprocess.Popen[bytes], Px4Instance]] = []
    try:
        for inst, home in zip(insts, homes, strict=True):
            work = workdir / f"w{inst}"
            work.mkdir(exist_ok=True)
            log = workdir / f"px4-{inst}.log"
            env = {**os.environ, "HEADLESS": "1", "PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim"}
            if home is not None:
                env |= {"PX4_HOME_LAT": f"{home[0]:.8f}", "PX4_HOME_LON": f"{home[1]:.8f}",
                        "PX4_HOME_ALT": f"{home[2]:.2f}"}
            with log.open("w") as out:
                # -d: daemon mode; without it and without a terminal PX4's shell spins on end of input.
                proc = subprocess.Popen([str(bindir / "px4"), "-i", str(inst), "-d", str(build.etc)], cwd=work,
                                        env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        start_new_session=True)
            procs.append((proc, Px4Instance(inst, log, work, bindir)))
        deadline = time.monotonic() + ready_timeout_s
        for proc, px in procs:
            while "Ready for takeoff" not in px.log.read_text(errors="replace"):
                if proc.poll() is not None:
                    raise Px4Error(f"PX4 {px.instance} exited: {px.log.read_text(errors='replace')[-2000:]}")
                if time.monotonic() > deadline:
                    raise Px4Error(f"PX4 {px.instance} not ready within {ready_timeout_s:.0f} s")
                time.sleep(0.1)
            for name, value in (params or {}).items():
                px.set_param(name, value)
        yield [px for _, px in procs]
    finally:
        for proc, _ in procs:
            with suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc, _ in procs:
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        for inst in insts:
            for leftover in (f"/tmp/px4-sock-{inst}", f"/tmp/px4_lock-{inst}"):
                Path(leftover).unlink(missing_ok=True)


@dataclass(frozen=True)
class TruthSample:
    """One HIL_STATE_QUATERNION: SIH's true state in the swarm frame, stamped on receipt."""

    t: float
    """time.monotonic() at receipt."""
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    yaw_rad: float


@dataclass(frozen=True)
class EstimateSample:
    """One LOCAL_POSITION_NED (PX4's estimate, in its own local frame), stamped on receipt."""

    t: float
    position_local: tuple[float, float, float]
    velocity: tuple[float, float, float]


@dataclass
class TruthRecord:
    truth: list[TruthSample] = field(default_factory=list)
    estimate: list[EstimateSample] = field(default_factory=list)
    global_estimate: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)
    """(receipt time, swarm-frame position) from GLOBAL_POSITION_INT: what the agent flies on."""
    yaw_estimate: list[tuple[float, float]] = field(default_factory=list)


class GroundTruth:
    """Reads one PX4 SITL instance's ground truth and estimate from its SIH display link (a thread).

    `latest` is the newest TruthSample (None before the first); `record` keeps every sample when
    `keep` is set. Stop with close() (also a context manager).
    """

    STREAMS_HZ = ((115, 50.0), (32, 50.0), (33, 50.0), (30, 50.0), (93, -1.0))
    """HIL_STATE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE at 50 Hz; the link's
    200 Hz HIL_ACTUATOR_CONTROLS off (it would crowd the link)."""

    def __init__(self, instance: Px4Instance | int, frame: SwarmFrame, keep: bool = True,
                 on_truth: Callable[[TruthSample], None] | None = None) -> None:
        from pymavlink import mavutil

        port = instance.truth_port if isinstance(instance, Px4Instance) else 19410 + int(instance)
        self.frame = frame
        self.keep = keep
        self.on_truth = on_truth
        self.record = TruthRecord()
        self.latest: TruthSample | None = None
        self.latest_reported: tuple[float, tuple[float, float, float]] | None = None
        """(receipt time, swarm-frame position) of the newest GLOBAL_POSITION_INT: what the agent flies on."""
        self._conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"px4-truth-{port}", daemon=True)
        self._thread.start()

    def _request_streams(self) -> None:
        m = self._conn
        for msg_id, hz in self.STREAMS_HZ:
            m.mav.command_long_send(m.target_system or 1, m.target_component or 1, 511, 0, msg_id,
                                    1e6 / hz if hz > 0 else -1, 0, 0, 0, 0, 0)

    def _run(self) -> None:
        requested_at = -math.inf
        while not self._stop.is_set():
            msg = self._conn.recv_match(blocking=True, timeout=0.2)
            now = time.monotonic()
            if msg is None:
                continue
            kind = msg.get_type()
            # The link streams HIL_STATE_QUATERNION at 25 Hz by itself, the estimate not at all: ask on
            # the first heartbeat, and again every 5 s until the estimate arrives.
            if kind == "HEARTBEAT" and now - requested_at > 5.0 and self.latest_reported is None:
                self._request_streams()
                requested_at = now
            elif kind == "HIL_STATE_QUATERNION":
                q = msg.attitude_quaternion
                yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] * q[2] + q[3] * q[3]))
                p = self.frame.to_ned(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
                s = TruthSample(now, (float(p[0]), float(p[1]), float(p[2])),
                                (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0), yaw)
                self.latest = s
                if self.keep:
                    self.record.truth.append(s)
                if self.on_truth is not None:
                    self.on_truth(s)
            elif kind == "GLOBAL_POSITION_INT":
                p = self.frame.to_ned(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
                self.latest_reported = (now, (float(p[0]), float(p[1]), float(p[2])))
                if self.keep:
                    self.record.global_estimate.append(self.latest_reported)
            elif not self.keep:
                continue
            elif kind == "LOCAL_POSITION_NED":
                self.record.estimate.append(EstimateSample(now, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)))
            elif kind == "ATTITUDE":
                self.record.yaw_estimate.append((now, float(msg.yaw)))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._conn.close()

    def __enter__(self) -> GroundTruth:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def truth_at(record: TruthRecord, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True positions and velocities (len(times), 3) interpolated at monotonic `times`."""
    t = np.array([s.t for s in record.truth])
    p = np.array([s.position for s in record.truth])
    v = np.array([s.velocity for s in record.truth])
    if len(t) < 2:
        nan = np.full((len(times), 3), np.nan)
        return nan, nan.copy()
    return (np.stack([np.interp(times, t, p[:, c], left=np.nan, right=np.nan) for c in range(3)], axis=1),
            np.stack([np.interp(times, t, v[:, c], left=np.nan, right=np.nan) for c in range(3)], axis=1))


class SwarmTruth:
    """The ground truth of several PX4 SITL instances as one backend truth source (sitl/truth.py).

    Each instance's HIL_STATE_QUATERNION arrives on its own thread; every arrival emits a TruthFrame of
    every drone's newest true state (and newest reported position), stamped with the newest receipt:
    the drones' samples in one frame are at most a telemetry period apart. Modes, arming and
    setpoints are not on this link (None / unknown)."""

    def __init__(self, instances: Mapping[int, Px4Instance], frame: SwarmFrame) -> None:
        self.ids = tuple(instances)
        self._observers = Observers()
        self._lock = threading.Lock()
        self.readers = {i: GroundTruth(px, frame, keep=False, on_truth=self._on_sample) for i, px in instances.items()}

    def _on_sample(self, _s: TruthSample) -> None:
        if not self._observers:
            return
        with self._lock:
            latest = [self.readers[i].latest for i in self.ids]
            if any(x is None for x in latest):
                return
            samples = [x for x in latest if x is not None]
            rep = [self.readers[i].latest_reported for i in self.ids]
            t = max(x.t for x in samples)
            n = len(self.ids)
            frame = TruthFrame(
                t=t, sim_t=t, ids=self.ids, position=np.array([x.position for x in samples]),
                velocity=np.array([x.velocity for x in samples]), modes=("UNKNOWN",) * n, armed=(False,) * n,
                setpoint_velocity=(None,) * n, setpoint_age_s=(math.inf,) * n,
                reported_position=None if any(r is None for r in rep) else np.array([r[1] for r in rep if r]),
                reported_age_s=None if any(r is None for r in rep) else np.array([t - r[0] for r in rep if r]))
        self._observers.emit(frame)

    def add(self, fn: Observer) -> Callable[[], None]:
        """Register an observer of TruthFrames (ExternalVehicles' `truth`); returns its remover."""
        return self._observers.add(fn)

    def close(self) -> None:
        for r in self.readers.values():
            r.close()
