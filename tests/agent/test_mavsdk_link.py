"""The MAVSDK adapter's pure part: geodetic -> swarm NED agrees with pymap3d."""

from __future__ import annotations

import numpy as np
import pymap3d
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.io.mavsdk_link import GeoToSwarm

ORIGIN = (47.397742, 8.545594, 488.0)


@settings(max_examples=100, deadline=None)
@given(lat0=st.floats(-80, 80), lon0=st.floats(-180, 180), h0=st.floats(-100, 3000),
       dn=st.floats(-2000, 2000), de=st.floats(-2000, 2000), dd=st.floats(-500, 100))
def test_swarm_frame_agrees_with_pymap3d(lat0, lon0, h0, dn, de, dd):
    lat, lon, alt = pymap3d.ned2geodetic(dn, de, dd, lat0, lon0, h0)
    got = GeoToSwarm((lat0, lon0, h0))(lat, lon, alt)
    want = np.array(pymap3d.geodetic2ned(lat, lon, alt, lat0, lon0, h0), float)
    assert got.shape == (3,) and got.dtype == np.float64
    assert np.max(np.abs(got - want)) < 1e-8  # float64 ECEF: an ulp of 6.4e6 m is 1e-9 m
    assert np.max(np.abs(got - [dn, de, dd])) < 1e-6  # and round-trips the stub's conversion


def test_origin_is_zero():
    assert np.array_equal(GeoToSwarm(ORIGIN)(*ORIGIN), np.zeros(3))
