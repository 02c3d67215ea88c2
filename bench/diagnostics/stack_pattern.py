"""The batch simulator flown with the full stack's information pattern, one difference at a time.

The batch simulator gives every drone, at every tick, the same instant's measured state of its
neighbours and applies every command in the physics step of its sample. The full stack cannot:
a neighbour's state comes from that neighbour's own tick (over Zenoh, up to a period old), and a
setpoint that reaches the vehicle after its next physics step acts one step (5 ms) later. This
diagnostic replays the demo scenario in the batch with those differences switched on one by one,
so each one's cost in formation error is measured apart from host timing:

    .venv/bin/python -m bench.diagnostics.stack_pattern [--seeds 3,4,5] [--duration 70] [--rows all]

Rows (`--rows` picks a comma-separated subset):
- fresh: the batch as it is (the guard against the same tick's measured states, as the demo's
  batch column);
- previous: each neighbour's state of the previous tick, the position carried forward one period
  with its velocity (what an agent does with a period-old message), the velocity as it was;
- previous-p / previous-q: only the position / only the velocity of the previous tick;
- fresh-independent / previous-independent: as fresh / previous, but with sensor noise drawn
  independently of the noise the neighbour itself flew on (an agent publishes the sample it used;
  this row shows why that matters);
- late-36: a fraction (36 %) of commands picked up one physics step late (the stack's fraction,
  bench.diagnostics.stack_delay);
- stack: previous + late-36 + the guard against the others' previous-tick states.

Instruments sitl.batch in this process only (its SwarmErrors, PointMassPlant and guarded_commands
names); nothing is written to results.json. Per drone: mean |p_i - p_0 - d_i| over t >= 15 s.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import sitl.batch as batch
from agent.config import dump_config
from agent.runtime.guard import GuardSettings, guard_setpoint
from sitl.demo import DEFAULT_SCENARIO, agent_guard
from sitl.plant import PointMassPlant
from sitl.scenario import (
    load_scenario,
    resize_scenario,
    with_duration,
)
from sitl.stack import agent_config

ROWS = ("fresh", "previous", "previous-p", "previous-q", "fresh-independent", "previous-independent",
        "late-36", "stack")
STEADY_FROM_S = 15.0


@dataclass
class Pattern:
    neighbours: str = "fresh"       # fresh | previous | previous-p | previous-q | *-independent
    late_fraction: float = 0.0
    guard_heard: bool = False


class _State:
    """What the instrumented pieces share within one flight."""

    def __init__(self, pattern: Pattern, seed: int, dt: float, noise: tuple[float, float]) -> None:
        self.pattern = pattern
        self.rng = np.random.default_rng([0xB7, seed])
        self.dt = dt
        self.noise = noise
        self.last_sp: np.ndarray | None = None
        self.start: tuple[np.ndarray, np.ndarray] | None = None   # true state at the previous tick
        self.end: tuple[np.ndarray, np.ndarray] | None = None     # true state at this tick
        self.heard: tuple[np.ndarray, np.ndarray] | None = None


STATE: _State | None = None


class _Plant(PointMassPlant):
    """A command picked up one physics step late with probability late_fraction."""

    def step(self, velocity_setpoint: Any, wind: Any, substeps: int = 1) -> None:
        st = STATE
        assert st is not None
        sp = np.array(velocity_setpoint, float).reshape(self.m, 3)
        st.start = (self.position.copy(), self.velocity.copy())
        if st.pattern.late_fraction > 0 and substeps > 1:
            prev = np.zeros_like(sp) if st.last_sp is None else st.last_sp
            late = st.rng.random(self.m) < st.pattern.late_fraction
            super().step(np.where(late[:, None], prev, sp), wind, 1)
            super().step(sp, wind, substeps - 1)
        else:
            super().step(sp, wind, substeps)
        st.last_sp = sp
        st.end = (self.position.copy(), self.velocity.copy())


class _Errors:
    """ξ_p, ξ_q, ε with each neighbour's state as the pattern hears it (own state and leader fresh)."""

    def __init__(self, A: Any, b: Any) -> None:
        self.A, self.b = np.array(A, float), np.array(b, float)
        self.deg = (self.A.sum(axis=1) + self.b)[:, None]
        self.previous: tuple[np.ndarray, np.ndarray] | None = None

    def __call__(self, p: Any, q: Any, p0: Any, q0: Any, d: Any) -> tuple[Any, Any, Any]:
        st = STATE
        assert st is not None
        mode = st.pattern.neighbours
        carried = (p + q * st.dt, q.copy())   # this tick's measurement, as a neighbour hears it next tick
        hp, hq = p, q
        if mode.endswith("-independent"):
            truth = st.end if mode.startswith("fresh") else st.start
            if truth is not None:
                sp, sv = st.noise
                z = st.rng.normal(size=(*p.shape[:-1], 6))
                tp, tq = truth[0].reshape(p.shape), truth[1].reshape(q.shape)
                hq = tq + sv * z[..., 3:]
                hp = tp + sp * z[..., :3] + (hq * st.dt if mode.startswith("previous") else 0.0)
        elif mode != "fresh" and self.previous is not None:
            pp, pq = self.previous
            hp = pp if mode in ("previous", "previous-p") else p
            hq = pq if mode in ("previous", "previous-q") else q
        self.previous = carried
        st.heard = (hp, hq)
        bb = self.b[:, None]
        xi_p = self.deg * (p - d) - self.A @ (hp - d) - bb * p0[..., None, :]
        eps = self.A @ hq + bb * q0[..., None, :]
        return xi_p, self.deg * q - eps, eps


