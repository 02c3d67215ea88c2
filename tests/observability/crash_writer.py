"""An agent-like process for the crash test: the stepped swarm in formation, drone 2's tick records
into its FlightLog at a real-time 50 Hz. Prints `tick N` after each tick (flushed) so the parent
knows how far it got before it SIGKILLs us."""

from __future__ import annotations

import sys
import time

from agent.io.flight_log import FlightLog
from tests.observability.flights import in_formation


def main(flight_dir: str, seconds: float) -> None:
    swarm = in_formation()
    core = swarm.cores[2]
    logger = FlightLog(flight_dir, 2, "crash-flight", core.controller_info(), core.controller_snapshot(),
                       neighbours=core.s.neighbours)
    dt = swarm.dt
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        swarm.step()
        logger.put(swarm.outputs[2])
        k += 1
        print(f"tick {k}", flush=True)
        time.sleep(max(0.0, t0 + k * dt - time.monotonic()))
    logger.close()


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]))
