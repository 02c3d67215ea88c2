"""Scenario files: one YAML document describes a swarm flight for the batch simulator, the SITL
launcher, the leader and the demo. Validated with pydantic; unknown keys are rejected by name and
every error names its field (e.g. `drones.2.neighbours: drone 7 is not in the swarm`).

This module is the file's format and what the agent and the leader take from it (the graph, the
offsets, the controller, the leader's trajectory, the limits). The plant, wind and sensor sections
are validated here too, but what they mean to a simulator (PlantParams, WindParams) is sitl's:
sitl/scenario.py's Scenario extends this one with it, so the agent never imports the simulator.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Self, TypeVar

import numpy as np
import yaml
from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from agent.config_types import STRICT, no_bool_numbers, parse_yaml
from agent.control.graph import FormationChange, FormationGraph, FormationSchedule, GraphError
from agent.control.trajectory import LeaderTrajectory

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class ScenarioError(ValueError):
    """A scenario that cannot be flown; str() lists every field-level problem."""


class _Strict(BaseModel):
    model_config = STRICT
    _no_bool = no_bool_numbers


PLANT_PRESET_NAMES = ("px4", "stiff")
ESTIMATE_PRESET_NAMES = ("px4-sih", "gnss", "rtk", "white", "perfect")


class PlantOverride(_Strict):
    """A plant: a named preset (default PX4; sitl/plant.py PRESETS) with fields of PlantParams changed
    (sitl/scenario.py checks the two agree and says what they mean)."""

    preset: Literal["px4", "stiff"] | None = None  # PLANT_PRESET_NAMES
    velocity_time_constant_s: float | None = Field(None, gt=0, le=10)
    velocity_integral_gain: float | None = Field(None, ge=0, le=20)
    velocity_derivative_gain: float | None = Field(None, ge=0, le=5)
    vertical_time_constant_s: float | None = Field(None, gt=0, le=10)
    vertical_integral_gain: float | None = Field(None, ge=0, le=20)
    max_acceleration_mps2: float | None = Field(None, gt=0, le=100)
    max_vertical_acceleration_mps2: float | None = Field(None, gt=0, le=100)
    max_speed_mps: float | None = Field(None, gt=0, le=100)
    max_vertical_speed_mps: float | None = Field(None, gt=0, le=50)
    max_descent_speed_mps: float | None = Field(None, gt=0, le=50)
    attitude_time_constant_s: float | None = Field(None, ge=0, le=5)
    thrust_time_constant_s: float | None = Field(None, ge=0, le=5)
    drag_per_s: float | None = Field(None, ge=0, le=20)
    quadratic_drag_per_m: float | None = Field(None, ge=0, le=5)
    latency_s: float | None = Field(None, ge=0, le=1.0)
    anti_windup: Literal["tracking", "conditional"] | None = None
    max_jerk_mps3: float | None = Field(None, gt=0, le=1e4)

    def changes(self) -> dict[str, float | str]:
        """The fields set, by name (not the preset)."""
        return {k: v for k, v in self.model_dump().items() if v is not None and k != "preset"}


Axes3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class EstimateSpec(_Strict):
    """What the drones' autopilots report against the truth: a preset (sitl/estimate.py PRESETS,
    default PX4 SITL's EKF2 on SIH) with fields of EstimateParams changed (their units and meaning
    are sitl/estimate.py's; sitl/scenario.py checks the two agree)."""

    preset: Literal["px4-sih", "gnss", "rtk", "white", "perfect"] = "px4-sih"  # ESTIMATE_PRESET_NAMES
    position_sigma_m: Axes3 | None = None
    position_time_s: float | None = Field(None, gt=0, le=3600)
    position_smoothing_s: float | None = Field(None, ge=0, le=60)
    common_fraction: float | None = Field(None, ge=0, le=1)
    velocity_sigma_mps: Axes3 | None = None
    velocity_time_s: float | None = Field(None, gt=0, le=3600)
    velocity_scale: Axes3 | None = None
    position_from_velocity: Axes3 | None = None
    position_pullback_s: float | None = Field(None, gt=0, le=3600)
    white_position_m: float | None = Field(None, ge=0, le=100)
    white_velocity_mps: float | None = Field(None, ge=0, le=100)

    def changes(self) -> dict[str, float | tuple[float, ...]]:
        """The fields set, by name (not the preset), sequences as tuples."""
        return {k: (tuple(v) if isinstance(v, list) else v) for k, v in self.model_dump().items()
                if v is not None and k != "preset"}


