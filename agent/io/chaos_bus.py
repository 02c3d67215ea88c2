"""A seeded lossy / delaying / clock-skewing wrapper around the agent's Zenoh bus (loopback only).

Enabled only when the agent is started with `--chaos-file FILE` (the chaos runner's agents are;
sitl/stack.py). The file is re-read when it changes (checked at most every RELOAD_S), so the
runner switches faults on and off mid-flight without a control socket:

    {"loss": 0.3, "delay_s": 0.2, "clock_jump_s": 3600.0, "seed": 7, "lie_north_m": 30.0, "stall_s": 0.03}

* loss: probability that an *incoming* sample is dropped (each receiver draws independently, so
  every link loses that share, as a lossy radio does);
* delay_s: every incoming sample is handed to the agent this much later, with the receive time of
  the actual hand-over (a late sample looks as old to the agent as it would on a slow network);
* clock_jump_s: added to the wall-clock `t` of every outgoing STATE (a wall clock that jumped;
  the agent's own staleness judgement runs on the monotonic clock and is unaffected by design);
* lie_north_m: added to the north position of every outgoing STATE (a drone that lies about where
  it is, or whose GPS is wrong while it flies on its own estimate);
* stall_s: every drain of the bus (once per control tick) sleeps this long: a throttled CPU.

The wrapper refuses any non-loopback Zenoh endpoint: it exists for tests on one machine, and a
fault must never be injected into a real swarm by a stray option.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import random
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agent.runtime.types import StateMsg

log = logging.getLogger("ddsmc.chaos")

RELOAD_S = 0.2
_LOOPBACK = ("127.0.0.1", "localhost", "[::1]")


class ChaosError(ValueError):
    """A chaos spec that must not be used (bad values, or a non-loopback endpoint)."""


@dataclass(frozen=True)
class ChaosSpec:
    loss: float = 0.0
    delay_s: float = 0.0
    clock_jump_s: float = 0.0
    seed: int = 0
    lie_north_m: float = 0.0
    stall_s: float = 0.0

    @classmethod
    def parse(cls, data: Any) -> ChaosSpec:
        """Strict: a typo in a fault file must fail loudly, not inject nothing."""
        if not isinstance(data, dict):
            raise ChaosError(f"chaos spec must be a JSON object, got {type(data).__name__}")
        unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ChaosError(f"unknown chaos keys {sorted(unknown)}")
        try:
            spec = cls(loss=float(data.get("loss", 0.0)), delay_s=float(data.get("delay_s", 0.0)),
                       clock_jump_s=float(data.get("clock_jump_s", 0.0)), seed=int(data.get("seed", 0)),
                       lie_north_m=float(data.get("lie_north_m", 0.0)), stall_s=float(data.get("stall_s", 0.0)))
        except (TypeError, ValueError) as exc:
            raise ChaosError(f"bad chaos value: {exc}") from None
        if not 0.0 <= spec.loss <= 1.0:
            raise ChaosError(f"loss {spec.loss} not in [0, 1]")
        if not 0.0 <= spec.delay_s <= 10.0:
            raise ChaosError(f"delay_s {spec.delay_s} not in [0, 10]")
        if not abs(spec.clock_jump_s) < 1e9:
            raise ChaosError(f"clock_jump_s {spec.clock_jump_s} out of range")
        if not abs(spec.lie_north_m) <= 1000.0:
            raise ChaosError(f"lie_north_m {spec.lie_north_m} not in [-1000, 1000]")
        if not 0.0 <= spec.stall_s <= 1.0:
            raise ChaosError(f"stall_s {spec.stall_s} not in [0, 1]")
        return spec


def check_loopback(endpoints: list[str]) -> None:
    for ep in endpoints:
        host = ep.split("/", 1)[-1].rsplit(":", 1)[0]
        if host not in _LOOPBACK:
            raise ChaosError(f"chaos injection refused: endpoint {ep!r} is not loopback")


class ChaosBus:
    """Same surface as ZenohBus (publish, subscribe, close, counters); faults per the spec file."""

    def __init__(self, inner: Any, path: Path, loop: Any, clock: Callable[[], float] = time.monotonic) -> None:
        self.inner = inner
        self.path = path
        self.loop = loop
        self.clock = clock
        self.spec = ChaosSpec()
        self._rng = random.Random(0)
        self._mtime: float | None = None
        self._checked = -1e9
        self.dropped = 0
        self.delayed = 0
        self._reload(force=True)

    # ZenohBus counters and state read by the app/tests
    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def _reload(self, force: bool = False) -> None:
        now = self.clock()
        if not force and now - self._checked < RELOAD_S:
            return
        self._checked = now
        try:
            mtime = self.path.stat().st_mtime_ns
        except OSError:
            return  # no file (yet): keep the current spec
        if mtime == self._mtime:
            return
        self._mtime = mtime
        try:
            spec = ChaosSpec.parse(json.loads(self.path.read_text() or "{}"))
        except (ChaosError, json.JSONDecodeError, OSError) as exc:
            log.error("chaos spec %s ignored: %s", self.path, exc)
            return
        if spec != self.spec:
            log.warning("chaos: %s", spec)
            self._rng = random.Random(spec.seed)
        self.spec = spec

    def publish(self, key: str, msg: Any) -> None:
        self._reload()
        if self.spec.clock_jump_s and isinstance(msg, StateMsg):
            msg = dataclasses.replace(msg, t=msg.t + self.spec.clock_jump_s)
        if self.spec.lie_north_m and isinstance(msg, StateMsg):
            n, e, d = msg.position
            msg = dataclasses.replace(msg, position=(n + self.spec.lie_north_m, e, d))
        self.inner.publish(key, msg)

    def drain(self) -> int:
        if self.spec.stall_s > 0:
            time.sleep(self.spec.stall_s)  # the whole tick is late by this: a throttled CPU
        out: int = self.inner.drain()
        return out

    def subscribe(self, key_expr: str, handler: Callable[[Any, float], None],
                  accept: Callable[[Any], bool] | None = None, **options: Any) -> None:
        """As ZenohBus.subscribe; `options` (queue, newer, ...) pass through unchanged."""
        def faulty(msg: Any, recv_t: float) -> None:  # event-loop thread (ZenohBus drains there)
            self._reload()
            s = self.spec
            if s.loss and self._rng.random() < s.loss:
                self.dropped += 1
                return
            if s.delay_s > 0:
                self.delayed += 1
                self.loop.call_later(s.delay_s, lambda: handler(msg, self.clock()))
                return
            handler(msg, recv_t)

        self.inner.subscribe(key_expr, faulty, accept, **options)

    def close(self) -> None:
        self.inner.close()


def maybe_wrap(bus: Any, endpoints: list[str], loop: Any, path: str | None) -> Any:
    """The bus itself without a chaos file; with one, a ChaosBus (loopback endpoints only)."""
    if not path:
        return bus
    check_loopback(endpoints)
    log.warning("chaos injection enabled from %s", path)
    return ChaosBus(bus, Path(path), loop)
