"""Drone agent configuration: one YAML file per drone (configs/drone-N.yaml).

Validated in two passes so that every problem names its field:
1. pydantic: types, ranges (rate_hz > 0, ...), unknown keys rejected by name;
2. `_semantic_errors`: cross-field checks (the drone is in the swarm, neighbours exist, the graph
   has a spanning tree, endpoints parse, the formation file loads).
`load_config` raises ConfigError listing every `field.path: message`; the agent prints it and
refuses to connect, let alone arm.

The formation (graph, offsets, controller) is either inline (`formation.drones`) or a reference
to a scenario file (`formation.scenario`, relative to the config file), so a whole swarm can share
one definition and the batch simulator flies exactly what the drones fly.

Everything an agent does is in its config, in sections (`timing:`, `flight_log:`, ...); the
environment carries only what systemd hands a service (docs/decisions/0005).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, Field, ValidationError, model_validator

from agent.config_checks import drone_errors, endpoint_errors, is_field, mavlink_url_errors, swarm_name_ok
from agent.config_gains import gain_errors
from agent.config_types import STRICT, no_bool_numbers, read_yaml
from agent.control.factory import make_law
from agent.control.graph import FormationGraph, GraphError
from agent.control.law import CommandLimits
from agent.runtime.guard import Geofence, GuardSettings
from agent.runtime.plausibility import PlausibilitySettings
from agent.runtime.settings import CoreSettings
from agent.scenario import ControllerSpec, DroneSpec, Scenario, ScenarioError, load_scenario

MAX_SPEED_MPS = 20.0
MAX_VERTICAL_SPEED_MPS = 10.0
DEFAULT_ORIGIN = (47.397742, 8.545594, 488.0)
"""PX4 SITL's default home; the SITL stub uses it too (sitl.geo.DEFAULT_SWARM_ORIGIN)."""



class ConfigError(ValueError):
    """An agent configuration that must not fly; `errors` lists (field path, message)."""

    def __init__(self, source: str, errors: list[tuple[str, str]]) -> None:
        self.source = source
        self.errors = errors
        lines = "\n".join(f"  {loc}: {msg}" for loc, msg in errors)
        super().__init__(f"{source}: invalid agent config\n{lines}")


class _Strict(BaseModel):
    model_config = STRICT
    _no_bool = no_bool_numbers


class MavlinkSpec(_Strict):
    url: str = "udpin://0.0.0.0:14540"
    """udpin://HOST:PORT (PX4 SITL style), udp://, udpout://, tcp://, or serial:///dev/ttyX[:baud]."""
    connect_timeout_s: float = Field(30.0, gt=0, le=600)
    preflight: Literal["block", "warn", "off"] = "warn"
    """`ddsmc preflight`'s rows before arming: block refuses on a red one (exit 3), warn logs them."""


class OriginSpec(_Strict):
    lat_deg: float = Field(DEFAULT_ORIGIN[0], ge=-90, le=90)
    lon_deg: float = Field(DEFAULT_ORIGIN[1], ge=-180, le=180)
    alt_m: float = Field(DEFAULT_ORIGIN[2], ge=-500, le=9000)

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.lat_deg, self.lon_deg, self.alt_m)


class ZenohSpec(_Strict):
    mode: Literal["peer", "client"] = "peer"
    """peer: a mesh of agents (the demo, a small field swarm); client: the agent dials its host's router
    (`ddsmc router`, agent/io/zenoh_routing.py), which links to the other hosts' routers."""
    router: str = ""
    """client mode on a TLS swarm: the name of the host whose router this node is a client of (its
    certificate CN is router-<name>); the node then accepts every swarm key from that router only."""
    listen: list[str] = []
    connect: list[str] = []
    multicast: bool = False
    """Multicast scouting is opt-in: on a shared network it makes unrelated swarms find each other."""
    tls_dir: str = "/etc/ddsmc/tls"
    """Where this node's ca.pem, <cn>.pem and <cn>.key live; used only when an endpoint is tls/…."""
    proximity_rate_hz: float = Field(10.0, ge=0, le=500)
    """Rate of each agent's state on its proximity key, all that drones which are not its graph neighbours
    hear (their separation guard, which extrapolates with velocity); 0 = every tick. Neighbours (and
    whom a re-plan may make one) and the leader are always heard at full rate (agent/app.py)."""


