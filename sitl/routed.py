"""`RoutedFlight`: a StackFlight whose drones live on several hosts, joined by Zenoh routers.

    host h1 (netns): vehicles 1..3, agents 1..3 ─client─> router h1 ─┐          leader (this process,
    host h2 (netns): vehicles 4..6, agents 4..6 ─client─> router h2 ─┼─ relays   client of router h1)
    host h3 (netns): vehicles 7..9, agents 7..9 ─client─> router h3 ─┘  (root ns: delay, loss)

Each host is a network namespace (sitl/netns.py); its vehicles' sockets, its agents and its router
(`ddsmc router`) live in it and talk over the namespace's own loopback. The routers form a full mesh, each
link through a relay in the root namespace (sitl/relay.py: delay, jitter, loss); no other path between
hosts exists. With `tls`, every hop is mutual TLS and every router enforces the per-hop ACL of
agent/io/zenoh_routing.py. Drones go to hosts in blocks of consecutive ids.

Needs CAP_NET_ADMIN (sitl/netns.py `unavailable()`).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from agent.commands.certs import write_swarm_certificates
from agent.config import ZenohSpec
from agent.io import zenoh_security as zs
from agent.io.zenoh_routing import HostSpec, RouterConfig, dump_router_config, router_cn
from sitl.netns import HostNetwork
from sitl.relay import Impairment
from sitl.scenario import Scenario
from sitl.stack import LOOPBACK, ROOT, StackFlight
from sitl.vehicles import StubVehicles

ROUTER_PORT = 7447
RELAY_BASE_PORT = 17400
READY_TIMEOUT_S = 90.0


def host_blocks(ids: tuple[int, ...], hosts: int) -> dict[int, int]:
    """drone id -> host (1..hosts): consecutive ids together, the hosts as even as they come."""
    ids = tuple(sorted(ids))
    out = {}
    for n, i in enumerate(ids):
        out[i] = 1 + n * hosts // len(ids)
    return out


def host_name(k: int) -> str:
    return f"h{k}"


class RoutedFlight(StackFlight):
    """A StackFlight over `hosts` namespaces with a router each; see the module docstring."""

    def __init__(self, scenario: Scenario, out: Path, *, hosts: int = 3, link: Impairment | None = None,
                 seed: int | None = None, tls: bool = False, **kw: Any) -> None:
        self.host_of = host_blocks(scenario.ids, hosts)
        self.link = link or Impairment()
        self.net = HostNetwork(hosts)
        self._procs: list[subprocess.Popen[bytes]] = []
        self._logs: list[Any] = []
        self._certified = False
        try:
            vehicles = StubVehicles(scenario, scenario.seeds[0] if seed is None else seed,
                                    make_socket=lambda sysid: self.net.udp_socket(self.host_of[sysid]))
            super().__init__(scenario, out, vehicles=vehicles, seed=seed, tls=tls, **kw)
        except BaseException:
            self.net.close()
            raise

    # -- topology ----------------------------------------------------------------------------------
    @property
    def scheme(self) -> str:
        return "tcp" if self.tls_dir is None else "tls"

    def relay_port(self, a: int, b: int) -> int:
        return RELAY_BASE_PORT + 10 * a + b

    def links(self) -> list[tuple[int, int]]:
        """(a, b) with a < b: router a dials router b through a relay (each pair once: a full mesh)."""
        n = self.net.count
        return [(a, b) for a in range(1, n + 1) for b in range(a + 1, n + 1)]

    def host_specs(self) -> dict[str, HostSpec]:
        specs = {}
        for k in range(1, self.net.count + 1):
            drones = sorted(i for i, h in self.host_of.items() if h == k)
            specs[host_name(k)] = HostSpec(drones=drones, commanders=list(zs.COMMANDER_CNS) if k == 1 else [])
        return specs

    def router_config(self, k: int) -> RouterConfig:
        connect = [f"{self.scheme}/{self.net.root_address(a)}:{self.relay_port(a, b)}"
                   for a, b in self.links() if a == k]
        return RouterConfig(swarm=self.swarm, host=host_name(k), listen=[f"{self.scheme}/0.0.0.0:{ROUTER_PORT}"],
                            connect=connect, tls_dir=str(self.tls_dir or zs.DEFAULT_TLS_DIR),
                            hosts=self.host_specs())

    def agent_zenoh(self, drone_id: int) -> ZenohSpec:
        spec = ZenohSpec(mode="client", connect=[f"{self.scheme}/{LOOPBACK}:{ROUTER_PORT}"],
                         router=host_name(self.host_of[drone_id]))
        return spec if self.tls_dir is None else spec.model_copy(update={"tls_dir": str(self.tls_dir)})

    def leader_zenoh(self) -> ZenohSpec:
        """The leader (this process, the root namespace) is a client of host 1's router, over host 1's link."""
        spec = ZenohSpec(mode="client", connect=[f"{self.scheme}/{self.net.address(1)}:{ROUTER_PORT}"],
                         router=host_name(1))
        return spec if self.tls_dir is None else spec.model_copy(update={"tls_dir": str(self.tls_dir)})

    def host_prefix(self, drone_id: int) -> list[str]:
        return self.net.prefix(self.host_of[drone_id])

    # -- life cycle --------------------------------------------------------------------------------
    def make_certificates(self) -> None:
        """The swarm's certificates plus one per router; a router's SANs are every address it is dialled at."""
        if self.tls_dir is None or self._certified:
            return
        self._certified = True
        hosts = {router_cn(host_name(k)): [LOOPBACK, self.net.address(k)]
                 + [self.net.root_address(a) for a, b in self.links() if b == k] for k in range(1, self.net.count + 1)}
        write_swarm_certificates(self.tls_dir, self.swarm, self.scenario.ids, hosts=hosts, force=True,
                                 routers=[host_name(k) for k in range(1, self.net.count + 1)])

    def _spawn(self, cmd: list[str], log_name: str) -> subprocess.Popen[bytes]:
        log = open(self.out / "logs" / log_name, "wb")  # noqa: SIM115 - closed in close()
        self._logs.append(log)
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=str(ROOT))
        self._procs.append(proc)
        return proc

    def _wait_ready(self, files: list[Path]) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not all(f.exists() for f in files):
            dead = [p.args for p in self._procs if p.poll() is not None]
            if dead or time.monotonic() > deadline:
                raise RuntimeError(f"routers/relay not ready ({'exited: ' + str(dead) if dead else 'timeout'}); "
                                   f"see {self.out / 'logs'}")
            time.sleep(0.05)

    def _start(self) -> None:
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        (self.out / "configs").mkdir(parents=True, exist_ok=True)
        self.make_certificates()
        ready: list[Path] = []
        relay_links = [f"{self.net.root_address(a)}:{self.relay_port(a, b)}={self.net.address(b)}:{ROUTER_PORT}"
                       for a, b in self.links()]
        if relay_links:
            imp = self.link
            ready.append(self.out / "relay.ready")
            cmd = [sys.executable, "-m", "sitl.relay", "--delay-ms", str(imp.delay_s * 1e3),
                   "--jitter-ms", str(imp.jitter_s * 1e3), "--loss", str(imp.loss), "--seed", str(self.seed),
                   "--stats", str(self.out / "relay-stats.json"), "--ready-file", str(ready[-1])]
            if imp.recovery_s is not None:
                cmd += ["--recovery-ms", str(imp.recovery_s * 1e3)]
            for link in relay_links:
                cmd += ["--link", link]
            self._spawn(cmd, "relay.log")
        for k in range(1, self.net.count + 1):
            path = self.out / "configs" / f"router-{host_name(k)}.yaml"
            path.write_text(dump_router_config(self.router_config(k)))
            ready.append(self.out / f"router-{host_name(k)}.ready")
            self._spawn([*self.net.prefix(k), sys.executable, "-m", "agent.cli", "router", "--config", str(path),
                         "--ready-file", str(ready[-1])], f"router-{host_name(k)}.log")
        self._wait_ready(ready)
        super()._start()

    def relay_stats(self) -> dict[str, Any]:
        p = self.out / "relay-stats.json"
        return json.loads(p.read_text()) if p.exists() else {}

    def close(self) -> None:
        try:
            super().close()
        finally:
            for proc in reversed(self._procs):
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            for proc in self._procs:
                try:
                    proc.wait(10.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            self._procs.clear()
            for log in self._logs:
                log.close()
            self._logs.clear()
            self.net.close()
