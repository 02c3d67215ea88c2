"""PX4's vocabulary as MAVLink carries it: flight modes, landed states, command results, and what
PX4 does on an offboard loss for each COM_OBL_RC_ACT. Pure data; sitl/vehicle.py runs it."""

from __future__ import annotations

from enum import Enum, IntEnum

from pymavlink.dialects.v20 import common as mavlink

# MAVLink constants used by name (values from the common dialect)
MAV_RESULT_ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED: int = mavlink.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED: int = mavlink.MAV_RESULT_FAILED

FORCE_DISARM_MAGIC = 21196.0
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces a disarm in the air (PX4, MAVSDK kill())."""


class LandedState(IntEnum):
    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class FlightMode(Enum):
    """PX4 (main mode, sub mode) pairs; custom_mode packs them as (sub << 24) | (main << 16)."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)  # AUTO_LOITER
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    OFFBOARD = (6, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (sub << 24) | (main << 16)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> FlightMode | None:
        for m in cls:
            if m.value == (main, sub):
                return m
        # PX4 accepts DO_SET_MODE with sub 0 for non-AUTO main modes only.
        return None


AUTO_MODES = frozenset({FlightMode.TAKEOFF, FlightMode.HOLD, FlightMode.MISSION, FlightMode.RTL,
                        FlightMode.LAND})
PILOT_MODES = frozenset({FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL})
"""Modes a pilot flies on the sticks (selected from RC; the stub refuses them over MAVLink, as PX4 does
without RC)."""


OBL_ACTIONS: dict[int, str] = {3: "RTL", 4: "LAND", 5: "HOLD", 6: "TERMINATE", 7: "DISARM"}
"""COM_OBL_RC_ACT 3..7: Return, Land, Hold, Terminate, Disarm."""
RCL_ACTIONS: dict[int, str] = {1: "HOLD", 2: "RTL", 3: "LAND", 5: "TERMINATE", 6: "DISARM"}
"""NAV_RCL_ACT: 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm (others: Hold)."""


def offboard_loss_action(com_obl_rc_act: int, nav_rcl_act: int) -> str:
    """What PX4 does when the offboard signal is lost: COM_OBL_RC_ACT, where 0..2 (Position,
    Altitude, Stabilized) need manual control, which the stub never has: PX4 then runs the
    manual-control-loss action NAV_RCL_ACT (default 2, Return)."""
    if com_obl_rc_act in OBL_ACTIONS:
        return OBL_ACTIONS[com_obl_rc_act]
    return RCL_ACTIONS.get(nav_rcl_act, "HOLD")