class TimeoutsSpec(_Strict):
    """Every duration bounded: a timeout of hours is a failsafe that never fires."""

    neighbour_s: float = Field(0.5, gt=0, le=10)
    own_state_s: float = Field(0.3, gt=0, le=5)
    leader_s: float = Field(0.5, gt=0, le=10)
    loop_stall_s: float = Field(0.25, gt=0, le=5)
    """The watchdog thread zeroes the setpoint when the control loop has not ticked for this long."""
    healthy_s: float = Field(60.0, gt=0, le=3600)
    hold_before_land_s: float = Field(30.0, gt=0, le=600)
    """A hold (failsafe, or HOVER/HOLD with no path to the leader) that has not recovered after this
    long escalates to landing (agent/runtime/ladder.py)."""
    takeoff_s: float = Field(60.0, gt=0, le=600)
    """A takeoff that has not reached its altitude after this long lands instead."""
    recover_s: float = Field(0.5, ge=0, le=60)
    """Inputs must be good for this long before a failsafe hold resumes formation (hysteresis)."""


class LimitsConfig(_Strict):
    """Bounded by what a quadrotor of this class can fly (PX4's MPC_XY_VEL_MAX tops out at 20 m/s)."""

    max_speed_mps: float = Field(8.0, gt=0, le=MAX_SPEED_MPS)
    max_vertical_speed_mps: float = Field(3.0, gt=0, le=MAX_VERTICAL_SPEED_MPS)


class GeofenceSpec(_Strict):
    """Box in the swarm frame (NED metres, [min, max] per axis; an axis left out is unbounded)."""

    north_m: tuple[float, float] | None = None
    east_m: tuple[float, float] | None = None
    down_m: tuple[float, float] | None = None
    """e.g. [-60, -2]: between 2 m and 60 m above the swarm origin."""


class SafetySpec(_Strict):
    guard: bool = True
    """Separation guard + geofence on every formation setpoint (agent/runtime/guard.py)."""
    min_separation_m: float = Field(1.0, gt=0, le=20)
    """The paper's V has neighbours 2.33 m apart: min + margin stays below that, so the guard does
    not hold a healthy formation off its slots. It acts while the swarm converges (the drones cross
    within a few metres at up to 8 m/s) and on single-tick command spikes towards a neighbour; what
    that costs the first seconds: docs/decisions/0016."""
    separation_margin_m: float = Field(0.5, ge=0, le=10)
    guard_gain_per_s: float = Field(1.5, gt=0, le=20)
    geofence: GeofenceSpec | None = None
    radius_m: float = Field(2000.0, gt=0, le=20000)
    """No neighbour or leader state farther than this from the swarm origin is believed."""
    clock_window_s: float = Field(10.0, gt=0, le=3600)
    """No state stamped more than this from this drone's wall clock is believed (clocks are synced)."""
    jump_m: float = Field(3.0, gt=0, le=100)
    """A position (own or a neighbour's) this far off its dead-reckoned track is a glitch, not followed."""
    slot_bound_m: float = Field(10.0, ge=2, le=1000)
    """A neighbour farther than this from the slot this drone expects it in stops being a reference."""
    land_battery_pct: float = Field(15.0, ge=5, le=60)
    """Land below this battery percentage; it cannot be switched off (the ladder also warns at
    twice this and returns to hold-then-land at 1.5 times it: agent/runtime/failsafe.py)."""


