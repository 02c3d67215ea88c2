"""Start and stop real PX4 SITL (SIH) instances for the optional tests that fly against real PX4.

The PX4 build lives beside the checkout in ../shared/px4-sitl (not part of the product); tests that
use it skip where it is absent. Instance i sends MAVLink to 127.0.0.1:14540+i (MAVSDK:
`udpin://0.0.0.0:14540+i`). Slots are picked among 1..9 by checking PX4's lock file and every
port the instance binds, so two test runs on one machine never share an instance.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PX4_DIR = REPO / ".." / "shared" / "px4-sitl"
READY_TIMEOUT_S = 30.0


def px4_available() -> bool:
    return (PX4_DIR / "bin" / "px4").exists()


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
    """n PX4 instance numbers (1..9: PX4 maps > 9 onto one shared port) nobody else is using."""
    found = []
    for i in range(9, 0, -1):
        ports = (14540 + i, 14580 + i, 18570 + i, 19450 + i, 19410 + i, 14280 + i, 13030 + i)
        if not Path(f"/tmp/px4_lock-{i}").exists() and all(_port_free(p) for p in ports):
            found.append(i)
            if len(found) == n:
                return sorted(found)
    raise LookupError(f"only {len(found)} free PX4 SITL instance slots, need {n}")


@dataclass(frozen=True)
class Px4Instance:
    instance: int
    log: Path

    @property
    def port(self) -> int:
        return 14540 + self.instance

    @property
    def url(self) -> str:
        return f"udpin://0.0.0.0:{self.port}"

    @property
    def truth_port(self) -> int:
        """SIH's display link (PX4 sends to 127.0.0.1:19410+i), which streams its ground truth."""
        return 19410 + self.instance


def _bin_dir(root: Path) -> Path:
    # The shared folder is read-only and its px4-* command aliases are plain files: build a bin
    # folder with the binary and real symlinks, which is what PX4's startup scripts expect.
    bindir = root / "bin"
    bindir.mkdir(parents=True, exist_ok=True)
    shutil.copy2(PX4_DIR / "bin" / "px4", bindir / "px4")
    (bindir / "px4").chmod(0o755)
    for f in (PX4_DIR / "bin").iterdir():
        if f.name.startswith("px4-") and not (bindir / f.name).exists():
            if f.name.endswith(".sh"):
                shutil.copy2(f, bindir / f.name)
            else:
                (bindir / f.name).symlink_to("px4")
    return bindir


@contextmanager
def px4_instances(root: Path, homes: list[tuple[float, float, float] | None]) -> Iterator[list[Px4Instance]]:
    """One PX4 SITL+SIH per entry of `homes` (lat, lon, AMSL; None = PX4's default home), all ready.

    PX4_HOME_LAT/LON/ALT are read by PX4's px4-rc.sihsim into SIH_LOC_*: that is how a swarm gets
    vehicles that power up metres apart, as on a real field, instead of all on one spot.
    """
    bindir = _bin_dir(root)
    insts = free_instances(len(homes))
    procs: list[tuple[subprocess.Popen[bytes], Px4Instance]] = []
    try:
        for inst, home in zip(insts, homes, strict=True):
            work = root / f"w{inst}"
            work.mkdir(exist_ok=True)
            log = root / f"px4-{inst}.log"
            env = {**os.environ, "HEADLESS": "1", "PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim"}
            if home is not None:
                env |= {"PX4_HOME_LAT": f"{home[0]:.8f}", "PX4_HOME_LON": f"{home[1]:.8f}",
                        "PX4_HOME_ALT": f"{home[2]:.2f}"}
            with log.open("w") as out:
                proc = subprocess.Popen([str(bindir / "px4"), "-i", str(inst), "-d", str(PX4_DIR.resolve() / "etc")],
                                        cwd=work, env=env, stdout=out, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, start_new_session=True)
            procs.append((proc, Px4Instance(inst, log)))
        deadline = time.monotonic() + READY_TIMEOUT_S
        for proc, px in procs:
            while "Ready for takeoff" not in px.log.read_text(errors="replace"):
                if proc.poll() is not None:
                    raise RuntimeError(f"PX4 {px.instance} exited: {px.log.read_text(errors='replace')[-2000:]}")
                if time.monotonic() > deadline:
                    raise TimeoutError(f"PX4 {px.instance} not ready within {READY_TIMEOUT_S:.0f} s")
                time.sleep(0.1)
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


class SihTruth:
    """SIH's ground truth of one instance, from HIL_STATE_QUATERNION on its display link (a thread):
    `samples` holds (time.monotonic(), altitude AMSL m, vertical velocity m/s NED) at ~50 Hz."""

    def __init__(self, instance: Px4Instance) -> None:
        from pymavlink import mavutil

        self.samples: list[tuple[float, float, float]] = []
        self._conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{instance.truth_port}", source_system=250)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"sih-truth-{instance.instance}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        asked = False
        while not self._stop.is_set():
            m = self._conn.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            if m.get_type() == "HEARTBEAT" and not asked:  # HIL_STATE_QUATERNION at 50 Hz, actuators off
                for msg_id, interval_us in ((115, 20_000), (93, -1)):
                    self._conn.mav.command_long_send(self._conn.target_system or 1, self._conn.target_component or 1,
                                                     511, 0, msg_id, interval_us, 0, 0, 0, 0, 0)
                asked = True
            elif m.get_type() == "HIL_STATE_QUATERNION":
                self.samples.append((time.monotonic(), m.alt * 1e-3, m.vz * 1e-2))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._conn.close()
