"""`ddsmc demo`: the full stack on one machine.

    SITL stub (in this process, one thread)  <-MAVLink/UDP->  N agent PROCESSES  <-Zenoh->  leader (here)

1. N PX4-like vehicles start on the ground below their scenario start_m (sitl.launcher, calm air).
2. One `ddsmc agent` process per drone (configs generated into OUT/configs), real MAVSDK, real
   Zenoh over loopback TCP with explicit endpoints (no scouting: parallel demos never meet).
   With `--tls` the same over mutual TLS with the swarm ACL: a CA and one certificate per node
   (drone-<i>, leader, ground) are made into OUT/tls by the code `ddsmc certs` uses, every endpoint
   is `tls/127.0.0.1:PORT`, and the leader connects with its own `leader` certificate.
3. The leader (in this process) commands TAKEOFF; when every drone hovers at the leader's altitude
   it sends START and the trajectory clock starts: formation t = 0. The scenario wind (gusts
   shifted to formation time) is switched on at that moment, as the batch simulator has it from t = 0.
4. Every leader tick the TRUE vehicle states are sampled from the launcher and the formation
   error is computed with sitl.metrics (the same definition as the batch simulator).
5. After duration_s: LAND; table of error at t = 2/5/10/30/50/70 s: paper / batch / demo.

Exit code 0 only if every drone came up, flew, landed, no agent failed, nothing diverged and the
mean formation error over t >= 15 s stayed below STEADY_LIMIT_M (0.1 m).
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agent.app import freeze_startup_objects
from agent.config import (
    AgentConfig,
    FormationSpec,
    MavlinkSpec,
    OriginSpec,
    TimeoutsSpec,
    ZenohSpec,
    dump_config,
    load_config,
)
from agent.io import zenoh_security as zs
from agent.io.flight_log import new_flight_id
from agent.leader import LeaderCore, run_leader
from agent.runtime.core import guard_settings
from agent.runtime.guard import GuardSettings
from agent.runtime.types import Phase
from agent.scenario import Scenario, load_scenario, parse_scenario
from sitl.geo import DEFAULT_SWARM_ORIGIN
from sitl.launcher import Launcher, VehicleSpec
from sitl.metrics import ERROR_TIMES_S, flight_metrics, formation_error
from sitl.ports import free_port_block
from sitl.truth import LatestTruth
from sitl.wind import Gust

log = logging.getLogger("ddsmc.demo")

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = ROOT / "configs/experiments/paper-gust-7.yaml"
STEADY_LIMIT_M = 0.1
"""The demo fails if the mean formation error over t >= 15 s is not below this (issue 4's bar)."""
PAPER_GUST_7 = {"2": 1.842, "5": 0.760, "10": 0.098, "30": 0.089, "50": 0.085, "70": 0.082}
"""The paper's formation-error row for the 7 m/s gust (its table, metres)."""


def resize_scenario(scn: Scenario, n: int) -> Scenario:
    """The scenario with n drones: the first n, or the paper's V extended (drone k hears k-2)."""
    if n == len(scn.drones):
        return scn
    data = scn.model_dump(mode="json", exclude_none=True)
    drones = data["drones"]
    if n < len(drones):
        drones = drones[:n]
        keep = {d["id"] for d in drones}
        for d in drones:
            d["neighbours"] = [j for j in d.get("neighbours", []) if j in keep]
    else:
        rng = np.random.default_rng(n)
        while len(drones) < n:
            k = len(drones) + 1
            a, b = np.array(drones[k - 3]["offset_m"]), np.array(drones[k - 5]["offset_m"])
            off = a + (a - b)
            start = off + np.append(rng.uniform(-2.5, 2.5, 2), rng.uniform(-0.6, 0.6))
            drones.append({"id": k, "offset_m": off.round(3).tolist(), "start_m": start.round(2).tolist(),
                           "neighbours": [k - 2]})
    data["drones"] = drones
    data["name"] = f"{scn.name}-{n}"
    data["formation_changes"] = [c for c in data.get("formation_changes", []) if not c.get("offsets")]
    return parse_scenario(data, data["name"])


def with_duration(scn: Scenario, duration_s: float | None) -> Scenario:
    if duration_s is None:
        return scn
    return scn.model_copy(update={"duration_s": float(duration_s)})


@dataclass
class TruthRecorder:
    """Samples the launcher's true states each leader tick during formation flight."""

    launcher: Launcher
    scenario: Scenario
    t: list[float] = field(default_factory=list)
    errors: list[float] = field(default_factory=list)
    deviations: list[np.ndarray] = field(default_factory=list)
    """per sample, (n, 3): p_i - p0 - d_i of every follower (truth.npz `deviation`)"""
    leader_velocity: list[np.ndarray] = field(default_factory=list)
    ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        self.ids = self.scenario.ids
        self.latest = LatestTruth()
        self.launcher.add_observer(self.latest)
        self.formation = self.scenario.formation()

    def sample(self, core: LeaderCore, now: float) -> None:
        if core.t0 is None:
            return
        # The state and the reference at the same instant: the instant the vehicles' state is of
        # (the truth frame's stamp), not the moment this tick happens to read it.
        frame = self.latest.frame
        if frame is None or frame.t is None:
            return
        at, p = frame.t, frame.position[frame.rows(self.ids)]
        t = at - core.t0
        if t < 0.0 or (self.t and t <= self.t[-1]):
            return  # before t = 0, or the same physics step as the last sample (a stalled stub)
        # Up to and including the first tick at or after duration_s (the one on which the leader says
        # LAND), so the t = duration row of the table exists. Not a fixed `duration + dt/2` bound: a
        # leader tick late by more than half a period (a loaded machine) dropped the row.
        if self.t and self.t[-1] >= self.scenario.duration_s:
            return
        p0, q0 = core.traj.state(t)
        d = self.formation.offsets(t)
        self.t.append(t)
        self.errors.append(float(formation_error(p, p0, d)))  # the one definition (sitl/metrics.py)
        dev = p - p0 - d
        self.deviations.append(dev)
        self.leader_velocity.append(np.asarray(q0, float))

    def current(self) -> float | None:
        return self.errors[-1] if self.errors else None


def _shifted_wind(scn: Scenario, t0_sim: float) -> Any:
    w = scn.wind_params()
    return w.updated(gusts=tuple(Gust(g.t_s + t0_sim, g.duration_s, g.peak_mps, g.direction_deg) for g in w.gusts))


LOOPBACK = "127.0.0.1"


def agent_config(scn_path: Path, drone_id: int, swarm: str, mav_url: str, zenoh_base: int,
                 neighbours: list[int], rate_hz: float, tls_dir: Path | None = None) -> AgentConfig:
    """One drone's config; with `tls_dir` every endpoint is tls/… and the node's files are read there."""
    scheme = "tcp" if tls_dir is None else "tls"
    connect = [f"{scheme}/{LOOPBACK}:{zenoh_base}"] + [f"{scheme}/{LOOPBACK}:{zenoh_base + j}" for j in neighbours]
    zenoh = ZenohSpec(listen=[f"{scheme}/{LOOPBACK}:{zenoh_base + drone_id}"], connect=connect)
    if tls_dir is not None:
        zenoh = zenoh.model_copy(update={"tls_dir": str(tls_dir)})
    return AgentConfig(
        swarm=swarm, drone_id=drone_id, mavlink=MavlinkSpec(url=mav_url, connect_timeout_s=30),
        origin=OriginSpec(lat_deg=DEFAULT_SWARM_ORIGIN[0], lon_deg=DEFAULT_SWARM_ORIGIN[1],
                          alt_m=DEFAULT_SWARM_ORIGIN[2]),
        zenoh=zenoh, rate_hz=rate_hz, timeouts=TimeoutsSpec(), formation=FormationSpec(scenario=str(scn_path)))


def leader_zenoh(zenoh_base: int, tls_dir: Path | None = None) -> ZenohSpec:
    """The leader listens on the block's base port; the agents dial it (same scheme as theirs)."""
    if tls_dir is None:
        return ZenohSpec(listen=[f"tcp/{LOOPBACK}:{zenoh_base}"])
    return ZenohSpec(listen=[f"tls/{LOOPBACK}:{zenoh_base}"], tls_dir=str(tls_dir))


def make_demo_certificates(tls_dir: Path, swarm: str, drone_ids: list[int] | tuple[int, ...]) -> dict[str, Path]:
    """The swarm CA and every node's certificate, exactly as `ddsmc certs --out tls_dir` makes them.

    Every node gets 127.0.0.1 in its SANs: the nodes dial tls/127.0.0.1:PORT and verify the listener's
    name on connect, as in the field. A fresh CA each run (`force`): the swarm name, which the ACL is
    built from, changes with every demo, and a demo CA must not outlive its demo. The CA key stays in
    tls_dir because the whole demo is one machine; on a real swarm it never leaves the ground station.
    """
    hosts = {cn: [LOOPBACK] for cn in zs.swarm_common_names(drone_ids)}
    written = zs.write_swarm_certificates(tls_dir, swarm, drone_ids, hosts=hosts, force=True)
    # Same reference file `ddsmc certs` writes: what every node enforces, for reading or a zenohd.
    (tls_dir / "access_control.json5").write_text(zs.to_json5({"access_control": zs.access_control_config(
        swarm, drone_ids)}))
    return written


@dataclass
class DemoResult:
    ok: bool
    metrics: dict[str, Any]
    batch: dict[str, Any] | None
    reasons: list[str]
    summary: dict[str, Any]


async def _fly(scn: Scenario, out: Path, seed: int, swarm: str, progress: Any,
               extra_env: dict[str, str] | None = None, stats: bool = False,
               hook: Any = None, tls: bool = False,
               agent_overrides: dict[str, Any] | None = None, stream_phases: str = "random",
               ) -> tuple[TruthRecorder, dict[str, Any], list[int], Launcher]:
    """Fly once; `hook(core, now, procs)` is called every leader tick (the bench samples CPU there).
    `agent_overrides`: top-level AgentConfig fields set in every agent's config (bench A/B runs).
    `stream_phases`: the stub vehicles' telemetry phases (sitl/launcher.py, stream_phase_offsets).

    With `tls` the swarm talks mutual TLS + ACL with certificates made into OUT/tls (see module doc).
    """
    # Absolute: the agents' configs name the scenario relative to themselves, and the agents run
    # from the repository root (a relative --out such as the default out/demo was resolved twice).
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / "configs").mkdir(exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    scn_path = out / "configs" / "scenario.yaml"
    scn_path.write_text(yaml.safe_dump(scn.model_dump(mode="json", exclude_none=True), sort_keys=False))
    n = len(scn.drones)
    ids = scn.ids
    tls_dir = out / "tls" if tls else None
    if tls_dir is not None:
        make_demo_certificates(tls_dir, swarm, ids)
    mav_base = free_port_block(max(ids), udp=True)
    zenoh_base = free_port_block(max(ids) + 1)
    leader_start = scn.leader_start_m()
    specs = [VehicleSpec(d.id, (float(leader_start[0] + d.start_m[0]), float(leader_start[1] + d.start_m[1]), 0.0),
                         scn.plant_for(d.id)) for d in scn.drones]
    # The scenario's sensor noise on what the vehicles report, as the batch simulator draws it:
    # without it the stack flew noise-free against a batch with 1 cm / 2 cm/s of noise.
    launcher = Launcher(specs, base_port=mav_base, physics_hz=scn.physics_hz, seed=seed,
                        sensor_noise=(scn.sensors.position_noise_m, scn.sensors.velocity_noise_mps),
                        stream_phases=stream_phases)
    launcher.start()
    # This process hosts the stub's physics thread and the leader (a 0.25 s physics stall was seen
    # in the 30 min soak without this).
    freeze_startup_objects()
    procs: list[subprocess.Popen[bytes]] = []
    rec = TruthRecorder(launcher, scn)
    # One flight id for every agent: the Rerun recording id and the log folder OUT/flights/<id>/.
    flight_id = os.environ.get("DDSMC_FLIGHT_ID") or new_flight_id(swarm)
    log_env = {"DDSMC_LOG_DIR": str(out.resolve()), "DDSMC_FLIGHT_ID": flight_id}
    try:
        procs += start_agents(scn, out, scn_path, swarm, {d.id: launcher.url_of(d.id) for d in scn.drones},
                              zenoh_base, {**log_env, **(extra_env or {})}, tls_dir=tls_dir, stats=stats,
                              agent_overrides=agent_overrides)
        wind_on = [False]

        def on_tick(core: LeaderCore, now: float) -> None:
            if core.t0 is not None and not wind_on[0]:
                wind_on[0] = True
                launcher.set_wind(_shifted_wind(scn, launcher.sim_time), seed)
            rec.sample(core, now)
            if hook is not None:
                hook(core, now, procs)
            if progress is not None:
                progress(core, rec)
            for k, p in enumerate(procs):
                if p.poll() is not None and p.returncode != 0 and not getattr(p, "_reported", False):
                    p._reported = True  # type: ignore[attr-defined]
                    log.error("agent %d exited with %d (see %s)", ids[k], p.returncode,
                              out / "logs" / f"agent-{ids[k]}.log")

        zspec = leader_zenoh(zenoh_base, tls_dir)
        summary = await run_leader(scn, swarm, zspec, on_tick=on_tick, up_timeout_s=60.0 + 5 * n)
        return rec, summary, _stop_agents(procs), launcher
    finally:
        _stop_agents(procs)
        launcher.stop()


def start_agents(scn: Scenario, out: Path, scn_path: Path, swarm: str, mav_urls: dict[int, str], zenoh_base: int,
                 env: dict[str, str], tls_dir: Path | None = None, stats: bool = False,
                 agent_overrides: dict[str, Any] | None = None) -> list[subprocess.Popen[bytes]]:
    """One `ddsmc agent` process per drone, config in OUT/configs/drone-<id>.yaml, output in
    OUT/logs/agent-<id>.log (the SITL stub's URLs here; real PX4's in tests/sitl/test_px4_formation.py)."""
    procs: list[subprocess.Popen[bytes]] = []
    for d in scn.drones:
        cfg = agent_config(scn_path, d.id, swarm, mav_urls[d.id], zenoh_base, list(d.neighbours), scn.rate_hz, tls_dir)
        if agent_overrides:
            cfg = AgentConfig.model_validate({**cfg.model_dump(), **agent_overrides})
        cpath = out / "configs" / f"drone-{d.id}.yaml"
        cpath.write_text(dump_config(cfg))
        cmd = [sys.executable, "-m", "agent.cli", "agent", "--config", str(cpath)]
        if stats:
            cmd += ["--stats", str(out / f"stats-{d.id}.json")]
        logf = open(out / "logs" / f"agent-{d.id}.log", "wb")  # noqa: SIM115 - lives as long as the process
        procs.append(subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT, cwd=str(ROOT),
                                      env={**os.environ, **env}))
    return procs


