"""The ground node's config (/etc/ddsmc/ground.yaml): what the dashboard (and `ddsmc logs collect`) join with.

    swarm: field                      # key prefix, as the drones' `swarm:`
    scenario: swarm.yaml              # the formation (ids for the ACL, offsets, graph), relative to this file
    zenoh:                            # a ZenohSpec, as a drone's; tls/ endpoints: the node joins as `ground`
      connect: [tls/10.42.0.1:7447]   # the leader on this machine (its certificate lists 10.42.0.1)
      tls_dir: /etc/ddsmc/tls
    dashboard:
      bind: 10.42.0.1                 # the web viewer's data (gRPC) address: a tablet on the field network
      web_port: 9090
      grpc_port: 9876

The file is recognised by its `dashboard:` or `ground:` section (agent/preflight.py classifies files by
their keys). Validation errors are ConfigError's `field.path: message` lines, as for a drone config.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from agent.config import ConfigError, OriginSpec, ZenohSpec, read_config_file, zenoh_errors
from agent.scenario import Scenario, ScenarioError, load_scenario


class _GroundModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


_M = TypeVar("_M", bound=BaseModel)


class DashboardSpec(_GroundModel):
    bind: str = "127.0.0.1"
    """Address the viewer's data stream (gRPC) listens on; 0.0.0.0 for every interface."""
    advertise: str | None = None
    """Host name or address tablets reach this machine at (default: `bind`, unless that is 0.0.0.0)."""
    web: bool = True
    web_port: int = Field(9090, gt=0, lt=65536)
    grpc_port: int = Field(9876, gt=0, lt=65536)
    save: str | None = None
    """Also write the live recording to this .rrd."""


class GroundConfig(_GroundModel):
    swarm: str
    scenario: str | None = None
    zenoh: ZenohSpec = ZenohSpec()
    dashboard: DashboardSpec = DashboardSpec()
    origin: OriginSpec = OriginSpec()
    """The swarm origin (as in every drone config), for the dashboard's map."""


@dataclass(frozen=True)
class GroundPlan:
    config: GroundConfig
    scenario: Scenario | None
    source: str

    @property
    def drone_ids(self) -> tuple[int, ...]:
        return tuple(self.scenario.ids) if self.scenario is not None else ()


def load_or_exit(path: Path) -> GroundPlan:
    """For the command line: the ground config, or its problems on stderr and exit code 2."""
    import sys

    import typer

    try:
        return load_ground_config(path)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        raise typer.Exit(2) from None


def is_ground_config(data: Any) -> bool:
    return isinstance(data, dict) and "drone_id" not in data and ("dashboard" in data or "ground" in data)


def _errors(exc: ValidationError) -> list[tuple[str, str]]:
    return [(".".join(str(p) for p in e["loc"]) or "(top level)", e["msg"]) for e in exc.errors()]


def _section(model: type[_M], data: Any, prefix: str, errs: list[tuple[str, str]]) -> _M | None:
    try:
        return model.model_validate({} if data is None else data)
    except ValidationError as exc:
        errs += [(f"{prefix}.{loc}" if prefix else loc, msg) for loc, msg in _errors(exc)]
        return None


def parse_ground_config(data: Any, base_dir: Path = Path("."), source: str = "<ground config>") -> GroundPlan:
    """Every problem at once: each section is validated on its own, and the cross-field checks run on the
    sections that are valid (a bad port does not hide a missing formation)."""
    if not isinstance(data, dict):
        raise ConfigError(source, [("(top level)", f"expected a mapping, got {type(data).__name__}")])
    data = {k: v for k, v in data.items() if k != "ground"}
    errs: list[tuple[str, str]] = []
    zspec = _section(ZenohSpec, data.get("zenoh"), "zenoh", errs)
    dspec = _section(DashboardSpec, data.get("dashboard"), "dashboard", errs)
    top = _section(GroundConfig, {k: v for k, v in data.items() if k not in ("zenoh", "dashboard")}, "", errs)
    if zspec is not None:
        errs += zenoh_errors(zspec)
    if dspec is not None:
        try:
            ipaddress.ip_address(dspec.bind)
        except ValueError:
            errs.append(("dashboard.bind", f"{dspec.bind!r} is not an IP address (0.0.0.0: every interface)"))
    scn = None
    scenario = data.get("scenario")
    if isinstance(scenario, str):
        try:
            scn = load_scenario(base_dir / scenario)
        except ScenarioError as exc:
            errs.append(("scenario", str(exc)))
    if zspec is not None and any(ep.startswith("tls/") for ep in [*zspec.listen, *zspec.connect]) and scn is None:
        errs.append(("scenario", "a TLS swarm needs the formation file: the access-control list names every drone"))
    if errs or top is None or zspec is None or dspec is None:
        raise ConfigError(source, errs)
    return GroundPlan(top.model_copy(update={"zenoh": zspec, "dashboard": dspec}), scn, source)


def load_ground_config(path: str | Path) -> GroundPlan:
    p = Path(path)
    return parse_ground_config(read_config_file(p), p.parent, str(p))


def ground_zenoh_fields(plan: GroundPlan) -> dict[str, Any]:
    """The ground config's Zenoh section as keyword fields (mode, listen, connect, tls_dir)."""
    z = plan.config.zenoh
    return {"mode": z.mode, "listen": list(z.listen), "connect": list(z.connect), "tls_dir": z.tls_dir}
