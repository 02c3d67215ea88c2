"""Frame conventions for the SITL stub and the swarm (see docs/sitl.md, "Frames").

* Swarm frame: local NED (x north, y east, z down, metres) whose origin is a shared geodetic
  point, the swarm origin (default: PX4 SITL's default home, 47.397742 N, 8.545594 E, 488 m AMSL).
  Wind is defined in this frame, and agents must express formation geometry in it.
* Vehicle local frame: NED whose origin is that vehicle's own home (where it powered up on the
  ground), exactly as PX4's LOCAL_POSITION_NED. Two vehicles' local frames differ by a translation
  of a few metres; nothing guarantees they share an origin, so agents must go through GPS:
  swarm_ned = SwarmFrame(origin).to_ned(lat, lon, alt) of GLOBAL_POSITION_INT (or, equivalently,
  local + to_ned(home) using HOME_POSITION).
* Altitudes are AMSL metres (GLOBAL_POSITION_INT.alt / 1000). We treat AMSL as the ellipsoid height
  (no geoid model): both directions use the same convention, so round trips are exact.

Exact conversions use pymap3d (WGS-84). pymap3d costs ~0.2 ms a call in pure Python, too slow for
50 Hz telemetry of many vehicles, so the stub uses `TangentPlane`, a first-order expansion around
each vehicle's home: its error grows as d^2 / R_earth (< 2 cm at 500 m from home), far below
GPS noise, and it is exact at home itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# PX4 SITL's default home (PX4_HOME_LAT/LON/ALT), so stub and real SITL fly over the same spot.
DEFAULT_SWARM_ORIGIN: tuple[float, float, float] = (47.397742, 8.545594, 488.0)

_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class Geodetic:
    lat_deg: float
    lon_deg: float
    alt_m: float
    """AMSL (treated as ellipsoidal height, see module docstring)."""


class SwarmFrame:
    """Exact conversions between geodetic coordinates and the swarm NED frame."""

    def __init__(self, origin: tuple[float, float, float] = DEFAULT_SWARM_ORIGIN) -> None:
        self.origin = Geodetic(*origin)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> FloatArray:
        o = self.origin
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, o.lat_deg, o.lon_deg, o.alt_m)
        return np.array([float(n), float(e), float(d)])

    def to_geodetic(self, ned: FloatArray | list[float] | tuple[float, float, float]) -> Geodetic:
        o = self.origin
        n, e, d = (float(v) for v in ned)
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, o.lat_deg, o.lon_deg, o.alt_m)
        return Geodetic(float(lat), float(lon), float(alt))


class TangentPlane:
    """Fast local NED <-> geodetic around one reference point (a vehicle's home)."""

    def __init__(self, ref: Geodetic) -> None:
        self.ref = ref
        lat = math.radians(ref.lat_deg)
        s = math.sin(lat)
        w = math.sqrt(1.0 - _WGS84_E2 * s * s)
        r_meridian = _WGS84_A * (1.0 - _WGS84_E2) / (w**3) + ref.alt_m
        r_normal = _WGS84_A / w + ref.alt_m
        # Degrees per metre north and east at the reference point.
        self.deg_per_m_n = math.degrees(1.0 / r_meridian)
        self.deg_per_m_e = math.degrees(1.0 / (r_normal * math.cos(lat)))

    def to_geodetic(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        r = self.ref
        return (r.lat_deg + n * self.deg_per_m_n, r.lon_deg + e * self.deg_per_m_e, r.alt_m - d)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        r = self.ref
        return ((lat_deg - r.lat_deg) / self.deg_per_m_n, (lon_deg - r.lon_deg) / self.deg_per_m_e,
                r.alt_m - alt_m)