def _guarded(command: Any, p_meas: Any, q_meas: Any, S: int, n: int, guard: GuardSettings) -> Any:
    st = STATE
    assert st is not None and S == 1
    if st.pattern.guard_heard and st.heard is not None:
        P, Q = st.heard[0].reshape(-1, 3), st.heard[1].reshape(-1, 3)
    else:
        P, Q = p_meas, q_meas
    sent = np.empty_like(command)
    for i in range(n):
        others = [(P[j], Q[j]) for j in range(n) if j != i]
        sent[i] = guard_setpoint(command[i], p_meas[i], others, guard).velocity
    return sent


def fly(pattern: Pattern, seed: int, duration_s: float) -> tuple[float, np.ndarray]:
    """(steady error, per-drone mean deviation over t >= 15 s) of the 5-drone demo scenario."""
    global STATE
    scn = with_duration(resize_scenario(load_scenario(DEFAULT_SCENARIO), 5), duration_s)
    guard = _demo_guard(scn)
    STATE = _State(pattern, seed, scn.dt, (scn.sensors.position_noise_m, scn.sensors.velocity_noise_mps))
    saved = batch.SwarmErrors, batch.PointMassPlant, batch.guarded_commands
    # The diagnostic's whole method: the batch's own loop with instrumented building blocks swapped
    # in for one flight and restored after (why it lives in bench/diagnostics, not in a benchmark).
    batch.SwarmErrors, batch.PointMassPlant, batch.guarded_commands = _Errors, _Plant, _guarded  # type: ignore[assignment,misc]
    try:
        r = batch.simulate(scn, seeds=[seed], record=True, guard=guard)
    finally:
        batch.SwarmErrors, batch.PointMassPlant, batch.guarded_commands = saved
    assert r.positions is not None and r.leader is not None and r.offsets is not None
    dev = r.positions - r.leader[:, None] - r.offsets
    steady = r.t >= STEADY_FROM_S
    return float(r.metrics["steady_error_m"]), np.linalg.norm(dev[steady], axis=-1).mean(axis=0)


def _demo_guard(scn: Any) -> GuardSettings:
    """The guard the demo's agents fly: the config the demo writes for drone 1, read back as the
    agent reads it (sitl.demo.agent_guard)."""
    with tempfile.TemporaryDirectory() as tmp:
        scn_path = Path(tmp) / "scenario.yaml"
        scn_path.write_text(Path(DEFAULT_SCENARIO).read_text())
        d = scn.drones[0]
        cfg = agent_config(scn_path, d.id, "pattern", "udpin://127.0.0.1:14540", 7447, list(d.neighbours), scn.rate_hz)
        path = Path(tmp) / "drone.yaml"
        path.write_text(dump_config(cfg))
        return agent_guard(path)


PATTERNS = {
    "fresh": Pattern(),
    "previous": Pattern("previous"),
    "previous-p": Pattern("previous-p"),
    "previous-q": Pattern("previous-q"),
    "fresh-independent": Pattern("fresh-independent"),
    "previous-independent": Pattern("previous-independent"),
    "late-36": Pattern(late_fraction=0.36),
    "stack": Pattern("previous", 0.36, True),
}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="3,4,5")
    ap.add_argument("--duration", type=float, default=70.0)
    ap.add_argument("--rows", default="all", help=f"comma-separated subset of {', '.join(ROWS)}")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    rows = list(ROWS) if a.rows == "all" else a.rows.split(",")
    unknown = set(rows) - set(ROWS)
    if unknown:
        ap.error(f"unknown rows {sorted(unknown)}")
    base = None
    print(f"stack_pattern: 5-drone demo scenario, {a.duration:.0f} s, seeds {seeds}; steady = t >= {STEADY_FROM_S:g} s")
    print(f"{'row':22s} {'steady (m)':>10s} {'vs fresh':>8s}   per drone (m)")
    for name in rows:
        res = [fly(PATTERNS[name], s, a.duration) for s in seeds]
        steady = float(np.mean([x[0] for x in res]))
        per = np.mean([x[1] for x in res], axis=0)
        base = steady if name == "fresh" else base
        rel = f"{steady / base:8.2f}" if base else f"{'':8s}"
        print(f"{name:22s} {steady:10.5f} {rel}   {' '.join(f'{x:.5f}' for x in per)}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
