"""A socket-free swarm for tests: real AgentCores, a simple kinematic vehicle per drone, a virtual
leader and a hand-delivered message bus with hooks to drop or delay what a test chooses.

Messages published at tick k are delivered before tick k+1 (one control period of latency, as a
real bus gives at worst). The vehicle obeys the same actions the app would send MAVSDK.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agent.control.law import CommandLimits
from agent.control.trajectory import LeaderTrajectory
from agent.records.publish import state_message
from agent.records.tick import TickInputs, TickRecord
from agent.runtime.core import AgentCore
from agent.runtime.settings import CoreSettings
from agent.runtime.state_machine import ActionKind, VehicleStatus
from agent.runtime.types import CommandKind, CommandMsg, LeaderMsg, Phase, StateMsg
from agent.scenario import Scenario
from sitl.metrics import formation_error

TAU_S = 0.25


@dataclass
class SimVehicle:
    p: np.ndarray
    q: np.ndarray = field(default_factory=lambda: np.zeros(3))
    armed: bool = False
    mode: str = "hold"
    target: np.ndarray | None = None
    setpoint: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ground_z: float = 0.0
    reject: set[ActionKind] = field(default_factory=set)
    px4_mode: str | None = None
    """A mode set by the pilot or by PX4 itself (overrides what the agent asked: "POSCTL", "RETURN_TO_LAUNCH")."""
    released: int = 0

    def act(self, kind: ActionKind, altitude: float | None) -> bool:
        if kind in self.reject:
            return False
        if kind is ActionKind.ARM:
            self.armed = True
        elif kind is ActionKind.TAKEOFF:
            assert altitude is not None
            self.mode, self.target = "takeoff", np.array([self.p[0], self.p[1], -altitude])
        elif kind is ActionKind.START_OFFBOARD:
            self.mode = "offboard"
        elif kind is ActionKind.HOLD:
            self.mode, self.target = "hold", self.p.copy()
        elif kind is ActionKind.LAND:
            self.mode = "land"
        elif kind is ActionKind.RELEASE:
            self.released += 1
            return True
        self.px4_mode = None  # a mode change the agent asked for, accepted
        return True

    @property
    def flight_mode(self) -> str:
        """What MAVSDK's flight-mode telemetry would say."""
        if self.px4_mode is not None:
            return self.px4_mode
        return {"offboard": "OFFBOARD", "takeoff": "TAKEOFF", "land": "LAND"}.get(self.mode, "HOLD")

    @property
    def in_air(self) -> bool:
        return self.p[2] < self.ground_z - 0.1

    def step(self, dt: float, wind: np.ndarray) -> None:
        if not self.armed:
            self.q[:] = 0
            return
        if self.px4_mode is not None:
            want = np.zeros(3)  # the pilot (or PX4's RTL) flies it: held here, only the agent is out
        elif self.mode == "offboard":
            want = self.setpoint
        elif self.mode in ("takeoff", "hold") and self.target is not None:
            want = np.clip(1.0 * (self.target - self.p), -2.0, 2.0)
        elif self.mode == "land":
            want = np.array([0.0, 0.0, 1.0])
        else:
            want = np.zeros(3)
        self.q += (want - self.q) * (dt / TAU_S)
        self.p += (self.q + wind) * dt
        if self.p[2] >= self.ground_z:
            self.p[2] = self.ground_z
            if self.mode == "land":
                self.armed = False
                self.mode = "hold"


def settings_for(scn: Scenario, drone_id: int, **over: object) -> CoreSettings:
    d = scn.drone(drone_id)
    kw: dict[str, object] = dict(
        drone_id=drone_id, ids=scn.ids, neighbours=tuple(d.neighbours), sees_leader=d.sees_leader,
        offsets={x.id: np.array(x.offset_m) for x in scn.drones}, controller=scn.controller.type,
        gains=scn.controller.gains, limits=CommandLimits(scn.limits.max_speed_mps, scn.limits.max_vertical_speed_mps),
        rate_hz=scn.rate_hz, takeoff_altitude_m=scn.leader.trajectory.altitude_m, spare=d.spare)
    kw.update(over)
    return CoreSettings(**kw)  # type: ignore[arg-type]


def three_drones(name: str, third_hears: int = 1, third_offset: tuple[float, float, float] = (-3.0, 3.0, 0.0)
                 ) -> Scenario:
    """A hovering leader at 10 m, drone 1 hearing it, 2 hearing 1, 3 hearing `third_hears`; each
    starts at its slot (the safety tests' small swarm)."""
    from agent.scenario import parse_scenario

    return parse_scenario({
        "name": name, "duration_s": 60, "rate_hz": 50,
        "leader": {"trajectory": {"type": "hover", "altitude_m": 10.0}},
        "drones": [{"id": 1, "offset_m": [0, 0, 0], "start_m": [0, 0, 0], "sees_leader": True},
                   {"id": 2, "offset_m": [-3, -3, 0], "start_m": [-3, -3, 0], "neighbours": [1]},
                   {"id": 3, "offset_m": list(third_offset), "start_m": list(third_offset),
                    "neighbours": [third_hears]}]})


Filter = Callable[[int, StateMsg], bool]
"""(receiver id, message) -> deliver?"""


