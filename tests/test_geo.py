"""Geodesy must be right anywhere: antimeridian, southern hemisphere, high latitudes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mavferry.core import geo

EQUATOR_DEG_M = 2 * math.pi * 6378137.0 / 360  # one degree of longitude on the equator


def haversine_m(lat1, lon1, lat2, lon2, r=6371008.8):
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.asin(math.sqrt(a))


def test_antimeridian_is_short():
    d = geo.distance_m(0.0, 179.9, 0.0, -179.9)
    assert d == pytest.approx(0.2 * EQUATOR_DEG_M, rel=1e-9)


def test_high_latitude_degree_of_longitude():
    # 1° of the 78° N parallel: (π/180) N(φ) cos φ on WGS84, the geodesic is within a metre
    e2 = 0.00669437999014
    phi = math.radians(78.0)
    n_phi = 6378137.0 / math.sqrt(1 - e2 * math.sin(phi) ** 2)
    expect = math.radians(1.0) * n_phi * math.cos(phi)
    assert geo.distance_m(78.0, 15.0, 78.0, 16.0) == pytest.approx(expect, abs=1.0)


def test_southern_hemisphere_against_haversine():
    d = geo.distance_m(-33.8688, 151.2093, -37.8136, 144.9631)  # Sydney → Melbourne
    assert d == pytest.approx(haversine_m(-33.8688, 151.2093, -37.8136, 144.9631), rel=5e-3)
    assert 710_000 < d < 716_000


def test_destination_and_along_invert_inverse():
    az, _, d = geo.inverse(-45.0, 179.95, -45.02, -179.97)
    assert d < 10_000
    lat, lon = geo.destination(-45.0, 179.95, az, d)
    assert (lat, lon) == pytest.approx((-45.02, -179.97), abs=1e-9)
    mid = geo.along(-45.0, 179.95, -45.02, -179.97, 0.5)
    assert geo.distance_m(-45.0, 179.95, *mid) == pytest.approx(d / 2, abs=1e-6)


def test_distance_matrix_symmetric():
    lats, lons = [78.0, 78.01, 77.99], [179.99, -179.99, 0.0]
    m = geo.distance_matrix_m(lats, lons)
    assert np.allclose(m, m.T) and np.all(np.diag(m) == 0)
    assert m[0, 1] == pytest.approx(geo.distance_m(78.0, 179.99, 78.01, -179.99))


@pytest.mark.parametrize(
    ("lats", "lons"),
    [
        ([0.0, 0.001, -0.001], [179.999, -179.999, 180.0]),  # across the antimeridian
        ([-54.8, -54.81, -54.79], [-68.3, -68.31, -68.29]),  # Ushuaia
        ([78.22, 78.23, 78.21], [15.6, 15.7, 15.5]),  # Svalbard
    ],
)
def test_local_frame_is_metric_and_round_trips(lats, lons):
    frame = geo.LocalFrame.around(lats, lons)
    x, y = frame.to_xy(lats, lons)
    for i in range(3):
        for j in range(3):
            planar = math.hypot(x[i] - x[j], y[i] - y[j])
            assert planar == pytest.approx(
                geo.distance_m(lats[i], lons[i], lats[j], lons[j]), rel=1e-3, abs=0.01
            )
    lat2, lon2 = frame.to_lat_lon(x, y)
    assert np.allclose(lat2, lats, atol=1e-9)
    assert np.allclose(np.cos(np.radians(lon2 - np.array(lons))), 1.0, atol=1e-12)


@given(
    st.floats(-89.0, 89.0),
    st.floats(-180.0, 180.0),
    st.floats(0.0, 360.0),
    st.floats(1.0, 50_000.0),
)
def test_destination_distance_property(lat, lon, az, dist):
    lat2, lon2 = geo.destination(lat, lon, az, dist)
    assert geo.check_lat_lon(lat2, lon2) is None
    assert geo.distance_m(lat, lon, lat2, lon2) == pytest.approx(dist, rel=1e-9, abs=1e-6)


def test_check_lat_lon():
    assert geo.check_lat_lon(41.0, -7.0) is None
    assert "latitude" in (geo.check_lat_lon(91.0, 0.0) or "")
    assert "longitude" in (geo.check_lat_lon(0.0, 181.0) or "")
    assert "finite" in (geo.check_lat_lon(math.nan, 0.0) or "")