class TimingSpec(_Strict):
    """How the control loop is scheduled against the vehicle's telemetry (agent/runtime/loop.py)."""

    telemetry_rate_hz: float = Field(50.0, gt=0, le=500)
    """Own position and velocity stream rate requested from the autopilot."""
    phase_lock: bool = True
    """Start each control tick just after a position sample arrives (TickScheduler.align):
    telemetry-to-setpoint latency ~2 ms instead of up to one period. Used only when the telemetry
    rate is a whole multiple of rate_hz."""
    phase_lock_lead_s: float = Field(0.0005, gt=0, le=0.01)
    """How long after its sample's expected arrival a phase-locked tick starts: shorter is less
    latency; a sample later than this is waited for (late_sample_wait_s). Measured: docs/decisions/0012."""
    late_sample_wait_s: float = Field(0.004, ge=0, le=0.01)
    """A phase-locked tick whose own-state sample has not arrived yet waits up to this long for it
    (polled every 0.5 ms, which asyncio's 1 ms granularity makes ~1 ms) instead of running on the
    previous period's; 0 = never wait. Measured: docs/decisions/0013."""
    wake_margin_s: float = Field(0.0015, ge=0, le=0.005)
    """The tick's last stretch of waiting is slept in the thread (`time.sleep`, GIL released)
    instead of in the event loop: asyncio waits in whole milliseconds rounded up, so a tick woke
    0-1 ms after its deadline before any scheduling delay. 0 = asyncio only (agent/app.py,
    sleep_until). Measured: docs/decisions/0014."""


class FlightLogSpec(_Strict):
    """The onboard flight log (agent/io/flight_log.py): DIR/flights/<flight id>/drone-<id>/."""

    dir: str | None = None
    """Where flight folders go. Unset: systemd's state directory ($STATE_DIRECTORY, the unit's
    StateDirectory=) when the agent runs under it, else no flight log."""
    enabled: bool = True
    rrd: bool | None = None
    """Also write a Rerun .rrd: True = required, unset = when rerun-sdk is installed, False = never."""
    rrd_rate_hz: float = Field(10.0, gt=0, le=1000)  # ticks/s drawn into the .rrd (JSONL: all; 0144)
    diag_rate_hz: float = Field(10.0, ge=0, le=50)
    """Controller diagnostics for the ground station (<swarm>/drone/<id>/diag); 0 = none."""
    max_segment_mb: float = Field(32.0, gt=0, le=4096)
    max_rrd_mb: float = Field(64.0, gt=0, le=4096)
    retain_gb: float = Field(8.0, gt=0, le=10000)
    """Flight folders beyond this in total are deleted at start, oldest first (8 GB: a quarter of a
    32 GB card, ~35 h of one drone's JSONL at ~230 MB/h)."""
    retain_days: float = Field(30.0, gt=0, le=3650)
    """Flight folders older than this are deleted at start."""

    def root(self, environ: Mapping[str, str]) -> Path | None:
        """The folder flight folders go in, or None (no log)."""
        if not self.enabled:
            return None
        d = self.dir or environ.get("STATE_DIRECTORY", "").split(":")[0]
        return Path(d) if d else None


MOVED_KEYS = {"telemetry_rate_hz": "timing", "phase_lock": "timing", "phase_lock_lead_s": "timing",
              "late_sample_wait_s": "timing", "wake_margin_s": "timing"}
"""Top-level keys of earlier configs and the section they live in now."""


class FormationSpec(_Strict):
    scenario: str | None = None
    drones: list[DroneSpec] | None = None
    controller: ControllerSpec | None = None


