"""An agent-like process for the crash test: a real-time 50 Hz loop over DroneController with
synthetic neighbours, wrapped in RecordingController + FlightLogger. Prints `tick N` after each
tick (flushed) so the parent knows how far it got before it SIGKILLs us."""

from __future__ import annotations

import sys
import time

import numpy as np

from agent.control.drone import DroneController
from agent.io.flight_log import FlightLogger, RecordingController


def main(flight_dir: str, seconds: float) -> None:
    dt = 0.02
    offsets = {1: np.array([0.0, 0.0, 0.0]), 2: np.array([-3.0, 3.0, 0.0]), 3: np.array([-3.0, -3.0, 0.0])}
    logger = FlightLogger(flight_dir, 2, "crash-flight", neighbours=(1, 3))
    ctrl = RecordingController(DroneController(2, "ddsmc", {}, dt), logger)
    p, q = np.array([1.0, 2.0, -10.0]), np.zeros(3)
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        s = k * dt
        lead = (np.array([np.sin(0.2 * s), 0.5 * s, -10.0]), np.array([0.2 * np.cos(0.2 * s), 0.5, 0.0]))
        nbs = {1: (lead[0] + offsets[1] + 0.1 * np.sin(s), lead[1]), 3: (lead[0] + offsets[3], lead[1])}
        cmd = ctrl.step((p, q), nbs, lead, offsets)
        q = q + (cmd.velocity - q) * (dt / 0.25)
        p = p + q * dt
        k += 1
        print(f"tick {k}", flush=True)
        time.sleep(max(0.0, t0 + k * dt - time.monotonic()))
    logger.close()


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]))
