"""`ddsmc preflight`: what the vehicle reports, judged against the drone's config. Pure: a snapshot in, rows out.

The snapshot (agent/io/px4_probe.py reads it through MAVSDK: the param plugin and telemetry) holds PX4's
parameters, battery, GPS, EKF health and the offset of this computer's clock to PX4's GPS time
(SYSTEM_TIME). Each row is ok, warn or block; any block makes the command exit 1 (docs/operations.md §7
says why each parameter matters).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

from agent.clock_sync import CLOCK_OFFSET_MAX_S
from agent.config import SwarmPlan

Level = Literal["ok", "warn", "block"]

PARAMS = ("MAV_SYS_ID", "COM_OBL_RC_ACT", "COM_OF_LOSS_T", "GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST",
          "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_XY_P", "MPC_Z_P", "MPC_XY_VEL_P_ACC",
          "MPC_Z_VEL_P_ACC")
"""Read from the vehicle; INT32 ones are MAV_SYS_ID, COM_OBL_RC_ACT and GF_ACTION."""
INT_PARAMS = frozenset({"MAV_SYS_ID", "COM_OBL_RC_ACT", "GF_ACTION"})
TUNED_PLANT = {"MPC_XY_P": 0.95, "MPC_Z_P": 1.0, "MPC_XY_VEL_P_ACC": 1.8, "MPC_Z_VEL_P_ACC": 4.0}
"""PX4's defaults: the position/velocity loops the controller's gains were tuned on (docs/controller.md)."""
OBL_ACTIONS = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return", 4: "Land", 5: "Hold", 6: "Terminate",
               7: "Disarm"}
GPS_MIN_SATELLITES = 6
BATTERY_MARGIN_PCT = 20.0
"""Take off only with this much above the config's land-on-low-battery threshold."""


@dataclass(frozen=True)
class Px4Snapshot:
    params: Mapping[str, float | None]
    """None: the vehicle did not answer for that parameter."""
    battery_v: float | None = None
    battery_pct: float | None = None
    gps_fix: int | None = None
    """MAVLink GPS_FIX_TYPE: 3 = 3D, 5 = RTK float, 6 = RTK fixed."""
    satellites: int | None = None
    health: Mapping[str, bool] = field(default_factory=dict)
    clock_offset_s: float | None = None
    """This computer's wall clock minus PX4's SYSTEM_TIME (None: none received)."""
    autopilot_version: str = ""


@dataclass(frozen=True)
class Row:
    check: str
    value: str
    expected: str
    level: Level

    @property
    def blocking(self) -> bool:
        return self.level == "block"


def _fmt(v: float | None) -> str:
    if v is None:
        return "no answer"
    return str(int(v)) if float(v).is_integer() else f"{v:g}"


def _param_rows(s: Px4Snapshot, plan: SwarmPlan) -> list[Row]:
    p, cfg = s.params, plan.config
    rows = []
    sysid = p.get("MAV_SYS_ID")
    rows.append(Row("MAV_SYS_ID", _fmt(sysid), f"= drone_id {plan.drone_id}",
                    "ok" if sysid is not None and int(sysid) == plan.drone_id else "block"))
    obl = p.get("COM_OBL_RC_ACT")
    name = OBL_ACTIONS.get(int(obl), "?") if obl is not None else "no answer"
    rows.append(Row("COM_OBL_RC_ACT", f"{_fmt(obl)} ({name})", "5 Hold or 4 Land",
                    "ok" if obl is not None and int(obl) in (4, 5) else "block"))
    loss = p.get("COM_OF_LOSS_T")
    lvl: Level = "block" if loss is None or loss > 2.0 else "warn" if loss > 0.5 else "ok"
    rows.append(Row("COM_OF_LOSS_T", f"{_fmt(loss)} s", "<= 0.5 s", lvl))
    fence = cfg.safety.geofence
    act = p.get("GF_ACTION")
    if fence is None:
        rows.append(Row("GF_ACTION", _fmt(act), "swarm has no geofence: PX4's is the only one", "warn"
                        if act is None or int(act) == 0 else "ok"))
    else:
        rows.append(Row("GF_ACTION", _fmt(act), "not 0 (None): PX4's fence backs the swarm's",
                        "warn" if act is None or int(act) == 0 else "ok"))
        hor = max((abs(x) for ax in (fence.north_m, fence.east_m) if ax is not None for x in ax), default=0.0)
        ver = max((abs(x) for x in fence.down_m), default=0.0) if fence.down_m is not None else 0.0
        for pname, need in (("GF_MAX_HOR_DIST", hor), ("GF_MAX_VER_DIST", ver)):
            v = p.get(pname)
            inside = v is not None and 0 < v < need
            rows.append(Row(pname, f"{_fmt(v)} m", f"0 or >= the swarm fence's {need:g} m",
                            "block" if inside else "warn" if v is None else "ok"))
    lim = plan.limits
    for pname, need in (("MPC_XY_VEL_MAX", lim.max_speed_mps), ("MPC_Z_VEL_MAX_UP", lim.max_vertical_speed_mps),
                        ("MPC_Z_VEL_MAX_DN", lim.max_vertical_speed_mps)):
        v = p.get(pname)
        rows.append(Row(pname, f"{_fmt(v)} m/s", f">= limits {need:g} m/s (else it saturates silently)",
                        "block" if v is None or v < need else "ok"))
    for pname, tuned in TUNED_PLANT.items():
        v = p.get(pname)
        same = v is not None and math.isclose(v, tuned, rel_tol=1e-3)
        rows.append(Row(pname, _fmt(v), f"{tuned:g} (the plant the gains were tuned on)", "ok" if same else "warn"))
    return rows


def _vehicle_rows(s: Px4Snapshot, plan: SwarmPlan) -> list[Row]:
    rows = []
    need = plan.config.safety.land_battery_pct + BATTERY_MARGIN_PCT
    pct = s.battery_pct
    rows.append(Row("battery", f"{_fmt(s.battery_v)} V, {_fmt(pct)} %", f">= {need:g} %",
                    "block" if pct is None or pct < need else "ok"))
    fix, sats = s.gps_fix, s.satellites
    ok3d = fix is not None and fix >= 3 and (sats or 0) >= GPS_MIN_SATELLITES
    rows.append(Row("GPS", f"fix {_fmt(fix)}, {_fmt(sats)} satellites",
                    f"3D fix, >= {GPS_MIN_SATELLITES} satellites (RTK fixed = 6 in the field)",
                    "ok" if ok3d and fix == 6 else "warn" if ok3d else "block"))
    needed = ("is_local_position_ok", "is_global_position_ok", "is_home_position_ok")
    bad = [k.removeprefix("is_").removesuffix("_ok") for k in needed if not s.health.get(k, False)]
    rows.append(Row("EKF", "ok" if not bad else "not ok: " + ", ".join(bad), "local, global, home position ok",
                    "block" if bad else "ok"))
    off = s.clock_offset_s
    rows.append(Row("clock offset to PX4 GPS time", "none received" if off is None else f"{1e3 * off:+.1f} ms",
                    f"|offset| <= {1e3 * CLOCK_OFFSET_MAX_S:g} ms (chrony, docs/operations.md)",
                    "warn" if off is None else "ok" if abs(off) <= CLOCK_OFFSET_MAX_S else "block"))
    return rows


def evaluate(s: Px4Snapshot, plan: SwarmPlan, agent_version: str) -> list[Row]:
    """Every row, in the order an operator reads them."""
    return [*_param_rows(s, plan), *_vehicle_rows(s, plan), Row("agent version", agent_version, "the swarm's", "ok")]
