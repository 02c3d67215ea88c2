"""What the pure runtime needs of a drone's plan (agent/config.py's SwarmPlan.core_settings builds it;
the runtime never reads the config itself)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from agent.control.law import CommandLimits
from agent.runtime.guard import GuardSettings
from agent.runtime.plausibility import PlausibilitySettings


@dataclass(frozen=True)
class CoreSettings:
    drone_id: int
    ids: tuple[int, ...]
    neighbours: tuple[int, ...]
    sees_leader: bool
    offsets: Mapping[int, np.ndarray]
    controller: str
    gains: Mapping[str, object]
    limits: CommandLimits
    rate_hz: float
    takeoff_altitude_m: float
    neighbour_timeout_s: float = 0.5
    own_timeout_s: float = 0.3
    leader_timeout_s: float = 0.5
    healthy_timeout_s: float = 60.0
    hold_before_land_s: float = 30.0
    recover_s: float = 0.5
    auto_takeoff: bool = False
    guard: GuardSettings = field(default_factory=GuardSettings)
    """Separation / geofence / speed limits applied to every formation setpoint (runtime/guard.py)."""
    proximity_timeout_s: float = 0.5
    """States of *any* swarm drone (not only graph neighbours) count for separation this long."""
    land_battery_pct: float = 0.0
    """LAND below this battery percentage (0: off; configs cannot set it below 5)."""
    takeoff_timeout_s: float = 60.0
    """LAND when a takeoff has not reached its altitude (HOVER) after this long."""
    plausibility: PlausibilitySettings = field(default_factory=PlausibilitySettings)
    """What a state must satisfy before it steers this drone (agent/runtime/plausibility.py)."""
    obstacle_memory_s: float = 300.0
    """A drone silent for longer than proximity_timeout_s stays a still obstacle this long ..."""
    obstacle_coast_s: float = 1.0
    """... where it is after coasting this long on its last velocity (PX4's COM_OF_LOSS_T) ..."""
    obstacle_brake_s: float = 0.75
    """... and up to this much more of it while PX4's Hold stops it: the velocity loop's 0.55 s and the
    0.2 s dead time of PX4's default plant (a killed drone at 0.91 m/s parked 1.45 m, at most 1.58 m,
    past where it was killed; 1.75 s x 0.91 m/s = 1.6 m: docs/decisions/0104)."""
    velocity_consistency_s: float = 0.25
    """The own velocity is pulled onto the derivative of the own position over this time
    (agent/runtime/velocity_consistency.py); 0: the autopilot's velocity as reported."""
    velocity_feedforward: bool = True
    """The filter's bias is added to every formation setpoint (docs/decisions/0042)."""
    spare: bool = False
    """A spare ignores the swarm-wide TAKEOFF and START until the leader admits it (a START for it alone)."""
    """A drone silent for longer than proximity_timeout_s stays a still obstacle at its last position this long."""