class TrajectorySpec(_Strict):
    type: Literal["hover", "line", "circle"] = "hover"
    altitude_m: float = Field(10.0, ge=0)
    speed_mps: float = Field(0.0, ge=0)
    radius_m: float = Field(20.0, gt=0)
    heading_deg: float = 0.0
    """Initial direction of travel (0 = north)."""

    @model_validator(mode="after")
    def _moving_needs_speed(self) -> TrajectorySpec:
        if self.type != "hover" and self.speed_mps <= 0:
            raise ValueError(f"a {self.type} trajectory needs speed_mps > 0")
        return self


class LeaderSpec(_Strict):
    trajectory: TrajectorySpec = TrajectorySpec()


class DroneSpec(_Strict):
    id: int = Field(gt=0)
    offset_m: Vec3
    start_m: Vec3 = [0.0, 0.0, 0.0]
    """Initial position relative to the leader's initial position (z = 0: the leader's altitude)."""
    sees_leader: bool = False
    neighbours: list[int] = []
    plant: PlantOverride | None = None
    spare: bool = False
    """A spare: waits on the ground (ignores the swarm's TAKEOFF and START) until the leader admits it
    into a departed drone's place (agent/runtime/joining.py); its own row and offset are its slot if
    it ever joins in a slot of its own. No flying drone may hear a spare in the swarm file."""


class GustSpec(_Strict):
    t_s: float = Field(ge=0)
    duration_s: float = Field(gt=0)
    peak_mps: float = Field(ge=0)
    direction_deg: float | None = None


class WindSpec(_Strict):
    mean_mps: float = Field(0.0, ge=0)
    max_mps: float | None = Field(None, ge=0)
    direction_deg: float = 0.0
    turbulence_mps: float | None = Field(None, ge=0)
    length_scale_m: float = Field(30.0, gt=0)
    gust: GustSpec | None = None
    gusts: list[GustSpec] = []

    @model_validator(mode="after")
    def _max_above_mean(self) -> WindSpec:
        if self.max_mps is not None and self.max_mps < self.mean_mps:
            raise ValueError("max_mps must be >= mean_mps")
        return self

    def all_gusts(self) -> list[GustSpec]:
        return ([self.gust] if self.gust else []) + list(self.gusts)


class ControllerSpec(_Strict):
    type: Literal["ddsmc", "baseline", "mfac"] = "ddsmc"
    gains: dict[str, Any] = {}
    velocity_consistency_s: float = Field(0.25, ge=0, le=10)
    """Time over which each drone's own velocity (the autopilot's estimate) is pulled onto the
    derivative of its own reported position before any law sees it (agent/runtime/velocity_consistency.py);
    0 = use the autopilot's velocity as reported."""
    velocity_feedforward: bool = True
    """Add the filter's bias (the autopilot's velocity less its position's motion) to every setpoint,
    so the reported position moves as the law commands (docs/decisions/0042)."""


class PlantChange(_Strict):
    t_s: float = Field(ge=0)
    drones: list[int] = Field(min_length=1)
    plant: PlantOverride


class FormationChangeSpec(_Strict):
    t_s: float = Field(ge=0)
    scale: float | None = Field(None, gt=0)
    offsets: dict[int, Vec3] | None = None


class VariationSpec(_Strict):
    """What changes from seed to seed besides the turbulence: each drone's start position (uniform
    within ±start_m per horizontal axis, ±start_m/4 vertically) and every gust's time (uniform
    within ±gust_time_s). Drawn from the seed alone (`Scenario.for_seed`), so the batch simulator and
    a full-stack flight of the same seed fly the same variation."""

    start_m: float = Field(0.0, ge=0, le=10)
    gust_time_s: float = Field(0.0, ge=0, le=60)


class LimitsSpec(_Strict):
    max_speed_mps: float = Field(8.0, gt=0, le=20)
    max_vertical_speed_mps: float = Field(3.0, gt=0, le=10)
    min_separation_m: float = Field(0.5, ge=0, le=20)


