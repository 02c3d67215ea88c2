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
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from agent.control.graph import FormationChange, FormationGraph, FormationSchedule, GraphError
from agent.control.trajectory import LeaderTrajectory

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class ScenarioError(ValueError):
    """A scenario that cannot be flown; str() lists every field-level problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PlantOverride(_Strict):
    """Fields of sitl/plant.py PlantParams to change (sitl/scenario.py checks the two agree)."""

    velocity_time_constant_s: float | None = Field(None, gt=0)
    velocity_integral_gain: float | None = Field(None, ge=0)
    max_acceleration_mps2: float | None = Field(None, gt=0)
    max_vertical_acceleration_mps2: float | None = Field(None, gt=0)
    max_speed_mps: float | None = Field(None, gt=0)
    max_vertical_speed_mps: float | None = Field(None, gt=0)
    drag_per_s: float | None = Field(None, ge=0)
    quadratic_drag_per_m: float | None = Field(None, ge=0)
    latency_s: float | None = Field(None, ge=0, le=1.0)
    max_jerk_mps3: float | None = Field(None, gt=0)

    def changes(self) -> dict[str, float]:
        """The fields set, by name."""
        return {k: v for k, v in self.model_dump().items() if v is not None}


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


class PlantChange(_Strict):
    t_s: float = Field(ge=0)
    drones: list[int] = Field(min_length=1)
    plant: PlantOverride


class FormationChangeSpec(_Strict):
    t_s: float = Field(ge=0)
    scale: float | None = Field(None, gt=0)
    offsets: dict[int, Vec3] | None = None


class SensorSpec(_Strict):
    position_noise_m: float = Field(0.01, ge=0)
    velocity_noise_mps: float = Field(0.02, ge=0)


class LimitsSpec(_Strict):
    max_speed_mps: float = Field(8.0, gt=0)
    max_vertical_speed_mps: float = Field(3.0, gt=0)
    min_separation_m: float = Field(0.5, ge=0)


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
    sensors: SensorSpec = SensorSpec()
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
        if [c.t_s for c in self.formation_changes] != sorted(c.t_s for c in self.formation_changes):
            raise ValueError("formation_changes must be in time order")
        try:
            self.graph()
        except GraphError as exc:
            raise ValueError(str(exc)) from None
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

    def leader_start_m(self) -> np.ndarray:
        """The leader's initial position in the swarm NED frame (above the swarm origin)."""
        return np.array([0.0, 0.0, -self.leader.trajectory.altitude_m])

    def event_times(self) -> list[float]:
        """Times after which settling is no longer measured: first gust, plant or formation change."""
        times = [g.t_s for g in self.wind.all_gusts()]
        times += [c.t_s for c in self.plant_changes] + [c.t_s for c in self.formation_changes]
        return sorted(times)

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
        data = yaml.safe_load(text)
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
