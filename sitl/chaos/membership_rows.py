"""Catalogue rows of a swarm that changes: a spare taking a killed drone's place (agent/runtime/joining.py)."""

from __future__ import annotations

from agent.runtime.types import Phase
from sitl.chaos.plan import COM_OF_LOSS_T, FaultPlan

FORMATION = frozenset({Phase.FORMATION})


def spare_replaces(drones: int, mid: int, leaf: int, dependant: int) -> FaultPlan:
    """Drone `mid` killed; the flight's one spare (id drones + 1, sitl/scenario.py with_spares) takes its
    place; `leaf` heard only `mid`, `dependant` heard it and another."""
    spare = drones + 1
    return FaultPlan(
        "spare replaces a killed drone", f"drone {mid}'s agent killed (PX4 Hold); the leader re-plans as above, "
        f"then spare {spare} (on the ground, READY) takes off, flies into {mid}'s slot on the leader's state with "
        f"its separation guard around every drone, and within 0.3 m of the slot drone {leaf} (heard only {mid}) "
        f"hears {spare}; no separation violation",
        lambda fl: fl.kill_agent(mid), target=mid, start_s=10.0, duration_s=25.0, after_s=0.0, safe=(mid,),
        safe_within_s=COM_OF_LOSS_T + 0.4, healthy=tuple(i for i in range(1, drones + 1) if i != mid),
        final_phase={spare: FORMATION, leaf: FORMATION, dependant: FORMATION}, reparented=(leaf, dependant),
        reparent_within_s=1.0, spares=1, hears_at_end={leaf: spare}, join_within_s=25.0)