class AgentConfig(_Strict):
    swarm: str = "ddsmc"
    drone_id: int = Field(gt=0, le=65535)
    mavlink: MavlinkSpec = MavlinkSpec()
    origin: OriginSpec = OriginSpec()
    zenoh: ZenohSpec = ZenohSpec()
    rate_hz: float = Field(50.0, gt=0, le=500)
    """The control rate (the scenario's rate_hz: the gains are tuned for it)."""
    timing: TimingSpec = TimingSpec()
    transit_compensation_max_s: float = Field(0.1, ge=0, le=0.5)
    """Neighbour and leader states are carried forward from their sender's wall-clock stamp, not
    only from their receipt, when the two wall clocks agree that the transit took 0..this long
    (a consensus follower otherwise lags by transit x speed per hop); outside it (clocks not
    synchronised, a clock jump) by the receive age alone. 0 = receive age only. 0.1 s: the stamp
    is taken at the start of the sender's tick, so a loaded host's transit reaches tens of ms, and
    a tighter bound flips a neighbour between compensated and not (a jump of transit x speed);
    the price is that clocks more than 0.1 s apart must be caught by their sync, not here
    (docs/decisions/0011)."""
    timeouts: TimeoutsSpec = TimeoutsSpec()
    limits: LimitsConfig | None = None
    takeoff_altitude_m: float | None = Field(None, gt=0, le=500)
    """Altitude above the swarm origin to take off to and hover at before formation flight; default:
    the scenario leader's altitude (else 10) less this drone's start_m z (NED, down), its starting slot
(docs/decisions/0017)."""
    auto_takeoff: bool = False
    """Arm and climb as soon as healthy (else wait for a TAKEOFF or START command)."""
    on_shutdown: Literal["hold", "land"] = "hold"
    safety: SafetySpec = SafetySpec()
    flight_log: FlightLogSpec = FlightLogSpec()
    formation: FormationSpec

    @model_validator(mode="before")
    @classmethod
    def _moved(cls, data: Any) -> Any:
        if isinstance(data, dict):
            moved = [f"{k} is now {MOVED_KEYS[k]}.{k}" for k in data if k in MOVED_KEYS]
            if moved:
                raise ValueError("; ".join(moved))
        return data


@dataclass(frozen=True)
class SwarmPlan:
    """What the runtime needs, resolved from a valid config (formation file loaded, graph built)."""

    config: AgentConfig
    drone_id: int
    ids: tuple[int, ...]
    graph: FormationGraph
    offsets: dict[int, np.ndarray]
    neighbours: tuple[int, ...]
    sees_leader: bool
    controller: str
    gains: dict[str, Any]
    limits: CommandLimits
    takeoff_altitude_m: float
    scenario: Scenario | None
    velocity_consistency_s: float = 0.25
    velocity_feedforward: bool = True
    spare: bool = False
    spares: tuple[int, ...] = ()
    """Every spare of the swarm (the drones that may take a departed drone's place)."""

    @property
    def dt(self) -> float:
        return 1.0 / self.config.rate_hz

    def core_settings(self) -> CoreSettings:
        """What the pure runtime needs of this plan (it never reads the config itself)."""
        cfg, t = self.config, self.config.timeouts
        return CoreSettings(drone_id=self.drone_id, ids=self.ids, neighbours=self.neighbours,
                            sees_leader=self.sees_leader, offsets=self.offsets, controller=self.controller,
                            gains=self.gains, limits=self.limits, rate_hz=cfg.rate_hz,
                            takeoff_altitude_m=self.takeoff_altitude_m, neighbour_timeout_s=t.neighbour_s,
                            own_timeout_s=t.own_state_s, leader_timeout_s=t.leader_s, healthy_timeout_s=t.healthy_s,
                            hold_before_land_s=t.hold_before_land_s, recover_s=t.recover_s,
                            auto_takeoff=cfg.auto_takeoff, guard=guard_settings(cfg.safety, self.limits),
                            proximity_timeout_s=t.neighbour_s, land_battery_pct=cfg.safety.land_battery_pct,
                            velocity_consistency_s=self.velocity_consistency_s,
                            velocity_feedforward=self.velocity_feedforward,
                            takeoff_timeout_s=t.takeoff_s, plausibility=plausibility_settings(cfg.safety, self.limits),
                            spare=self.spare)


