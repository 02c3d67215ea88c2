"""Start and stop real PX4 SITL (SIH) instances for the optional tests that fly against real PX4.

The PX4 build lives beside the checkout in ../shared/px4-sitl (not part of the product); tests that
use it skip where it is absent. Starting and stopping is sitl/px4.py's (free slots among 1..9,
ready on "Ready for takeoff"); this module adds SIH's altitude truth for the compare suite.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sitl import px4 as sitl_px4
from sitl.px4 import Px4Build, Px4Instance

REPO = Path(__file__).resolve().parents[2]
PX4_DIR = REPO / ".." / "shared" / "px4-sitl"
__all__ = ["PX4_DIR", "Px4Instance", "SihTruth", "px4_available", "px4_instances"]


def px4_available() -> bool:
    return (PX4_DIR / "bin" / "px4").exists()


@contextmanager
def px4_instances(root: Path, homes: list[tuple[float, float, float] | None]) -> Iterator[list[Px4Instance]]:
    """One PX4 SITL+SIH of ../shared/px4-sitl per entry of `homes`, all ready (sitl/px4.py)."""
    with sitl_px4.px4_instances(Px4Build.find(PX4_DIR), root, homes) as instances:
        yield instances


class SihTruth:
    """SIH's ground truth of one instance, from HIL_STATE_QUATERNION on its display link (a thread):
    `samples` holds (time.monotonic(), altitude AMSL m, vertical velocity m/s NED) at ~50 Hz,
    `north` (time.monotonic(), north velocity m/s) from the same messages."""

    def __init__(self, instance: Px4Instance) -> None:
        from pymavlink import mavutil

        self.samples: list[tuple[float, float, float]] = []
        self.north: list[tuple[float, float]] = []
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
                now = time.monotonic()
                self.samples.append((now, m.alt * 1e-3, m.vz * 1e-2))
                self.north.append((now, m.vx * 1e-2))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._conn.close()
