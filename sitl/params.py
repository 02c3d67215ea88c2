"""The PX4 parameters a stub vehicle honours: PX4's defaults, and one typed store per vehicle.

Pure data: `VehicleCore` reads its behaviour from a `ParamStore`, the MAVLink shell serves it over the
parameter protocol (sitl/link/params.py). A parameter the stub should honour is one row here and one
`p(name)` where the behaviour is.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

from pymavlink.dialects.v20 import common as mavlink

from sitl.px4_preflight_params import PREFLIGHT_PARAMS

PARAM_INT32 = mavlink.MAV_PARAM_TYPE_INT32
PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

DEFAULT_PARAMS: dict[str, tuple[float, int]] = {
    # name: (default, MAV_PARAM_TYPE). Only parameters the stub honours, plus identity ones MAVSDK
    # or agents may read. Values are PX4's multicopter defaults (PX4 SITL's parameter metadata and
    # rc.mc_defaults, which sets RTL_RETURN_ALT 30).
    "MIS_TAKEOFF_ALT": (2.5, PARAM_REAL32),
    "COM_SPOOLUP_TIME": (1.0, PARAM_REAL32),
    "MPC_TKO_SPEED": (1.5, PARAM_REAL32),
    "MPC_TKO_RAMP_T": (3.0, PARAM_REAL32),
    "MPC_LAND_SPEED": (0.7, PARAM_REAL32),
    "MPC_LAND_CRWL": (0.3, PARAM_REAL32),
    "MPC_LAND_ALT1": (10.0, PARAM_REAL32),
    "MPC_LAND_ALT2": (5.0, PARAM_REAL32),
    "MPC_LAND_ALT3": (1.0, PARAM_REAL32),
    "MPC_Z_VEL_MAX_DN": (1.5, PARAM_REAL32),
    "MPC_Z_VEL_MAX_UP": (3.0, PARAM_REAL32),
    "MPC_Z_V_AUTO_DN": (1.5, PARAM_REAL32),
    "MPC_ACC_UP_MAX": (4.0, PARAM_REAL32),
    "MPC_ACC_DOWN_MAX": (3.0, PARAM_REAL32),
    "MPC_JERK_AUTO": (4.0, PARAM_REAL32),
    "MPC_XY_CRUISE": (5.0, PARAM_REAL32),
    "MPC_XY_P": (0.95, PARAM_REAL32),
    "MPC_Z_P": (1.0, PARAM_REAL32),
    "NAV_MC_ALT_RAD": (0.8, PARAM_REAL32),
    "COM_OF_LOSS_T": (1.0, PARAM_REAL32),
    "COM_OBL_RC_ACT": (0.0, PARAM_INT32),
    "NAV_RCL_ACT": (2.0, PARAM_INT32),
    "COM_DISARM_LAND": (2.0, PARAM_REAL32),
    "COM_DISARM_PRFLT": (10.0, PARAM_REAL32),
    "NAV_DLL_ACT": (0.0, PARAM_INT32),
    "RTL_RETURN_ALT": (30.0, PARAM_REAL32),
    "RTL_MIN_DIST": (10.0, PARAM_REAL32),
    "MAV_SYS_ID": (1.0, PARAM_INT32),
    "MAV_TYPE": (2.0, PARAM_INT32),
    "SYS_AUTOSTART": (10040.0, PARAM_INT32),
    **PREFLIGHT_PARAMS,  # reported only: what `ddsmc preflight` reads (sitl/px4_preflight_params.py)
}

FIELD_PARAMS: dict[str, float] = {"COM_OBL_RC_ACT": 5.0}
"""What docs/operations.md has an operator set on every swarm vehicle: on offboard loss Hold (5),
not PX4's default (Position mode, which without RC becomes Return and flies a dead agent's drone
home through the formation). The demo and the chaos runner set it on their stub vehicles as an
operator sets it on real ones; the stub's own defaults stay PX4's."""


class ParamStore:
    """Name -> (value, MAV_PARAM_TYPE). Values are floats; an INT32 parameter holds whole numbers only."""

    def __init__(self, defaults: Mapping[str, tuple[float, int]] = DEFAULT_PARAMS,
                 overrides: Mapping[str, float] | None = None) -> None:
        self._values: dict[str, float] = {k: float(v) for k, (v, _) in defaults.items()}
        self._types: dict[str, int] = {k: t for k, (_, t) in defaults.items()}
        for k, v in (overrides or {}).items():
            self.set(k, v)

    def get(self, name: str) -> float:
        return self._values[name]

    def type_of(self, name: str) -> int:
        return self._types[name]

    def set(self, name: str, value: float) -> bool:
        """Set a known parameter (INT32 truncated to a whole number); False for an unknown name."""
        if name not in self._values:
            return False
        self._values[name] = float(int(value)) if self._types[name] == PARAM_INT32 else float(value)
        return True

    def names(self) -> list[str]:
        """Every name in the order the parameter protocol indexes them (sorted)."""
        return sorted(self._values)

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._values)