def plausibility_settings(safety: SafetySpec, limits: CommandLimits) -> PlausibilitySettings:
    """The receiver's bounds: the config's radius, clock window, jump and slot bounds; speeds up to
    1.5 x this swarm's limits + 2 m/s (wind and the velocity loop's overshoot on top of the command)."""
    return PlausibilitySettings(radius_m=safety.radius_m, max_speed_mps=1.5 * limits.max_speed_mps + 2.0,
                                max_vertical_speed_mps=1.5 * limits.max_vertical_speed_mps + 2.0,
                                clock_window_s=safety.clock_window_s, jump_m=safety.jump_m, slot_m=safety.slot_bound_m)


def guard_settings(safety: SafetySpec, limits: CommandLimits) -> GuardSettings:
    """The separation guard, geofence and limits a config's `safety` section gives under `limits`; the
    demo hands the same settings to the batch simulator it compares with."""
    g = safety.geofence
    fence = None if g is None else Geofence(g.north_m, g.east_m, g.down_m)
    return GuardSettings(min_separation_m=safety.min_separation_m, margin_m=safety.separation_margin_m,
                         gain=safety.guard_gain_per_s, max_speed_mps=limits.max_speed_mps,
                         max_vertical_speed_mps=limits.max_vertical_speed_mps, geofence=fence, enabled=safety.guard)


def zenoh_errors(z: ZenohSpec) -> list[tuple[str, str]]:
    errs = endpoint_errors("zenoh.listen", z.listen) + endpoint_errors("zenoh.connect", z.connect)
    if z.mode == "client" and not z.connect:
        errs.append(("zenoh.connect", "client mode needs at least one router endpoint"))
    if z.mode == "peer" and not (z.listen or z.connect or z.multicast):
        errs.append(("zenoh", "peer mode with no listen/connect endpoints and multicast off reaches nobody"))
    return errs


