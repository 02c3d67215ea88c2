"""Every Zenoh key expression of a swarm, defined once.

    <swarm>/drone/<id>/state    STATE, each agent at its control rate
    <swarm>/drone/<id>/proximity  STATE again, at zenoh.proximity_rate_hz: what drones that are not its
                                graph neighbours hear of it (their separation guard)
    <swarm>/drone/<id>/diag     DIAG, the agent's controller diagnostics for the ground station
    <swarm>/leader/state        LEADER, the virtual leader
    <swarm>/command             COMMAND, the leader or a ground tool
    <swarm>/flight              the leader's flight id (agent/io/flight_logs_zenoh.py)
    <swarm>/drone/<id>/logs/<flight>/<file>   queryable: a drone's flight-log files (`ddsmc logs collect`)
    <swarm>/operator/formation  COMMAND (FORMATION), a ground tool's formation request to the leader

The publishers, the subscribers, the dashboard and the access-control rules
(agent/io/zenoh_security.py) all build their keys here, so a key can never differ between the
one who puts and the one the ACL lets put.
"""

from __future__ import annotations

from dataclasses import dataclass


def _drone(swarm: str, who: str, what: str) -> str:
    return f"{swarm}/drone/{who}/{what}"


def state_key(swarm: str, drone_id: int) -> str:
    return _drone(swarm, str(int(drone_id)), "state")


def proximity_key(swarm: str, drone_id: int) -> str:
    return _drone(swarm, str(int(drone_id)), "proximity")


def diag_key(swarm: str, drone_id: int) -> str:
    return _drone(swarm, str(int(drone_id)), "diag")


def leader_key(swarm: str) -> str:
    return f"{swarm}/leader/state"


def command_key(swarm: str) -> str:
    return f"{swarm}/command"


def flight_key(swarm: str) -> str:
    return f"{swarm}/flight"


def logs_key(swarm: str, drone: int | str, flight: str = "**", name: str | None = None) -> str:
    base = _drone(swarm, str(drone), f"logs/{flight}")
    return base if name is None else f"{base}/{name}"


def formation_request_key(swarm: str) -> str:
    """Where a ground tool asks the leader for a formation change (the leader validates, then commands it)."""
    return f"{swarm}/operator/formation"


@dataclass(frozen=True)
class SwarmKeys:
    """The keys of one swarm, as an object (the ACL builder, the dashboard)."""

    swarm: str

    def drone_state(self, drone_id: int) -> str:
        return state_key(self.swarm, drone_id)

    def drone_proximity(self, drone_id: int) -> str:
        return proximity_key(self.swarm, drone_id)

    def drone_diag(self, drone_id: int) -> str:
        return diag_key(self.swarm, drone_id)

    @property
    def command(self) -> str:
        return command_key(self.swarm)

    @property
    def leader_state(self) -> str:
        return leader_key(self.swarm)

    @property
    def all_states(self) -> str:
        """Every drone's state (the leader and the dashboard subscribe to it)."""
        return _drone(self.swarm, "*", "state")

    @property
    def all_diags(self) -> str:
        return _drone(self.swarm, "*", "diag")

    @property
    def flight(self) -> str:
        return flight_key(self.swarm)

    @property
    def all_logs(self) -> str:
        return logs_key(self.swarm, "*")

    @property
    def everything(self) -> str:
        return f"{self.swarm}/**"
