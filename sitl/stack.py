"""`StackFlight`: a whole swarm on this machine, for the demo, the chaos catalogue, benches and tests.

    vehicles (sitl/vehicles.py)  <-MAVLink->  one `ddsmc agent` process per drone  <-Zenoh, loopback->  leader

    with StackFlight(scenario, Path("out/demo")) as flight:  # vehicles up, configs written, agents running
        summary = asyncio.run(flight.fly())                   # the leader: TAKEOFF, START, trajectory, LAND
        codes = flight.stop_agents()                          # SIGTERM; SIGKILL after a timeout
    # leaving the block stops whatever still runs (agents, then the vehicles), also on errors

The vehicles are the SITL stub by default (StubVehicles) or any other backend (ExternalVehicles: real PX4
SITL, with or without a truth source). Every agent runs the product's own `ddsmc agent` on a config
generated here, with real MAVSDK and real Zenoh over explicit loopback endpoints (no scouting, so
parallel flights never meet); with `tls` over mutual TLS with the swarm ACL, certificates made by the
code `ddsmc certs` uses. Truth reaches the flight only through the backend's observers: `truth`
(FormationTruth) samples it at every leader tick of `fly()`.

A flight leaves everything under OUT: configs/ (scenario.yaml, drone-<id>.yaml), logs/agent-<id>.log,
flights/<flight id>/ (the agents' flight logs), tls/, stats-<id>.json (stats=True), chaos-<id>.json.
Why one harness, and why truth only through observers: docs/decisions/0003.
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
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import yaml

from agent.commands.certs import swarm_common_names, write_swarm_certificates
from agent.config import AgentConfig, FormationSpec, MavlinkSpec, OriginSpec, TimeoutsSpec, ZenohSpec, dump_config
from agent.io import zenoh_security as zs
from agent.io.log_format import new_flight_id
from agent.io.realtime import freeze_startup_objects
from agent.leader import LeaderCore, run_leader
from sitl.geo import DEFAULT_SWARM_ORIGIN
from sitl.ports import free_port_block
from sitl.scenario import Scenario
from sitl.truth import FormationTruth
from sitl.vehicles import StubVehicles, Vehicles

log = logging.getLogger("ddsmc.stack")

ROOT = Path(__file__).resolve().parents[1]
LOOPBACK = "127.0.0.1"
STOP_TIMEOUT_S = 15.0

TickHook = Callable[[LeaderCore, float], None]
"""on_tick(core, now): called every leader tick with the leader's state and the monotonic time."""


def mesh_zenoh(drone_id: int, zenoh_base: int, neighbours: list[int], tls_dir: Path | None = None) -> ZenohSpec:
    """A peer of the loopback mesh: it listens on zenoh_base + id, dials the leader (zenoh_base) and the
    neighbours it hears; with `tls_dir` every endpoint is tls/... and the node's files are read there."""
    scheme = "tcp" if tls_dir is None else "tls"
    connect = [f"{scheme}/{LOOPBACK}:{zenoh_base}"] + [f"{scheme}/{LOOPBACK}:{zenoh_base + j}" for j in neighbours]
    zenoh = ZenohSpec(listen=[f"{scheme}/{LOOPBACK}:{zenoh_base + drone_id}"], connect=connect)
    return zenoh if tls_dir is None else zenoh.model_copy(update={"tls_dir": str(tls_dir)})


def agent_config(scenario_path: Path, drone_id: int, swarm: str, mav_url: str, zenoh_base: int,
                 neighbours: list[int], rate_hz: float, tls_dir: Path | None = None,
                 zenoh: ZenohSpec | None = None) -> AgentConfig:
    """One drone's config: on the loopback peer mesh (`mesh_zenoh`) unless `zenoh` says otherwise."""
    zenoh = zenoh or mesh_zenoh(drone_id, zenoh_base, neighbours, tls_dir)
    return AgentConfig(
        swarm=swarm, drone_id=drone_id, mavlink=MavlinkSpec(url=mav_url, connect_timeout_s=30),
        origin=OriginSpec(lat_deg=DEFAULT_SWARM_ORIGIN[0], lon_deg=DEFAULT_SWARM_ORIGIN[1],
                          alt_m=DEFAULT_SWARM_ORIGIN[2]),
        zenoh=zenoh, rate_hz=rate_hz, timeouts=TimeoutsSpec(), formation=FormationSpec(scenario=str(scenario_path)))


