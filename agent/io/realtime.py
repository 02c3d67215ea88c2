"""What keeps the agent's loop on time on a shared host, and safe when it is not.

- `sleep_until`: wake at a deadline, not up to a millisecond after it (asyncio waits in whole ms).
- `freeze_startup_objects`: keep the cyclic collector from walking every start-up object at once.
- `LoopWatchdog`: a thread that zeroes MAVSDK's re-sent setpoint when the loop stops ticking.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import threading
import time
from collections.abc import Callable
from typing import Protocol

from agent.runtime.loop import loop_stalled

log = logging.getLogger("ddsmc.agent")


async def sleep_until(deadline: float, clock: Callable[[], float], margin_s: float) -> None:
    """Return at `deadline` (on `clock`), not up to a millisecond after it.

    asyncio's selector waits in whole milliseconds, rounded up (selectors.EpollSelector), so
    `asyncio.sleep(x)` wakes 0-1 ms late even on an idle host. The wait is awaited in the loop
    up to `margin_s` before the deadline (other tasks run meanwhile) and the rest slept in this
    thread: nanosleep, GIL released, no CPU spent; the loop has nothing due in that stretch but
    the tick (Zenoh and telemetry are polled by the tick; MAVSDK's threads run on). margin_s = 0:
    asyncio alone."""
    remaining = deadline - clock()
    # Always yield once: a loop that overruns every tick must still let tasks and callbacks run.
    await asyncio.sleep(remaining - margin_s if remaining > margin_s else 0)
    remaining = deadline - clock()
    if remaining > 0:
        if margin_s > 0:
            time.sleep(remaining)
        else:
            await asyncio.sleep(remaining)


def freeze_startup_objects() -> None:
    """Move everything alive now out of the cyclic collector's reach (call once start-up is done).

    Modules, MAVSDK/Zenoh/Rerun objects and the config live for the whole process. Otherwise the
    first full (gen 2) collection walks all of it, and in a swarm it comes due at the same flight
    time in every agent (same allocation rate): measured as a simultaneous ~0.5 s stall of all 9
    agents ~14 s into formation (docs/decisions/0021). Used by the agent, the leader and the
    full-stack harness's process.
    """
    gc.collect()
    gc.freeze()


class ZeroableLink(Protocol):
    def zero_velocity_from_thread(self) -> bool: ...


class WatchdogStats(Protocol):
    watchdog_trips: int


class LoopWatchdog(threading.Thread):
    """Zeroes the streamed setpoint when the control loop has not ticked for stall_s."""

    def __init__(self, stall_s: float, link: ZeroableLink, stats: WatchdogStats) -> None:
        super().__init__(name="loop-watchdog", daemon=True)
        self.stall_s = stall_s
        self.link = link
        self.stats = stats
        self.last_tick: float | None = None
        self._halt = threading.Event()
        self._tripped = False

    def run(self) -> None:
        while not self._halt.wait(self.stall_s / 4):
            if loop_stalled(self.last_tick, time.monotonic(), self.stall_s):
                if not self._tripped and self.link.zero_velocity_from_thread():
                    self.stats.watchdog_trips += 1
                    log.error("control loop stalled > %.2f s: setpoint zeroed by the watchdog", self.stall_s)
                self._tripped = True
            else:
                self._tripped = False

    def stop(self) -> None:
        self._halt.set()
