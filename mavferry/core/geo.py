"""Geodesy: the only module that talks to pyproj.

Distances and azimuths are WGS84 geodesics (``pyproj.Geod``), exact anywhere on
Earth: across the antimeridian, in the southern hemisphere, near the poles.
``LocalFrame`` is an azimuthal-equidistant projection centred on a set of points,
a metric x/y frame (east, north in metres) for features and plots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from typing import TypeAlias

import numpy as np
from pyproj import Geod, Transformer

_GEOD = Geod(ellps="WGS84")

#: Scalars, sequences or arrays of coordinates.
Coords: TypeAlias = "float | Sequence[float] | np.ndarray"


def check_lat_lon(lat_deg: float, lon_deg: float) -> str | None:
    """Return why ``(lat_deg, lon_deg)`` is not a WGS84 position, or None if it is."""
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
        return "is not finite"
    if not -90.0 <= lat_deg <= 90.0:
        return "latitude is outside [-90, 90]"
    if not -180.0 <= lon_deg <= 180.0:
        return "longitude is outside [-180, 180]"
    return None


def distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Geodesic distance in metres between two WGS84 points."""
    _, _, dist = _GEOD.inv(lon1_deg, lat1_deg, lon2_deg, lat2_deg)
    return float(dist)


def inverse(
    lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float
) -> tuple[float, float, float]:
    """Forward azimuth at point 1, back azimuth at point 2 (degrees) and distance (m)."""
    az12, az21, dist = _GEOD.inv(lon1_deg, lat1_deg, lon2_deg, lat2_deg)
    return float(az12), float(az21), float(dist)


def destination(
    lat_deg: float, lon_deg: float, azimuth_deg: float, distance_m: float
) -> tuple[float, float]:
    """The point ``distance_m`` along the geodesic leaving at ``azimuth_deg``: (lat, lon)."""
    lon2, lat2, _ = _GEOD.fwd(lon_deg, lat_deg, azimuth_deg, distance_m)
    return float(lat2), float(lon2)


def along(
    lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float, fraction: float
) -> tuple[float, float]:
    """The point a ``fraction`` (0..1) of the way along the geodesic from 1 to 2."""
    az12, _, dist = inverse(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    return destination(lat1_deg, lon1_deg, az12, dist * fraction)


def distance_matrix_m(lats_deg: Sequence[float], lons_deg: Sequence[float]) -> np.ndarray:
    """Symmetric matrix of geodesic distances (m) between all pairs of points."""
    n = len(lats_deg)
    i, j = np.triu_indices(n, k=1)
    lat = np.asarray(lats_deg, dtype=float)
    lon = np.asarray(lons_deg, dtype=float)
    out = np.zeros((n, n))
    if len(i):
        _, _, d = _GEOD.inv(lon[i], lat[i], lon[j], lat[j])
        out[i, j] = d
        out[j, i] = d
    return out


def centroid(lats_deg: Sequence[float], lons_deg: Sequence[float]) -> tuple[float, float]:
    """Spherical centroid (via unit vectors), correct across the antimeridian."""
    lat = np.radians(np.asarray(lats_deg, dtype=float))
    lon = np.radians(np.asarray(lons_deg, dtype=float))
    x = float(np.mean(np.cos(lat) * np.cos(lon)))
    y = float(np.mean(np.cos(lat) * np.sin(lon)))
    z = float(np.mean(np.sin(lat)))
    hyp = math.hypot(x, y)
    if hyp < 1e-12 and abs(z) < 1e-12:  # antipodal points: any centre will do
        return float(np.degrees(lat[0])), float(np.degrees(lon[0]))
    return math.degrees(math.atan2(z, hyp)), math.degrees(math.atan2(y, x))


@lru_cache(maxsize=256)
def _aeqd(lat0_deg: float, lon0_deg: float) -> tuple[Transformer, Transformer]:
    """The forward and inverse transformers of the frame (building one costs ~30 ms)."""
    crs = f"+proj=aeqd +lat_0={lat0_deg} +lon_0={lon0_deg} +ellps=WGS84 +units=m +no_defs"
    fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    return fwd, Transformer.from_crs(crs, "EPSG:4326", always_xy=True)


class LocalFrame:
    """Metric east/north frame (m) centred on ``(lat0_deg, lon0_deg)``.

    An azimuthal-equidistant projection: distances and bearings from the centre
    are exact, and over a few tens of km the distortion is far below a metre.
    """

    def __init__(self, lat0_deg: float, lon0_deg: float) -> None:
        self.lat0_deg = lat0_deg
        self.lon0_deg = lon0_deg
        self._fwd, self._inv = _aeqd(lat0_deg, lon0_deg)

    @classmethod
    def around(cls, lats_deg: Sequence[float], lons_deg: Sequence[float]) -> LocalFrame:
        """A frame centred on the spherical centroid of the points."""
        return cls(*centroid(lats_deg, lons_deg))

    def to_xy(self, lats_deg: Coords, lons_deg: Coords) -> tuple[np.ndarray, np.ndarray]:
        """(east_m, north_m) arrays for the given points."""
        x, y = self._fwd.transform(np.atleast_1d(lons_deg), np.atleast_1d(lats_deg))
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_lat_lon(self, east_m: Coords, north_m: Coords) -> tuple[np.ndarray, np.ndarray]:
        """(lat_deg, lon_deg) arrays for points given in this frame."""
        lon, lat = self._inv.transform(np.atleast_1d(east_m), np.atleast_1d(north_m))
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