class Scenario(_Strict):
    name: str
    duration_s: float = Field(gt=0, le=24 * 3600)
    rate_hz: float = Field(50.0, gt=0, le=1000)
    physics_hz: float = Field(200.0, gt=0, le=5000)
    seeds: list[int] = Field([1], min_length=1)
    controller: ControllerSpec = ControllerSpec()
    leader: LeaderSpec = LeaderSpec()
    drones: list[DroneSpec] = Field(min_length=1)
    plant: PlantOverride = PlantOverride()
    plant_changes: list[PlantChange] = []
    wind: WindSpec = WindSpec()
    formation_changes: list[FormationChangeSpec] = []
    formation_transition_s: float = Field(0.0, ge=0)
    estimate: EstimateSpec = EstimateSpec()
    variation: VariationSpec = VariationSpec()
    formations: dict[str, dict[int, Vec3]] = {}
    """Named formations an operator can command in flight (`ddsmc swarm formation NAME`): every drone's offset."""
    limits: LimitsSpec = LimitsSpec()

    @field_validator("drones")
    @classmethod
    def _unique_ids(cls, drones: list[DroneSpec]) -> list[DroneSpec]:
        ids = [d.id for d in drones]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"duplicate drone ids {dup}")
        return drones

    @model_validator(mode="after")
    def _graph_and_references(self) -> Scenario:
        ids = {d.id for d in self.drones}
        for k, change in enumerate(self.plant_changes):
            bad = sorted(set(change.drones) - ids)
            if bad:
                raise ValueError(f"plant_changes.{k}.drones: {bad} not in the swarm")
        for k, fc in enumerate(self.formation_changes):
            if fc.offsets is not None and set(fc.offsets) - ids:
                raise ValueError(f"formation_changes.{k}.offsets: {sorted(set(fc.offsets) - ids)} not in the swarm")
        for name, offs in self.formations.items():
            if set(offs) != ids:
                raise ValueError(f"formations.{name}: must name every drone {sorted(ids)}, names {sorted(offs)}")
        if [c.t_s for c in self.formation_changes] != sorted(c.t_s for c in self.formation_changes):
            raise ValueError("formation_changes must be in time order")
        try:
            self.graph()
            self.crew_graph()
        except GraphError as exc:
            raise ValueError(str(exc)) from None
        spares = set(self.spare_ids)
        for d in self.drones:
            if not d.spare and spares.intersection(d.neighbours):
                raise ValueError(f"drones.{d.id}: hears spares {sorted(spares.intersection(d.neighbours))}; "
                                 "a spare is heard only once it has taken a place")
        if spares and not self.crew_ids:
            raise ValueError("every drone is a spare")
        ratio = self.physics_hz / self.rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError("physics_hz must be a whole multiple of rate_hz")
        return self

    # -- derived views --------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def substeps(self) -> int:
        return round(self.physics_hz / self.rate_hz)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(d.id for d in self.drones)

    def graph(self) -> FormationGraph:
        return FormationGraph.from_neighbours({d.id: d.neighbours for d in self.drones},
                                              [d.id for d in self.drones if d.sees_leader])

    @property
    def spare_ids(self) -> tuple[int, ...]:
        return tuple(d.id for d in self.drones if d.spare)

    @property
    def crew_ids(self) -> tuple[int, ...]:
        """The drones that take off at the start (every drone but the spares)."""
        return tuple(d.id for d in self.drones if not d.spare)

    def crew_graph(self) -> FormationGraph:
        """The graph the swarm takes off with: the spares left out (it must have a spanning tree alone)."""
        crew = [d for d in self.drones if not d.spare]
        return FormationGraph.from_neighbours({d.id: d.neighbours for d in crew}, [d.id for d in crew if d.sees_leader])

    def drone(self, drone_id: int) -> DroneSpec:
        for d in self.drones:
            if d.id == drone_id:
                return d
        raise KeyError(f"drone {drone_id} is not in scenario {self.name!r}")

    def formation(self) -> FormationSchedule:
        base = np.array([d.offset_m for d in self.drones], float)
        changes = []
        for fc in self.formation_changes:
            offs = None
            if fc.offsets is not None:
                offs = base.copy()
                for k, d in enumerate(self.drones):
                    if d.id in fc.offsets:
                        offs[k] = fc.offsets[d.id]
            changes.append(FormationChange(t_s=fc.t_s, scale=fc.scale, offsets=offs))
        return FormationSchedule(base=base, changes=tuple(changes), transition_s=self.formation_transition_s)

    def formation_offsets(self, name: str | None = None, scale: float = 1.0) -> dict[int, tuple[float, float, float]]:
        """A named formation (None: the configured offsets), scaled: the table a FORMATION command carries."""
        if name is not None and name not in self.formations:
            raise KeyError(f"no formation {name!r} in scenario {self.name!r} (has {sorted(self.formations)})")
        offs = self.formations[name] if name is not None else {d.id: d.offset_m for d in self.drones}
        return {i: (float(v[0]) * scale, float(v[1]) * scale, float(v[2]) * scale) for i, v in sorted(offs.items())}

    def leader_start_m(self) -> np.ndarray:
        """The leader's initial position in the swarm NED frame (above the swarm origin)."""
        return np.array([0.0, 0.0, -self.leader.trajectory.altitude_m])

    def event_times(self) -> list[float]:
        """Times after which settling is no longer measured: first gust, plant or formation change."""
        times = [g.t_s for g in self.wind.all_gusts()]
        times += [c.t_s for c in self.plant_changes] + [c.t_s for c in self.formation_changes]
        return sorted(times)

    def for_seed(self, seed: int) -> Self:
        """This scenario as seed `seed` flies it: starts and gust times varied by `variation`."""
        v = self.variation
        if v.start_m == 0 and v.gust_time_s == 0:
            return self
        rng = np.random.default_rng([0x5EED, int(seed)])
        drones = []
        for d in self.drones:
            jitter = rng.uniform(-1.0, 1.0, 3) * np.array([v.start_m, v.start_m, v.start_m / 4])
            drones.append(d.model_copy(update={"start_m": [round(float(a + b), 4) for a, b in zip(d.start_m, jitter,
                                                                                                  strict=True)]}))

        def shifted(g: GustSpec) -> GustSpec:
            return g.model_copy(update={"t_s": max(0.0, round(g.t_s + float(rng.uniform(-1.0, 1.0)) * v.gust_time_s,
                                                              3))})

        w = self.wind
        wind = w.model_copy(update={"gust": None if w.gust is None else shifted(w.gust),
                                    "gusts": [shifted(g) for g in w.gusts]})
        return self.model_copy(update={"drones": drones, "wind": wind, "variation": VariationSpec()})

    def with_controller(self, controller_type: str, gains: dict[str, Any] | None = None) -> Scenario:
        spec = ControllerSpec.model_validate({"type": controller_type,
                                              "gains": self.controller.gains if gains is None else gains})
        return self.model_copy(update={"controller": spec})


def _format_errors(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        msg = err["msg"].removeprefix("Value error, ")
        lines.append(f"  {loc}: {msg}")
    return "\n".join(lines)


S = TypeVar("S", bound=Scenario)


def parse_as(cls: type[S], data: Any, source: str = "<scenario>") -> S:
    """`data` validated as a `cls` (Scenario, or a subclass such as sitl/scenario.py's)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario is a YAML mapping, got {type(data).__name__}")
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: invalid scenario\n{_format_errors(exc)}") from None


def load_as(cls: type[S], path: str | Path) -> S:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc.strerror}") from None
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{p}: not valid YAML: {exc}") from None
    return parse_as(cls, data, str(p))


def parse_scenario(data: Any, source: str = "<scenario>") -> Scenario:
    return parse_as(Scenario, data, source)


def load_scenario(path: str | Path) -> Scenario:
    return load_as(Scenario, path)


def leader_trajectory(scenario: Scenario) -> LeaderTrajectory:
    tr = scenario.leader.trajectory
    return LeaderTrajectory(kind=tr.type, altitude_m=tr.altitude_m, speed_mps=tr.speed_mps,
                            radius_m=tr.radius_m, heading_deg=tr.heading_deg)
