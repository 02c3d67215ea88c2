"""Batch simulator: fly a whole scenario (every seed at once) through the pure plant, wind and law.

All seeds and drones are stacked along one axis (m = S·n) so the plant, the wind and the
controller each take a few array operations per step, whatever the swarm size.

What each drone's law sees is what its agent would: the autopilot's estimate (the truth plus the
scenario's estimate-error process, sitl/estimate.py, drawn per seed from its own stream so a seed's
flight does not depend on which other seeds share the batch), its own velocity made consistent with
its position (agent/runtime/velocity_consistency.py), the others' states as they publish them. PX4's
velocity loop acts on the same estimate. The formation error is reported on the truth (`errors`,
the metrics) and on the estimates the drones fly on (`errors_estimate`, metrics["estimate"]).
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
from agent.runtime.guard import GuardSettings, clamp, guard_setpoint
from agent.runtime.velocity_consistency import VelocityConsistency
from sitl.estimate import EstimateErrors
from sitl.metrics import flight_metrics, formation_error
from sitl.plant import PointMassPlant
from sitl.scenario import Scenario, leader_trajectory
from sitl.wind import WindBatch, WindField

FloatArray = NDArray[np.float64]
CHUNK = 500


@dataclass
class BatchResult:
    scenario: Scenario
    controller: str
    t: FloatArray                      # (N,)
    errors: FloatArray                 # (S, N) formation error per seed, on the truth
    metrics: dict[str, Any]
    errors_estimate: FloatArray | None = None  # (S, N) the same on the drones' estimates
    positions: FloatArray | None = None   # (N, n, 3) seed 0, true
    positions_estimate: FloatArray | None = None  # (N, n, 3) seed 0, what the drones fly on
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
    # Each seed flies its own variation of the scenario (start positions, gust times; Scenario.for_seed).
    per_seed = [scenario.for_seed(s) for s in seeds]
    start = np.concatenate([np.array([d.start_m for d in sc.drones], float) + p0_start for sc in per_seed])
    plant = PointMassPlant([scenario.plant_for(i) for _ in seeds for i in ids], dt / sub, position=start)
    wind = WindBatch([WindField(sc.wind_params(), s) for sc, s in zip(per_seed, seeds, strict=True)])
    limits = CommandLimits(scenario.limits.max_speed_mps, scenario.limits.max_vertical_speed_mps)
    law = (law_factory or make_law)(kind, gains, m, dt, limits)
    estimate = EstimateErrors([scenario.estimate_params()] * m, dt, seeds, groups=np.repeat(np.arange(S), n))
    consistency = VelocityConsistency(scenario.controller.velocity_consistency_s, m)
    feed_forward = scenario.controller.velocity_feedforward

    changes = sorted(scenario.plant_changes, key=lambda c: c.t_s)
    next_change = 0
    t_arr = np.arange(N, dtype=np.float64) * dt
    errors = np.empty((S, N))
    errors_est = np.empty((S, N))
    rec = record
    if rec:
        pos_r, off_r, cmd_r = np.empty((N, n, 3)), np.empty((N, n, 3)), np.empty((N, n, 3))
        est_r = np.empty((N, n, 3))
        lead_r = np.empty((N, 3))
        phi_r, dh_r = np.full((N, n, 6), np.nan), np.full((N, n, 6), np.nan)

    phi_max = 0.0
    d_max = 0.0
    # How often the estimates sit at their projection bounds: a bound that holds them there most of
    # the time is doing the work, not the adaptation (the robustness sweep's "bounded" check).
    lg = getattr(law, "gains", None)
    bounds = getattr(lg, "phi_bounds", None)
    eso_limit = getattr(lg, "eso_limit", None)
    at_bound = [0, 0, 0]  # phi samples at a bound, d_hat samples at the limit, samples
    report_every = max(1, round(scenario.rate_hz))
    # The loop below is per-step Python around a few array operations, so what it does not
    # recompute is what it saves: ξ_d only when the offsets change, the formation errors once per
    # chunk over the stored states.
    blk = min(CHUNK, N)
    pos_blk, est_blk = np.empty((blk, S, n, 3)), np.empty((blk, S, n, 3))
    p0_blk, d_blk = np.empty((blk, 3)), np.empty((blk, n, 3))
    d_key = b""
    xi_d_all = np.empty((m, 3))
    for k in range(N):
        t = k * dt
        j = k % CHUNK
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
        e_p, e_v = estimate.step(plant.velocity)
        p_flat = plant.position + e_p
        q_flat = consistency.update(p_flat, plant.velocity + e_v, dt)
        p_meas, q_meas = p_flat.reshape(S, n, 3), q_flat.reshape(S, n, 3)
        pos_blk[j], est_blk[j], p0_blk[j], d_blk[j] = p_true, p_meas, p0, d
        rows = min(CHUNK, N - (k - j))
        if j == rows - 1:
            # Chunk complete (or the last step): the formation errors of every step in it.
            k0 = k - j
            errors[:, k0:k + 1] = formation_error(pos_blk[:rows], p0_blk[:rows, None, :], d_blk[:rows, None]).T
            errors_est[:, k0:k + 1] = formation_error(est_blk[:rows], p0_blk[:rows, None, :], d_blk[:rows, None]).T
        xi_p, xi_q, eps = errors_of(p_meas, q_meas, p0, q0, d)
        out = law.step(LawInputs(xi_p=xi_p.reshape(m, 3), xi_q=xi_q.reshape(m, 3), eps=eps.reshape(m, 3),
                                 deg=deg, xi_d=xi_d_all))
        if "phi" in out.diagnostics:
            phi_d, dh_d = out.diagnostics["phi"], out.diagnostics["d_hat"]
            phi_max = max(phi_max, float(np.abs(phi_d).max()))
            d_max = max(d_max, float(np.abs(dh_d).max()))
            if k % 5 == 0:  # sampled at 10 Hz: the fraction, not every step, is what is reported
                pr = phi_d[:, :3]
                if bounds is not None:
                    at_bound[0] += int(np.count_nonzero((pr <= bounds[0] + 1e-9) | (pr >= bounds[1] - 1e-9)))
                if eso_limit is not None:
                    at_bound[1] += int(np.count_nonzero(np.abs(dh_d[:, :3]) >= eso_limit - 1e-9))
                at_bound[2] += pr.size
        if rec:
            pos_r[k], lead_r[k], off_r[k], cmd_r[k] = p_true[0], p0, d, out.command[:n]
            est_r[k] = p_meas[0]
            if "phi" in out.diagnostics:
                phi_r[k], dh_r[k] = out.diagnostics["phi"][:n], out.diagnostics["d_hat"][:n]
        if k == N - 1:
            break
        w = wind.velocity(p_true, t).reshape(m, 3)
        # PX4 flies its velocity estimate, which runs ahead of the reported position's motion by the
        # filter's bias: commanding law + bias makes the reported position move as the law asked.
        if not feed_forward:
            sent = out.command if guard is None else guarded_commands(out.command, p_flat, q_flat, S, n, guard)
        elif guard is None:
            sent = clamped(out.command + consistency.bias, limits)
        else:  # the guard clamps it, as the agent's does
            sent = guarded_commands(out.command + consistency.bias, p_flat, q_flat, S, n, guard)
        plant.step(sent, w, substeps=sub, velocity_error=e_v)

    seed_events = [(sc.event_times(), [g.t_s for g in sc.wind.all_gusts()]) for sc in per_seed]
    # The seed-mean curve has every seed's events in it: judged up to the earliest, from the earliest gust.
    events = sorted({e for ev, _ in seed_events for e in ev})
    gust_times = sorted({g for _, gu in seed_events for g in gu})
    changes_t = [c.t_s for c in scenario.formation_changes]
    metrics = flight_metrics(t_arr, errors, seeds, events, changes_t, gust_times, scenario.duration_s, seed_events)
    metrics["estimate"] = flight_metrics(t_arr, errors_est, seeds, events, changes_t, gust_times, scenario.duration_s,
                                         seed_events)
    metrics["controller"] = kind
    metrics["scenario"] = scenario.name
    metrics["seeds"] = seeds
    res = BatchResult(scenario=scenario, controller=kind, t=t_arr, errors=errors, metrics=metrics,
                      errors_estimate=errors_est, extra={"phi_max": phi_max, "d_hat_max": d_max,
                             "phi_at_bound": at_bound[0] / at_bound[2] if at_bound[2] else 0.0,
                             "d_hat_at_limit": at_bound[1] / at_bound[2] if at_bound[2] else 0.0})
    if rec:
        res.positions, res.leader, res.offsets = pos_r, lead_r, off_r
        res.positions_estimate = est_r
        res.phi, res.d_hat, res.commands = phi_r, dh_r, cmd_r
    return res


def clamped(command: FloatArray, limits: CommandLimits) -> FloatArray:
    """The law's limits applied again after the feed-forward, by the function the agent's guard applies
    them with (agent/runtime/guard.py `clamp`), only on the rows that exceed them."""
    h = np.hypot(command[:, 0], command[:, 1])
    over = np.flatnonzero((h > limits.max_speed_mps) | (np.abs(command[:, 2]) > limits.max_vertical_speed_mps))
    if over.size == 0:
        return command
    out = command.copy()
    for i in over:
        out[i] = clamp(command[i], limits.max_speed_mps, limits.max_vertical_speed_mps)[0]
    return out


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
