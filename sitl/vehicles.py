"""The vehicles a full-stack flight flies (sitl/stack.py): the SITL stub, or autopilots of someone else's.

A backend tells the harness where each drone's agent connects (a MAVSDK URL), starts and stops what it
owns, hands truth to observers (sitl/truth.py) if it has any, and hears when formation flight starts
(the stub switches the scenario's wind on then, as the batch simulator has it from t = 0).
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Mapping
from typing import Protocol

from sitl.launcher import Launcher, VehicleSpec
from sitl.params import FIELD_PARAMS
from sitl.ports import free_port_block
from sitl.scenario import Scenario
from sitl.truth import Observer
from sitl.wind import Gust, WindParams


class Vehicles(Protocol):
    """What StackFlight needs of the autopilots it flies."""

    def url_of(self, drone_id: int) -> str:
        """The MAVSDK connection URL of the drone's autopilot (e.g. udpin://0.0.0.0:14540)."""
        ...

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def add_observer(self, fn: Observer) -> Callable[[], None]:
        """fn(TruthFrame) on every new true state (never called by a backend without truth)."""
        ...

    def formation_started(self, scenario: Scenario, seed: int) -> None:
        """Formation t = 0 (the leader's START): whatever the backend does at that moment."""
        ...


def shifted_wind(scenario: Scenario, t0_s: float) -> WindParams:
    """The scenario's wind with its gusts moved to start t0_s later (formation time on a running clock)."""
    w = scenario.wind_params()
    return w.updated(gusts=tuple(Gust(g.t_s + t0_s, g.duration_s, g.peak_mps, g.direction_deg) for g in w.gusts))


def scenario_specs(scenario: Scenario, params: Mapping[str, float] | None = None) -> list[VehicleSpec]:
    """One stub vehicle per drone: home on the ground below its start (leader start + start_m, z = 0)."""
    lead = scenario.leader_start_m()
    return [VehicleSpec(d.id, (float(lead[0] + d.start_m[0]), float(lead[1] + d.start_m[1]), 0.0),
                        scenario.plant_for(d.id), dict(params or {})) for d in scenario.drones]


class StubVehicles:
    """The scenario's drones as SITL stub vehicles, in this process (sitl/launcher.py).

    Calm air until formation_started, then (`wind`) the scenario's wind with its gusts at their
    formation times. With `estimate` the vehicles report, and fly their velocity loop on, the
    scenario's estimate (sitl/estimate.py), restarted at formation t = 0 from the flight's seed so the
    stack flies the very estimate errors the batch simulator draws for that seed; truth stays exact.
    Every vehicle carries FIELD_PARAMS, the PX4 settings docs/operations.md has an operator put on a
    swarm vehicle (offboard loss: Hold), and `params` on top (e.g. {"COM_OF_LOSS_T": 1.0}).
    `launcher` is public for fault hooks (set_fault, kill, set_wind) and its trace (record=True).
    `make_socket`: each vehicle's UDP socket (sitl/routed.py makes it in its drone's host namespace).
    """

    def __init__(self, scenario: Scenario, seed: int, *, stream_phases: str = "random",
                 params: Mapping[str, float] | None = None, record: bool = False, wind: bool = True,
                 estimate: bool = True, make_socket: Callable[[int], socket.socket] | None = None) -> None:
        self.scenario = scenario
        self.wind = wind
        base = free_port_block(max(scenario.ids), udp=True)
        specs = scenario_specs(scenario, {**FIELD_PARAMS, **(params or {})})
        self.launcher = Launcher(specs, base_port=base, physics_hz=scenario.physics_hz, seed=seed, record=record,
                                 estimate=scenario.estimate_params() if estimate else None,
                                 estimate_hz=scenario.rate_hz, stream_phases=stream_phases,
                                 make_socket=make_socket)

    def url_of(self, drone_id: int) -> str:
        return self.launcher.url_of(drone_id)

    def start(self) -> None:
        self.launcher.start()

    def stop(self) -> None:
        self.launcher.stop()

    def add_observer(self, fn: Observer) -> Callable[[], None]:
        return self.launcher.add_observer(fn)

    def formation_started(self, scenario: Scenario, seed: int) -> None:
        self.launcher.restart_estimate(seed)
        if self.wind:
            self.launcher.set_wind(shifted_wind(scenario, self.launcher.sim_time), seed)


class ExternalVehicles:
    """Autopilots someone else runs (real PX4 SITL, hardware): their URLs, and a truth source if any.

    `truth`: a callable that registers an observer with whatever provides ground truth for these
    vehicles and returns its remover (None: no truth; the flight is then judged on what the drones
    report). Starting and stopping the autopilots is the caller's business.
    """

    def __init__(self, urls: Mapping[int, str],
                 truth: Callable[[Observer], Callable[[], None]] | None = None) -> None:
        self.urls = dict(urls)
        self._truth = truth

    def url_of(self, drone_id: int) -> str:
        return self.urls[drone_id]

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def add_observer(self, fn: Observer) -> Callable[[], None]:
        if self._truth is None:
            return lambda: None
        return self._truth(fn)

    def formation_started(self, scenario: Scenario, seed: int) -> None:
        pass