def resolve(cfg: AgentConfig, base_dir: Path, source: str = "<config>") -> SwarmPlan:
    """Cross-field checks and formation loading; raises ConfigError naming every bad field."""
    errs: list[tuple[str, str]] = []
    if not swarm_name_ok(cfg.swarm):
        errs.append(("swarm", f"{cfg.swarm!r} is not a valid key prefix (letters, digits, _ - /)"))
    errs += mavlink_url_errors(cfg.mavlink.url) + zenoh_errors(cfg.zenoh)
    g = cfg.safety.geofence
    for axis in ("north_m", "east_m", "down_m"):
        b = getattr(g, axis) if g is not None else None
        if b is not None and not b[0] < b[1]:
            errs.append((f"safety.geofence.{axis}", f"min {b[0]} must be below max {b[1]}"))
    field = is_field(cfg.mavlink.url, [*cfg.zenoh.listen, *cfg.zenoh.connect])
    if field and (g is None or None in (g.north_m, g.east_m, g.down_m)):
        errs.append(("safety.geofence", "a field config (serial MAVLink or Zenoh off this host) needs a geofence "
                                        "on all three axes (north_m, east_m, down_m)"))
    f = cfg.formation
    scenario: Scenario | None = None
    drones: list[DroneSpec] = []
    controller = ControllerSpec()
    if (f.scenario is None) == (f.drones is None):
        errs.append(("formation", "give exactly one of formation.scenario (a file) or formation.drones (inline)"))
    elif f.scenario is not None:
        path = Path(f.scenario)
        path = path if path.is_absolute() else base_dir / path
        try:
            scenario = load_scenario(path)
            drones, controller = list(scenario.drones), scenario.controller
        except ScenarioError as exc:
            errs.append(("formation.scenario", str(exc).replace("\n", " ")))
        if f.controller is not None:
            controller = f.controller
    else:
        drones = list(f.drones or [])
        controller = f.controller or ControllerSpec()
        if not drones:
            errs.append(("formation.drones", "the swarm has no drones"))
        errs += drone_errors(drones, "formation.drones")
    ids = tuple(d.id for d in drones)
    if drones and cfg.drone_id not in ids:
        errs.append(("drone_id", f"drone {cfg.drone_id} is not in the swarm {list(ids)}"))
    graph = None
    if drones and not errs:
        try:
            graph = FormationGraph.from_neighbours({d.id: d.neighbours for d in drones},
                                                   [d.id for d in drones if d.sees_leader])
        except GraphError as exc:
            errs.append(("formation.drones" if f.drones else "formation.scenario", str(exc)))
    errs += gain_errors(controller.type, dict(controller.gains))
    if cfg.timeouts.own_state_s < 2.0 / cfg.timing.telemetry_rate_hz:
        errs.append(("timeouts.own_state_s", "shorter than two telemetry periods: every jitter would hold"))
    if errs or graph is None:
        raise ConfigError(source, errs or [("formation", "no formation")])
    me = next(d for d in drones if d.id == cfg.drone_id)
    if cfg.limits is not None:
        limits = CommandLimits(cfg.limits.max_speed_mps, cfg.limits.max_vertical_speed_mps)
    elif scenario is not None:
        limits = CommandLimits(scenario.limits.max_speed_mps, scenario.limits.max_vertical_speed_mps)
    else:
        limits = CommandLimits()
    try:
        # Built once here, as the agent builds it at start-up: a gain the law refuses is a config
        # error now, not a traceback (and a systemd restart loop) when the agent starts.
        make_law(controller.type, dict(controller.gains), len(ids), 1.0 / cfg.rate_hz, limits)
    except (ValueError, TypeError) as exc:
        raise ConfigError(source, [("formation.controller.gains", str(exc))]) from None
    alt = cfg.takeoff_altitude_m
    if alt is None:
        # The drone's own starting slot: the leader's altitude less its start_m "down" component, so
        # formation flight starts from the scenario's geometry (the batch simulator's t = 0). The
        # paper suite staggers the starts by +-0.6 m; flown all at one altitude, the converging
        # drones passed closer and the separation guard bent the first seconds.
        lead_alt = scenario.leader.trajectory.altitude_m if scenario is not None else 10.0
        alt = lead_alt - float(me.start_m[2])
        if not alt > 0:
            raise ConfigError(source, [("takeoff_altitude_m", f"default {alt:.2f} m (leader altitude less start_m z) "
                                        "is not above the origin: set it")])
    return SwarmPlan(config=cfg, drone_id=cfg.drone_id, ids=ids, graph=graph,
                     offsets={d.id: np.array(d.offset_m, float) for d in drones},
                     neighbours=tuple(me.neighbours), sees_leader=me.sees_leader,
                     controller=controller.type, gains=dict(controller.gains), limits=limits,
                     takeoff_altitude_m=float(alt), scenario=scenario,
                     velocity_consistency_s=controller.velocity_consistency_s,
                     velocity_feedforward=controller.velocity_feedforward, spare=me.spare,
                     spares=tuple(d.id for d in drones if d.spare))


def _pydantic_errors(exc: ValidationError) -> list[tuple[str, str]]:
    out = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        out.append((loc, err["msg"].removeprefix("Value error, ")))
    return out


def parse_config(data: Any, base_dir: Path = Path("."), source: str = "<config>") -> SwarmPlan:
    if not isinstance(data, dict):
        raise ConfigError(source, [("(top level)", f"expected a mapping, got {type(data).__name__}")])
    try:
        cfg = AgentConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(source, _pydantic_errors(exc)) from None
    return resolve(cfg, base_dir, source)


def read_config_file(p: Path) -> Any:
    """A config file's YAML document; ConfigError naming the file if it cannot be read or parsed."""
    try:
        return read_yaml(p)
    except OSError as exc:
        raise ConfigError(str(p), [("(file)", f"cannot read: {exc.strerror}")]) from None
    except yaml.YAMLError as exc:
        raise ConfigError(str(p), [("(file)", f"not valid YAML: {exc}")]) from None


def load_config(path: str | Path) -> SwarmPlan:
    p = Path(path)
    return parse_config(read_config_file(p), p.parent, str(p))


def dump_config(cfg: AgentConfig) -> str:
    """YAML text of a config (the demo writes one per drone)."""
    return yaml.safe_dump(cfg.model_dump(exclude_none=True, mode="json"), sort_keys=False)