def leader_zenoh(zenoh_base: int, tls_dir: Path | None = None) -> ZenohSpec:
    """The leader listens on the block's base port; the agents dial it (same scheme as theirs)."""
    if tls_dir is None:
        return ZenohSpec(listen=[f"tcp/{LOOPBACK}:{zenoh_base}"])
    return ZenohSpec(listen=[f"tls/{LOOPBACK}:{zenoh_base}"], tls_dir=str(tls_dir))


def make_certificates(tls_dir: Path, swarm: str, drone_ids: tuple[int, ...]) -> dict[str, Path]:
    """The swarm CA and every node's certificate, exactly as `ddsmc certs --out tls_dir` makes them.

    Every node gets 127.0.0.1 in its SANs: the nodes dial tls/127.0.0.1:PORT and verify the listener's
    name on connect, as in the field. A fresh CA each flight: the swarm name, which the ACL is built
    from, changes every run, and a test CA must not outlive its flight. The CA key stays in tls_dir
    because the whole flight is one machine; on a real swarm it never leaves the ground station.
    """
    hosts = {cn: [LOOPBACK] for cn in swarm_common_names(drone_ids)}
    written = write_swarm_certificates(tls_dir, swarm, drone_ids, hosts=hosts, force=True)
    # The reference file `ddsmc certs` writes: what every node enforces, for reading or a zenohd.
    (tls_dir / "access_control.json5").write_text(zs.to_json5({"access_control": zs.access_control_config(
        swarm, drone_ids)}))
    return written


def with_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """`data` with each KEY or dotted SECTION.KEY of `overrides` set (bench A/B runs: timing.wake_margin_s=0)."""
    out: dict[str, Any] = {k: dict(v) if isinstance(v, Mapping) else v for k, v in data.items()}
    for key, value in overrides.items():
        *path, leaf = key.split(".")
        node = out
        for part in path:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


class AgentProcess:
    """One `ddsmc agent` process: started, signalled and reaped by the harness, its output in `log`."""

    def __init__(self, drone_id: int, cmd: list[str], env: Mapping[str, str], log_path: Path) -> None:
        self.drone_id = drone_id
        self.cmd = cmd
        self.env = dict(env)
        self.log_path = log_path
        self.proc: subprocess.Popen[bytes] | None = None
        self.failure_reported = False
        """Set once the harness has reported this agent's non-zero exit (reported once only)."""
        self._log: IO[bytes] | None = None

    def start(self) -> None:
        """(Re)start the process: the first start truncates the log, a restart appends to it."""
        if self._log is None:
            self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed by close()
        self.proc = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT, cwd=str(ROOT),
                                     env={**os.environ, **self.env})
        self.failure_reported = False

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def send_signal(self, sig: int) -> None:
        if self.running:
            assert self.proc is not None
            self.proc.send_signal(sig)

    def kill(self, timeout_s: float = 5.0) -> None:
        """SIGKILL (a crash, as far as the swarm can tell) and reap it."""
        if self.running:
            assert self.proc is not None
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout_s)

    def wait(self, deadline: float) -> int:
        """Wait until the monotonic `deadline`, then SIGKILL; the exit code (-9 if killed)."""
        assert self.proc is not None
        try:
            return self.proc.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