def _stop_agents(procs: list[subprocess.Popen[bytes]], timeout_s: float = 15.0) -> list[int]:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    t0 = time.monotonic()
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(max(0.1, timeout_s - (time.monotonic() - t0))))
        except subprocess.TimeoutExpired:
            p.kill()
            codes.append(p.wait())
    return codes


def _metrics(scn: Scenario, rec: TruthRecorder, seed: int) -> dict[str, Any]:
    if not rec.t:
        return {"error_at_s": {str(T): None for T in ERROR_TIMES_S}, "diverged": True}
    t = np.array(rec.t)
    err = np.array(rec.errors)[None]
    m = flight_metrics(t, err, [seed], scn.event_times(), [c.t_s for c in scn.formation_changes],
                       [g.t_s for g in scn.wind.all_gusts()], scn.duration_s)
    m["controller"] = scn.controller.type
    m["scenario"] = scn.name
    m["seeds"] = [seed]
    return m


def agent_guard(config_path: Path) -> GuardSettings:
    """The separation guard and limits an agent flies with, read from the config it was given
    (resolved as the agent resolves it: its `safety` section under its plan's limits)."""
    plan = load_config(config_path)
    return guard_settings(plan.config.safety, plan.limits)


def run_demo(drones: int = 5, scenario: str | Path | None = None, out: str | Path = "out/demo",
             duration_s: float | None = None, batch: bool = True, live: bool = True, tls: bool = False,
             hook: Any = None) -> DemoResult:
    """Fly the demo and print the table; `tls` secures Zenoh, `hook` goes to `_fly` (tests use it)."""
    from rich.console import Console

    console = Console()
    base = load_scenario(scenario or DEFAULT_SCENARIO)
    scn = with_duration(resize_scenario(base, drones), duration_s)
    seed = scn.seeds[0]
    out = Path(out)
    swarm = f"demo{os.getpid()}"
    last = [0.0]

    def progress(core: LeaderCore, rec: TruthRecorder) -> None:
        now = time.monotonic()
        if not live or now - last[0] < 1.0:
            return
        last[0] = now
        counts: dict[str, int] = {}
        for p in core.phases.values():
            counts[p.name] = counts.get(p.name, 0) + 1
        t = core.trajectory_t(now)
        err = rec.current()
        console.print(f"[bold]{core.mode.name if core.mode else '-':8s}[/] t={t:6.1f}/{scn.duration_s:.0f} s  "
                      f"error={'-' if err is None else f'{err:.3f} m':>9s}  "
                      + " ".join(f"{k}:{v}" for k, v in sorted(counts.items())))

    console.print(f"demo: {len(scn.drones)} SITL vehicles + {len(scn.drones)} agent processes + leader, "
                  f"scenario {scn.name}, {scn.duration_s:.0f} s of formation, out {out}")
    if tls:
        console.print(f"zenoh: mutual TLS + access control, swarm CA and node certificates in {out / 'tls'}")
    rec, summary, codes, _ = asyncio.run(_fly(scn, out, seed, swarm, progress, hook=hook, tls=tls))
    metrics = _metrics(scn, rec, seed)
    bm = None
    if batch:
        from sitl.batch import simulate

        # Like with like: the batch flies the agents' own last filter too (the separation guard
        # bends the converging swarm's first seconds; without it the batch settled 1.5 s sooner).
        bm = simulate(scn, guard=agent_guard(out / "configs" / f"drone-{scn.ids[0]}.yaml")).metrics
    reasons = []
    if summary.get("t0") is None:
        reasons.append("the swarm never came up")
    if not summary.get("landed"):
        reasons.append(f"not every drone landed: {summary.get('phases')}")
    if any(c != 0 for c in codes):
        reasons.append(f"agent exit codes {codes}")
    if metrics.get("diverged"):
        reasons.append("formation diverged")
    steady = metrics.get("steady_error_m")
    if steady is not None and not steady < STEADY_LIMIT_M:
        # "Diverged" is a 50 m test; a formation held 20 m off (e.g. by forged states) is a failure too.
        reasons.append(f"steady formation error {steady:.3f} m >= {STEADY_LIMIT_M} m")
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    if bm is not None:
        (out / "batch-metrics.json").write_text(json.dumps(bm, indent=2))
    # Per-drone deviations and the leader's velocity too: an along-track bias (a drone that lags
    # its slot by latency x speed) and noise look alike in the scalar error, not in these.
    np.savez(out / "truth.npz", t=np.array(rec.t), error=np.array(rec.errors), ids=np.array(rec.ids),
             deviation=np.array(rec.deviations).reshape(-1, len(rec.ids), 3),
             leader_velocity=np.array(rec.leader_velocity).reshape(-1, 3))
    print_table(console, scn, metrics, bm)
    for flight in sorted((out / "flights").glob("*")) if (out / "flights").is_dir() else []:
        console.print(f"flight logs: {flight}\n  replay:  ddsmc replay {flight} --verify\n"
                      f"  report:  ddsmc replay {flight} --report\n  view:    ddsmc replay {flight} --spawn")
    ok = not reasons
    console.print("[green]flight succeeded[/]" if ok else f"[red]flight FAILED[/]: {'; '.join(reasons)}")
    return DemoResult(ok, metrics, bm, reasons, summary)


