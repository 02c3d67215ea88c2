"""PX4 parameters `ddsmc preflight` reads, with PX4's own defaults, so a stub vehicle answers them as PX4 does.

Values from PX4 SITL's parameter metadata (/work/shared/px4-sitl/etc/extras/parameters.json.xz): the
geofence (GF_ACTION 2 = Hold, no distance limits), the velocity limits and loop gains of the plant the
controller's gains were tuned on, and the low-battery threshold. The stub does not act on them (no
geofence of its own); it only reports them, as a real vehicle's parameter server would.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

PARAM_INT32 = mavlink.MAV_PARAM_TYPE_INT32
PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

PREFLIGHT_PARAMS: dict[str, tuple[float, int]] = {
    "GF_ACTION": (2.0, PARAM_INT32),
    "GF_MAX_HOR_DIST": (0.0, PARAM_REAL32),
    "GF_MAX_VER_DIST": (0.0, PARAM_REAL32),
    "MPC_XY_VEL_MAX": (12.0, PARAM_REAL32),
    "MPC_XY_VEL_P_ACC": (1.8, PARAM_REAL32),
    "MPC_Z_VEL_P_ACC": (4.0, PARAM_REAL32),
    "BAT_LOW_THR": (0.15, PARAM_REAL32),
}