class StackFlight:
    """Vehicles, one agent process per drone and (in `fly`) the leader; see the module docstring.

    `agent_config`: AgentConfig fields set in every agent's config, by KEY or SECTION.KEY (A/B runs,
    shorter timeouts); `stats`: each agent writes OUT/stats-<id>.json at exit; `flight_log`: each
    agent logs into OUT/flights/<flight_id>/; `chaos`: each agent reads its fault file
    OUT/chaos-<id>.json (agent/io/chaos_bus.py, loopback only; `set_chaos` writes it).
    """

    def __init__(self, scenario: Scenario, out: Path, *, vehicles: Vehicles | None = None, seed: int | None = None,
                 swarm: str | None = None, tls: bool = False, agent_config: Mapping[str, Any] | None = None,
                 stats: bool = False, flight_log: bool = True, chaos: bool = False,
                 flight_id: str | None = None) -> None:
        self.scenario = scenario
        # Absolute: the agents' configs name the scenario file relative to themselves, and the agents
        # run from the repository root (a relative OUT such as out/demo was resolved twice).
        self.out = Path(out).resolve()
        self.seed = scenario.seeds[0] if seed is None else seed
        self.swarm = swarm or f"stack{os.getpid()}"
        self.vehicles = vehicles if vehicles is not None else StubVehicles(scenario, self.seed)
        self.tls_dir = self.out / "tls" if tls else None
        self.overrides = dict(agent_config or {})
        self.stats = stats
        self.flight_log = flight_log
        self.chaos = chaos
        self.flight_id = flight_id or new_flight_id(self.swarm)
        self.zenoh_base = free_port_block(max(scenario.ids) + 1)
        self.truth = FormationTruth(scenario)
        self.agents: dict[int, AgentProcess] = {}
        self.codes: dict[int, int] | None = None
        self._remove_truth: Callable[[], None] | None = None
        self._formation_started = False

    # -- paths and endpoints ---------------------------------------------------------------------
    @property
    def scenario_path(self) -> Path:
        return self.out / "configs" / "scenario.yaml"

    def config_path(self, drone_id: int) -> Path:
        return self.out / "configs" / f"drone-{drone_id}.yaml"

    def log_path(self, drone_id: int) -> Path:
        return self.out / "logs" / f"agent-{drone_id}.log"

    def chaos_path(self, drone_id: int) -> Path:
        return self.out / f"chaos-{drone_id}.json"

    @property
    def flight_dir(self) -> Path:
        """Where the agents' flight logs of this flight are (OUT/flights/<flight id>)."""
        return self.out / "flights" / self.flight_id

    @property
    def leader_endpoint(self) -> str:
        return f"{'tcp' if self.tls_dir is None else 'tls'}/{LOOPBACK}:{self.zenoh_base}"

    def leader_zenoh(self) -> ZenohSpec:
        return leader_zenoh(self.zenoh_base, self.tls_dir)

    def make_certificates(self) -> None:
        """With `tls`: the flight's CA and node certificates in OUT/tls (`make_certificates`)."""
        if self.tls_dir is not None:
            make_certificates(self.tls_dir, self.swarm, self.scenario.ids)

    def agent_zenoh(self, drone_id: int) -> ZenohSpec | None:
        """Drone `drone_id`'s Zenoh section (None: a peer of the loopback mesh; sitl/routed.py: a client of
        its host's router)."""
        return None

    def host_prefix(self, drone_id: int) -> list[str]:
        """What the drone's agent command runs under (sitl/routed.py: its host's network namespace)."""
        return []

    def set_chaos(self, drone_id: int, **spec: Any) -> None:
        """Replace one agent's fault spec (write-then-rename: the agent never reads half a file)."""
        path = self.chaos_path(drone_id)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(spec))
        os.replace(tmp, path)

    # -- life cycle --------------------------------------------------------------------------------
    def __enter__(self) -> StackFlight:
        try:
            self._start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _start(self) -> None:
        scn = self.scenario
        for sub in ("configs", "logs"):
            (self.out / sub).mkdir(parents=True, exist_ok=True)
        self.scenario_path.write_text(yaml.safe_dump(scn.model_dump(mode="json", exclude_none=True), sort_keys=False))
        self.make_certificates()
        self._remove_truth = self.vehicles.add_observer(self.truth.observe)
        self.vehicles.start()
        # This process hosts the stub's physics thread and the leader (a 0.25 s physics stall was seen
        # in the 30 min soak without this).
        freeze_startup_objects()
        for d in scn.drones:
            cfg = agent_config(self.scenario_path, d.id, self.swarm, self.vehicles.url_of(d.id), self.zenoh_base,
                               list(d.neighbours), scn.rate_hz, self.tls_dir, self.agent_zenoh(d.id))
            data = cfg.model_dump(exclude_none=True)
            data["flight_log"] = {"dir": str(self.out)} if self.flight_log else {"enabled": False}
            cfg = AgentConfig.model_validate(with_overrides(data, self.overrides))
            self.config_path(d.id).write_text(dump_config(cfg))
            cmd = [*self.host_prefix(d.id), sys.executable, "-m", "agent.cli", "agent", "--config",
                   str(self.config_path(d.id)), "--flight-id", self.flight_id]
            if self.stats:
                cmd += ["--stats", str(self.out / f"stats-{d.id}.json")]
            if self.chaos:
                self.set_chaos(d.id)
                cmd += ["--chaos-file", str(self.chaos_path(d.id))]
            # Nothing reaches an agent through its environment: what it needs is in its config and command.
            self.agents[d.id] = AgentProcess(d.id, cmd, {}, self.log_path(d.id))
        for agent in self.agents.values():
            agent.start()

    def stop_agents(self, timeout_s: float = STOP_TIMEOUT_S) -> dict[int, int]:
        """SIGTERM every agent still running, wait up to timeout_s in all, SIGKILL the rest; exit codes.
        Idempotent: a second call returns the first call's codes."""
        if self.codes is not None:
            return self.codes
        for a in self.agents.values():
            a.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        self.codes = {i: a.wait(deadline) for i, a in self.agents.items() if a.proc is not None}
        return self.codes

    def close(self) -> None:
        """Agents first (they hold or land their vehicles), then the vehicles; idempotent."""
        try:
            self.stop_agents()
        finally:
            for a in self.agents.values():
                a.close()
            if self._remove_truth is not None:
                self._remove_truth()
                self._remove_truth = None
            self.vehicles.stop()

    # -- flying ------------------------------------------------------------------------------------
    def report_failed_agents(self) -> None:
        """Log each agent that has exited with an error, once (the flight itself goes on)."""
        for i, a in self.agents.items():
            code = a.returncode
            if code is not None and code != 0 and not a.failure_reported:
                a.failure_reported = True
                log.error("agent %d exited with %d (see %s)", i, code, a.log_path)

    def on_leader_tick(self, core: LeaderCore, now: float) -> None:
        """What every leader tick of a stack flight does: start the vehicles' formation phase at t = 0,
        sample the truth, report agents that died. `fly` calls it; a caller running its own leader
        loop (the chaos runner) calls it too."""
        if core.t0 is not None and not self._formation_started:
            self._formation_started = True
            self.vehicles.formation_started(self.scenario, self.seed)
        self.truth.sample(core)
        self.report_failed_agents()

    async def fly(self, on_tick: TickHook | None = None, *, up_timeout_s: float | None = None,
                  land_timeout_s: float = 60.0, stop: asyncio.Event | None = None) -> dict[str, Any]:
        """Run the leader (agent/leader.py run_leader) until the swarm has landed; its summary."""
        n = len(self.scenario.drones)

        def tick(core: LeaderCore, now: float) -> None:
            self.on_leader_tick(core, now)
            if on_tick is not None:
                on_tick(core, now)

        return await run_leader(self.scenario, self.swarm, self.leader_zenoh(), on_tick=tick, stop=stop,
                                land_timeout_s=land_timeout_s,
                                up_timeout_s=60.0 + 5 * n if up_timeout_s is None else up_timeout_s)
