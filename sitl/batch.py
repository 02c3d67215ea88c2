"""Batch simulator: fly a whole scenario (every seed at once) through the pure plant, wind and law.

All seeds and drones are stacked along one axis (m = S·n) so the plant, the wind and the
controller each take a few array operations per step, whatever the swarm size.
Sensor noise is drawn per seed from its own generator, so a seed's flight does not depend on
which other seeds share the batch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agent.control.errors import SwarmErrors
from agent.control.factory import LawFactory, make_law
from agent.control.law import CommandLimits, LawInputs
from agent.runtime.guard import GuardSettings, guard_setpoint
from sitl.metrics import flight_metrics, formation_error
from sitl.plant import PointMassPlant
from sitl.scenario import Scenario, leader_trajectory
from sitl.wind import WindBatch, WindField

FloatArray = NDArray[np.float64]
NOISE_CHUNK = 500


@dataclass
class BatchResult:
    scenario: Scenario
    controller: str
    t: FloatArray                      # (N,)
    errors: FloatArray                 # (S, N) formation error per seed
    metrics: dict[str, Any]
    positions: FloatArray | None = None   # (N, n, 3) seed 0, true
    leader: FloatArray | None = None      # (N, 3)
    offsets: FloatArray | None = None     # (N, n, 3)
    phi: FloatArray | None = None         # (N, n, 6) seed 0
    d_hat: FloatArray | None = None       # (N, n, 6) seed 0
    commands: FloatArray | None = None    # (N, n, 3) seed 0
    extra: dict[str, Any] = field(default_factory=dict)


def simulate(scenario: Scenario, controller: str | None = None, gains: dict[str, Any] | None = None,
             seeds: list[int] | None = None, record: bool = False,
             progress: Callable[[float], None] | None = None,
             guard: GuardSettings | None = None, law_factory: LawFactory | None = None) -> BatchResult:
    """Fly `scenario` for every seed at once; the formation error of each seed, and its metrics.

    `guard`: pass each drone's command through the agents' last filter (agent/runtime/guard.py:
    separation barrier against the other drones' measured states of the same tick, geofence,
    limits) before the plant, as the full stack does. None (the default, and the experiment CLI's):
    the paper's controller alone. The demo compares its stack with the guarded batch, like with like.
    `law_factory`: what builds the law instead of make_law (a research variant, sitl/ablation.py).
    """
    kind = controller or scenario.controller.type
    gains = scenario.controller.gains if gains is None else gains
    seeds = list(scenario.seeds if seeds is None else seeds)
    S, n = len(seeds), len(scenario.drones)
    m = S * n
    dt = scenario.dt
    sub = scenario.substeps
    N = round(scenario.duration_s * scenario.rate_hz) + 1

    graph = scenario.graph()
    A, b = graph.adjacency, graph.leader_links
    deg = np.tile(graph.degrees, S)
    # The graph is fixed for the flight: its degree vector and neighbour lists are computed once.
    errors_of = SwarmErrors(A, b)
    formation = scenario.formation()
    traj = leader_trajectory(scenario)
    ids = list(scenario.ids)

    p0_start, _ = traj.state(0.0)
    start = np.array([d.start_m for d in scenario.drones], float) + p0_start
    plant = PointMassPlant([scenario.plant_for(i) for _ in seeds for i in ids], dt / sub,
                           position=np.tile(start, (S, 1)))
    wind = WindBatch([WindField(scenario.wind_params(), s) for s in seeds])
    limits = CommandLimits(scenario.limits.max_speed_mps, scenario.limits.max_vertical_speed_mps)
    law = (law_factory or make_law)(kind, gains, m, dt, limits)
    rngs = [np.random.default_rng([0x5E5, s]) for s in seeds]
    sp, sv = scenario.sensors.position_noise_m, scenario.sensors.velocity_noise_mps

    changes = sorted(scenario.plant_changes, key=lambda c: c.t_s)
    next_change = 0
    t_arr = np.arange(N) * dt
    errors = np.empty((S, N))
    rec = record
    if rec:
        pos_r, off_r, cmd_r = np.empty((N, n, 3)), np.empty((N, n, 3)), np.empty((N, n, 3))
        lead_r = np.empty((N, 3))
        phi_r, dh_r = np.full((N, n, 6), np.nan), np.full((N, n, 6), np.nan)

    phi_max = 0.0
    d_max = 0.0
    report_every = max(1, round(scenario.rate_hz))
    # The loop below is per-step Python around a few array operations, so what it does not
    # recompute is what it saves: ξ_d only when the offsets change, the noise scaled once per chunk,
    # the formation error once per chunk over the stored states. Each value is computed by the
    # same operations as one step at a time (tests/sim/test_batch_identical.py pins them).
    blk = min(NOISE_CHUNK, N)
    pos_blk, p0_blk, d_blk = np.empty((blk, S, n, 3)), np.empty((blk, 3)), np.empty((blk, n, 3))
    d_key = b""
    xi_d_all = np.empty((m, 3))
    for k in range(N):
        t = k * dt
        j = k % NOISE_CHUNK
        if progress is not None and k % report_every == 0:
            progress(t)
        while next_change < len(changes) and changes[next_change].t_s <= t + 1e-9:
            ch = changes[next_change]
            idx = [s_i * n + ids.index(i) for s_i in range(S) for i in ch.drones]
            plant.set_params([scenario.plant_change_params(ch, i) for _ in range(S) for i in ch.drones], idx)
            next_change += 1
        p0, q0 = traj.state(t)
        d = formation.offsets(t)
        if d.tobytes() != d_key:
            # Compared as bytes, not values: -0.0 == 0.0 but could give a differently signed zero.
            # Laws do not write into their inputs (deg is shared across steps the same way).
            d_key = d.tobytes()
            xi_d_all = np.tile(graph.degrees[:, None] * d - A @ d, (S, 1))
        p_true = plant.position.reshape(S, n, 3)
        pos_blk[j], p0_blk[j], d_blk[j] = p_true, p0, d
        if j == 0:
            # Drawn per seed in chunks: the same stream as one draw per step, far fewer calls.
            rows = min(NOISE_CHUNK, N - k)
            # Scaled here, once per chunk (the same products as per step); the unscaled draw is dropped.
            chunk = np.stack([r.normal(size=(rows, n, 6)) for r in rngs], axis=1)
            p_noise, q_noise = sp * chunk[..., :3], sv * chunk[..., 3:]
            del chunk
        if j == rows - 1:
            # Chunk complete (or the last step): the true formation error of every step in it.
            k0 = k - j
            errors[:, k0:k + 1] = formation_error(pos_blk[:rows], p0_blk[:rows, None, :], d_blk[:rows, None]).T
        p_meas = p_true + p_noise[j]
        q_meas = plant.velocity.reshape(S, n, 3) + q_noise[j]
        xi_p, xi_q, eps = errors_of(p_meas, q_meas, p0, q0, d)
        out = law.step(LawInputs(xi_p=xi_p.reshape(m, 3), xi_q=xi_q.reshape(m, 3), eps=eps.reshape(m, 3),
                                 deg=deg, xi_d=xi_d_all))
        if "phi" in out.diagnostics:
            phi_max = max(phi_max, float(np.abs(out.diagnostics["phi"]).max()))
            d_max = max(d_max, float(np.abs(out.diagnostics["d_hat"]).max()))
        if rec:
            pos_r[k], lead_r[k], off_r[k], cmd_r[k] = p_true[0], p0, d, out.command[:n]
            if "phi" in out.diagnostics:
                phi_r[k], dh_r[k] = out.diagnostics["phi"][:n], out.diagnostics["d_hat"][:n]
        if k == N - 1:
            break
        w = wind.velocity(p_true, t).reshape(m, 3)
        sent = out.command if guard is None else guarded_commands(out.command, p_meas.reshape(m, 3),
                                                                   q_meas.reshape(m, 3), S, n, guard)
        plant.step(sent, w, substeps=sub)

    gust_times = [g.t_s for g in scenario.wind.all_gusts()]
    metrics = flight_metrics(t_arr, errors, seeds, scenario.event_times(),
                             [c.t_s for c in scenario.formation_changes], gust_times, scenario.duration_s)
    metrics["controller"] = kind
    metrics["scenario"] = scenario.name
    metrics["seeds"] = seeds
    res = BatchResult(scenario=scenario, controller=kind, t=t_arr, errors=errors, metrics=metrics,
                      extra={"phi_max": phi_max, "d_hat_max": d_max})
    if rec:
        res.positions, res.leader, res.offsets = pos_r, lead_r, off_r
        res.phi, res.d_hat, res.commands = phi_r, dh_r, cmd_r
    return res


def guarded_commands(command: FloatArray, p_meas: FloatArray, q_meas: FloatArray, S: int, n: int,
                     guard: GuardSettings) -> FloatArray:
    """Each drone's command through `guard_setpoint`, against the other drones of its own seed.

    The agent guards against what it hears of the others: their reported (noisy) states, up to a
    period old; here the same tick's measured states, the closest the batch has."""
    sent = np.empty_like(command)
    pm, qm = p_meas.tolist(), q_meas.tolist()
    for s in range(S):
        base = s * n
        for i in range(n):
            others = [(pm[base + j], qm[base + j]) for j in range(n) if j != i]
            sent[base + i] = guard_setpoint(command[base + i], p_meas[base + i], others, guard).velocity
    return sent