def print_table(console: Any, scn: Scenario, metrics: dict[str, Any], batch: dict[str, Any] | None) -> None:
    from rich.table import Table

    paper = PAPER_GUST_7 if scn.name.startswith("paper-gust-7") and len(scn.drones) == 5 else None
    tab = Table(title=f"formation error (m), {scn.name}",
                caption="batch sim: the scenario's seeds (the stack flies the first), each command "
                        "through the agents' separation guard as in the stack" if batch else None)
    tab.add_column("t (s)", justify="right")
    if paper:
        tab.add_column("paper (7 m/s)", justify="right")
    if batch:
        tab.add_column("batch sim", justify="right")
    tab.add_column("full stack", justify="right")
    if batch:
        tab.add_column("stack / batch", justify="right")

    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    for T in ERROR_TIMES_S:
        k = str(T)
        row = [k]
        if paper:
            row.append(f(paper[k]))
        b = batch["error_at_s"].get(k) if batch else None
        d = metrics["error_at_s"].get(k)
        if batch:
            row.append(f(b))
        row.append(f(d))
        if batch:
            row.append("-" if (b is None or d is None or b == 0) else f"{d / b:.2f}")
        tab.add_row(*row)
    console.print(tab)
    for label, key in (("steady error (mean, t >= 15 s)", "steady_error_m"),
                       ("peak error after the gust", "peak_gust_error_m"), ("settle time (s)", "settle_time_s")):
        b = batch.get(key) if batch else None
        line = f"{label}: stack {f(metrics.get(key))}" + (f", batch {f(b)}" if batch else "")
        console.print(line)


__all__ = ["DemoResult", "Phase", "agent_config", "free_port_block", "leader_zenoh", "make_demo_certificates",
           "resize_scenario", "run_demo"]