class SteppedSwarm:
    def __init__(self, scn: Scenario, traj: LeaderTrajectory | None = None, wind: np.ndarray | None = None,
                 wall: Callable[[float], float] | None = None, **settings: object) -> None:
        """`wall(now)`: the wall clock the drones stamp with at monotonic `now` (default: the same)."""
        self.scn = scn
        self.wall = wall or (lambda now: now)
        self.dt = scn.dt
        self.now = 100.0  # monotonic clocks do not start at 0
        self.traj = traj or LeaderTrajectory(kind="hover", altitude_m=scn.leader.trajectory.altitude_m)
        self.cores = {d.id: AgentCore(settings_for(scn, d.id, **settings)) for d in scn.drones}
        self.vehicles = {d.id: SimVehicle(p=np.array([d.start_m[0], d.start_m[1], 0.0])) for d in scn.drones}
        self.wind = np.zeros(3) if wind is None else wind
        self.filters: list[Filter] = []
        self.leader_on = True
        self.own_state_on: dict[int, bool] = {i: True for i in self.cores}
        self.nan_position: set[int] = set()
        self.mode: CommandKind | None = None
        self.t0: float | None = None
        self._inbox: list[StateMsg] = []
        self._seq = 0
        self.outputs: dict[int, TickRecord] = {}
        self.battery: dict[int, float | None] = {i: None for i in self.cores}
        """Each drone's battery report (None: none), handed to its tick."""
        self.position_offset: dict[int, np.ndarray] = {}
        """Added to a drone's own position fix (a GPS jump) before its core sees it."""
        self.tamper: Callable[[StateMsg], StateMsg] | None = None
        """Rewrites every state message on the bus (a lying drone, a stuck relay)."""
        self.listeners: list[Callable[[StateMsg, float], None]] = []
        """Also hear every state message put on the bus (e.g. a LeaderCore), with the receive time."""

    # -- swarm-level controls ---------------------------------------------------------------
    def command(self, kind: CommandKind, offsets: dict[int, tuple[float, float, float]] | None = None) -> None:
        self._seq += 1
        msg = CommandMsg(self._seq, self.now, kind, tuple(sorted((offsets or {}).items())))
        if kind is not CommandKind.FORMATION:
            self.mode = kind
        for c in self.cores.values():
            c.on_command(msg, self.now)

    def leader_t(self) -> float:
        return -1.0 if self.t0 is None else self.now - self.t0

    def phases(self) -> dict[int, Phase]:
        return {i: c.sm.phase for i, c in self.cores.items()}

    def error(self) -> float:
        p0, _ = self.traj.state(self.leader_t())
        p = np.array([self.vehicles[i].p for i in self.cores])
        d = np.array([self.cores[i].offsets[i] for i in self.cores])
        return float(formation_error(p, p0, d))

    # -- stepping ---------------------------------------------------------------------------
    def step(self) -> None:
        for msg in self._inbox:
            if self.tamper is not None:
                msg = self.tamper(msg)
            for hear in self.listeners:
                hear(msg, self.now)
            for i, c in self.cores.items():
                if i != msg.drone_id and all(f(i, msg) for f in self.filters):
                    c.on_peer(msg, self.now)
        self._inbox = []
        if self.leader_on:
            p0, q0 = self.traj.state(self.leader_t())
            self._seq += 1
            lm = LeaderMsg(self._seq, self.wall(self.now), self.leader_t(), tuple(p0), tuple(q0))
            for c in self.cores.values():
                c.on_leader(lm, self.now)
        for i, c in self.cores.items():
            v = self.vehicles[i]
            if self.own_state_on[i]:
                p = np.full(3, np.nan) if i in self.nan_position else v.p + self.position_offset.get(i, 0.0)
                c.on_position(p, self.now)
                c.on_velocity(v.q.copy(), self.now)
            out = c.tick(self.inputs(i))
            self.outputs[i] = out
            if out.setpoint is not None:
                v.setpoint = np.array(out.setpoint)
            for a in out.actions:
                c.action_done(self.now, a.kind, v.act(a.kind, a.altitude_m), "rejected by test vehicle")
            self._inbox.append(state_message(out))
        for v in self.vehicles.values():
            v.step(self.dt, self.wind)
        self.now += self.dt

    def inputs(self, drone_id: int) -> TickInputs:
        """What drone_id's tick gets now: the clock, its vehicle's status, its battery."""
        v = self.vehicles[drone_id]
        status = VehicleStatus(connected=True, healthy=True, armed=v.armed, in_air=v.in_air, flight_mode=v.flight_mode)
        return TickInputs(self.now, self.wall(self.now), status, battery_pct=self.battery[drone_id])

    def run(self, seconds: float, until: Callable[[SteppedSwarm], bool] | None = None) -> bool:
        for _ in range(round(seconds / self.dt)):
            self.step()
            if until is not None and until(self):
                return True
        return until is None

    def fly_to_formation(self) -> None:
        """TAKEOFF, wait for every drone to hover, START, leader trajectory starts (t = 0)."""
        self.run(0.5)
        self.command(CommandKind.TAKEOFF)
        assert self.run(30, lambda s: all(p is Phase.HOVER for p in s.phases().values())), self.phases()
        self.command(CommandKind.START)
        self.t0 = self.now
        assert self.run(1.0, lambda s: all(p is Phase.FORMATION for p in s.phases().values())), self.phases()
