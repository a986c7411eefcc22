"""Airspace: no-fly zones, the operating area, and the legs that keep clear of them.

The only shapely user. A scenario's ``[[no_fly]]`` zones (polygons or circles) and
``[airspace]`` table (``margin_m``, an operating ``area`` or ``area_radius_m`` around
home, ``ceiling_m``) become an :class:`Airspace`; :class:`LegGeometry` gives the leg
between any two of the scenario's places (its nodes and home) as the shortest path that
keeps ``margin_m`` from every zone and stays ``margin_m`` inside the operating area.

Method (the classic one: Lozano-Pérez & Wesley 1979, *An algorithm for planning
collision-free paths among polyhedral obstacles*): in a local azimuthal-equidistant
frame (:class:`mavferry.core.geo.LocalFrame`, metres) every zone is grown by the margin
into an *obstacle* polygon; the shortest obstacle-avoiding path between two points is a
polyline whose inner vertices are obstacle vertices, so it is the shortest path in the
*visibility graph* over the terminals and the obstacle vertices (an edge wherever the
straight segment enters no obstacle and stays inside the area). Distances are solved by
one dense, vectorised Dijkstra per place (a place is an end, never a turn point), paths
read back from the predecessors.

Clearance is kept by construction: a polygon is grown with mitred corners (its edges are
offset lines, every boundary point at least the offset from the zone); a circle of radius
R becomes a regular n-gon *circumscribed* about radius R + margin (its chords lie outside
that circle); the offset is ``margin_m`` plus :data:`SLACK_M`, so the planar frame's
distortion (well under a millimetre over tens of km) never eats into the margin. The
operating area is shrunk the same way. A leg's length is then the sum of the WGS84
geodesics between its turn points (what the vehicle flies, and what the mission
interpreter times), not the planar length.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.validation import explain_validity

from mavferry.core import geo
from mavferry.core.errors import MavferryError

#: Extra offset (m) beyond the margin every obstacle is grown by (and the area shrunk by).
SLACK_M = 0.5
#: Vertices of the polygon a circular zone becomes (circumscribed: it contains the circle).
CIRCLE_VERTICES = 32
#: Mitre limit of a grown polygon's corners (beyond it the corner is bevelled, still clear).
MITRE_LIMIT = 2.0
#: Erosion (m) of the obstacles a segment is tested against, so that a segment along an
#: obstacle's edge, or ending at its vertex, counts as clear (it touches, it does not enter).
_TOUCH_M = 0.01
#: Zones and zone vertices a scenario may have (the visibility graph grows with their square).
MAX_ZONES = 100
MAX_ZONE_POINTS = 200
#: Free obstacle vertices the shortest-path solve accepts: the graph has (places + vertices)²
#: candidate edges and one Dijkstra per place runs over it (1.6 s at 1,187 vertices and
#: 3 places, ~1 s at 394 and 51, on a loaded 2-core machine); a circle counts CIRCLE_VERTICES.
MAX_GRAPH_VERTICES = 1200


#: Obstacle vertices closer than this (m) to a place are not used as turn points.
_NEAR_PLACE_M = 3.0


class AirspaceError(MavferryError):
    """Zones or an area that cannot be flown (a pair of places with no clear path)."""


@dataclass(frozen=True)
class Zone:
    """One no-fly zone: a polygon (``points``, lat/lon) or a circle (``center``, ``radius_m``)."""

    name: str
    points: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] | None = None
    radius_m: float = 0.0

    @property
    def kind(self) -> str:
        """``polygon`` or ``circle``."""
        return "circle" if self.center is not None else "polygon"


@dataclass(frozen=True)
class Airspace:
    """The scenario's zones, margin, operating area and ceiling (module docstring)."""

    zones: tuple[Zone, ...] = ()
    margin_m: float = 0.0
    area: tuple[tuple[float, float], ...] = ()
    """The operating area as a polygon (lat, lon); empty: none, or ``area_radius_m``."""
    area_radius_m: float | None = None
    """The operating area as a circle of this radius around ``area_center``."""
    area_center: tuple[float, float] | None = None
    ceiling_m: float | None = None

    @property
    def has_area(self) -> bool:
        """True when an operating area is declared."""
        return bool(self.area) or self.area_radius_m is not None

    @property
    def empty(self) -> bool:
        """True when nothing bends a leg (no zone, no area)."""
        return not self.zones and not self.has_area


def zone_label(zones: Sequence[Zone], k: int) -> str:
    """``no_fly[2] ('airfield')``: how every message names a zone."""
    return f"no_fly[{k}] ({zones[k].name!r})"


def _ring(points: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """The points without a repeated closing point."""
    pts = list(points)
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]
    return pts


def _circumscribed(cx: float, cy: float, r: float, n: int = CIRCLE_VERTICES) -> Polygon:
    """Regular n-gon whose edges are tangent to the circle of radius ``r``: it contains it."""
    big = r / math.cos(math.pi / n)
    ang = 2 * math.pi * (np.arange(n) + 0.5) / n
    return Polygon(np.column_stack([cx + big * np.cos(ang), cy + big * np.sin(ang)]))


def _inscribed(cx: float, cy: float, r: float, n: int = CIRCLE_VERTICES) -> Polygon:
    """Regular n-gon with its vertices on the circle of radius ``r``: inside it."""
    ang = 2 * math.pi * np.arange(n) / n
    return Polygon(np.column_stack([cx + r * np.cos(ang), cy + r * np.sin(ang)]))


class LegGeometry:
    """Shortest clear paths between the scenario's places (module docstring).

    ``places`` are (lat, lon) pairs: the nodes in scenario order, then home. Raises
    :class:`AirspaceError` (one line) when a place is not clear of a zone, or two places
    have no clear path between them.
    """

    def __init__(
        self,
        airspace: Airspace,
        places: Sequence[tuple[float, float]],
        names: Sequence[str],
    ) -> None:
        self.airspace = airspace
        self.places: list[tuple[float, float]] = [(p[0], p[1]) for p in places]
        self.names = list(names)
        zone_pts = [p for z in airspace.zones for p in (z.points or [z.center]) if p is not None]
        pts = [*self.places, *zone_pts, *airspace.area]
        self.frame = geo.LocalFrame.around([p[0] for p in pts], [p[1] for p in pts])
        self.zones_xy = [self._zone_polygon(z) for z in airspace.zones]
        margin = airspace.margin_m + SLACK_M
        self.obstacles = [
            self._grow(z, poly, margin)
            for z, poly in zip(airspace.zones, self.zones_xy, strict=True)
        ]
        self.area_xy = self._area_polygon()
        self.inner = self._shrink_area(margin) if self.area_xy is not None else None
        self._test = [o.buffer(-_TOUCH_M, join_style="mitre") for o in self.obstacles]
        self._tree = shapely.STRtree(self._test) if self._test else None
        self._inner_test = self.inner.buffer(_TOUCH_M, join_style="mitre") if self.inner else None
        if self._inner_test is not None:
            shapely.prepare(self._inner_test)
        self._solve()

    # ---- shapes in the frame ----------------------------------------------------------------
    def to_xy(self, lat: float, lon: float) -> tuple[float, float]:
        """(east_m, north_m) of a point in this geometry's frame."""
        x, y = self.frame.to_xy(lat, lon)
        return float(x[0]), float(y[0])

    def _zone_polygon(self, z: Zone) -> Polygon:
        if z.center is not None:
            cx, cy = self.to_xy(*z.center)
            return Point(cx, cy).buffer(z.radius_m, quad_segs=16)
        ring = _ring(z.points)
        x, y = self.frame.to_xy([p[0] for p in ring], [p[1] for p in ring])
        return Polygon(np.column_stack([x, y]))

    def _grow(self, z: Zone, poly: Polygon, margin: float) -> Polygon:
        if z.center is not None:
            cx, cy = self.to_xy(*z.center)
            return _circumscribed(cx, cy, z.radius_m + margin)
        grown = poly.buffer(margin, join_style="mitre", mitre_limit=MITRE_LIMIT)
        return Polygon(grown.exterior)  # holes of a grown polygon are inside it anyway

    def _area_polygon(self) -> Polygon | None:
        a = self.airspace
        if a.area:
            ring = _ring(a.area)
            x, y = self.frame.to_xy([p[0] for p in ring], [p[1] for p in ring])
            return Polygon(np.column_stack([x, y]))
        if a.area_radius_m is not None and a.area_center is not None:
            cx, cy = self.to_xy(*a.area_center)
            return Point(cx, cy).buffer(a.area_radius_m, quad_segs=16)
        return None

    def _shrink_area(self, margin: float) -> Polygon:
        a = self.airspace
        if a.area_radius_m is not None and a.area_center is not None and not a.area:
            cx, cy = self.to_xy(*a.area_center)
            return _inscribed(cx, cy, max(a.area_radius_m - margin, 0.0))
        assert self.area_xy is not None
        inner = self.area_xy.buffer(-margin, join_style="mitre", mitre_limit=MITRE_LIMIT)
        if isinstance(inner, Polygon):
            return inner
        parts = list(getattr(inner, "geoms", []))
        return max(parts, key=lambda g: g.area) if parts else Polygon()

    # ---- the visibility graph ---------------------------------------------------------------
    def clear(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(M,) bool: segment a[k]→b[k] (frame coordinates, (M, 2)) enters no obstacle and
        stays inside the operating area."""
        m = len(a)
        ok = np.ones(m, dtype=bool)
        if m == 0:
            return ok
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        if self._tree is not None:
            hit = self._tree.query(lines, predicate="intersects")
            ok[hit[0]] = False
        if self._inner_test is not None:
            ok &= shapely.covered_by(lines, self._inner_test)
        return ok

    def _vertices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Obstacle and shrunk-area vertices that lie in free space, with the previous and
        the next vertex of their ring (for the tangency test of :meth:`_solve`)."""
        rings = [np.asarray(o.exterior.coords)[:-1] for o in self.obstacles]
        if self.inner is not None and not self.inner.is_empty:
            rings.append(np.asarray(self.inner.exterior.coords)[:-1])
        if not rings:
            return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2))
        v = np.vstack(rings)
        prev = np.vstack([np.roll(r, 1, axis=0) for r in rings])
        nxt = np.vstack([np.roll(r, -1, axis=0) for r in rings])
        pts = shapely.points(v)
        free = np.ones(len(v), dtype=bool)
        if self._tree is not None:
            hit = self._tree.query(pts, predicate="intersects")
            free[hit[0]] = False
        if self._inner_test is not None:
            free &= shapely.covered_by(pts, self._inner_test)
        return v[free], prev[free], nxt[free]

    def _solve(self) -> None:
        n = len(self.places)
        lat = [p[0] for p in self.places]
        lon = [p[1] for p in self.places]
        x, y = self.frame.to_xy(lat, lon)
        terminals = np.column_stack([x, y])
        self._check_places(terminals)
        straight_ok = self._all_straight(terminals)
        none = np.zeros((0, 2))
        verts, prev, nxt = self._vertices() if not straight_ok else (none, none, none)
        if len(verts):  # a turn point within a few metres of a place would read as its visit
            near = np.hypot(*(verts[:, None, :] - terminals[None, :, :]).transpose(2, 0, 1))
            keep = near.min(axis=1) > _NEAR_PLACE_M
            verts, prev, nxt = verts[keep], prev[keep], nxt[keep]
        if len(verts) > MAX_GRAPH_VERTICES:
            raise AirspaceError(
                f"the no-fly zones and the area have {len(verts):,} corners the legs may turn "
                f"at (a circle counts {CIRCLE_VERTICES}); mavferry plans around at most "
                f"{MAX_GRAPH_VERTICES:,} (simplify or merge the polygons)"
            )
        pts = np.vstack([terminals, verts])
        # a place has no ring: NaN neighbours pass the tangency test
        prev = np.vstack([np.full((n, 2), np.nan), prev])
        nxt = np.vstack([np.full((n, 2), np.nan), nxt])
        g = len(pts)
        self.points_xy = pts
        vlat, vlon = self.frame.to_lat_lon(pts[:, 0], pts[:, 1])
        self.points_latlon = [(float(a), float(b)) for a, b in zip(vlat, vlon, strict=True)]
        self.points_latlon[:n] = list(self.places)  # exact for the places
        i, j = np.triu_indices(g, k=1)
        # a shortest path only bends at a vertex it is tangent to (Lee & Preparata 1984): an
        # edge that leaves a vertex between its two ring neighbours cuts into the obstacle
        tangent = _tangent(pts, prev, nxt, i, j) & _tangent(pts, prev, nxt, j, i)
        i, j = i[tangent], j[tangent]
        ok = self.clear(pts[i], pts[j]) if len(i) else np.zeros(0, dtype=bool)
        weight = np.full((g, g), np.inf)
        w = np.hypot(*(pts[i] - pts[j]).T)
        weight[i[ok], j[ok]] = w[ok]
        weight[j[ok], i[ok]] = w[ok]
        self._weight = weight
        self._n = n
        # one Dijkstra per place (dense, vectorised): n·g² work, not Floyd–Warshall's g³
        solved = [_dijkstra(weight, a, n) for a in range(n)]
        self._dist = np.array([d for d, _ in solved])
        self._prev = np.array([p for _, p in solved])
        for a in range(n):
            for b in range(a + 1, n):
                if not np.isfinite(self._dist[a, b]):
                    raise AirspaceError(
                        f"no path from {self.names[a]} to {self.names[b]} keeps "
                        f"{self.airspace.margin_m:g} m from every no-fly zone"
                        + (" inside the operating area" if self.airspace.has_area else "")
                    )

    def _all_straight(self, terminals: np.ndarray) -> bool:
        i, j = np.triu_indices(len(terminals), k=1)
        return bool(self.clear(terminals[i], terminals[j]).all())

    def _check_places(self, terminals: np.ndarray) -> None:
        a = self.airspace
        for k, (px, py) in enumerate(terminals):
            p = Point(px, py)
            for z, (zone, obstacle) in enumerate(zip(self.zones_xy, self.obstacles, strict=True)):
                if obstacle.contains(p):
                    d = zone.distance(p)
                    where = "inside" if d == 0 else f"{d:.1f} m from"
                    raise AirspaceError(
                        f"{self.names[k]} is {where} {zone_label(a.zones, z)}: places must keep "
                        f"margin_m = {a.margin_m:g} m from every zone"
                    )
            if self.inner is not None and not self.inner.covers(p):
                assert self.area_xy is not None
                where = "outside" if not self.area_xy.covers(p) else "within the margin of"
                raise AirspaceError(
                    f"{self.names[k]} is {where} the operating area (airspace.area"
                    f"{'_radius_m' if not a.area else ''}, margin_m = {a.margin_m:g} m)"
                )

    # ---- answers ----------------------------------------------------------------------------
    def path(self, a: int, b: int) -> list[int]:
        """Point indices of the shortest clear path from place ``a`` to place ``b``."""
        out = [b]
        while out[-1] != a:
            out.append(int(self._prev[a, out[-1]]))
        return out[::-1]

    def turns(self, a: int, b: int) -> tuple[tuple[float, float], ...]:
        """The turn points (lat, lon) of the leg from place ``a`` to place ``b`` (none: straight)."""
        return tuple(self.points_latlon[k] for k in self.path(a, b)[1:-1])

    @cached_property
    def length_m(self) -> np.ndarray:
        """(P, P) length of every leg between places: geodesics between its turn points."""
        n = self._n
        out = np.zeros((n, n))
        for a in range(n):
            for b in range(a + 1, n):
                pts = [self.places[a], *self.turns(a, b), self.places[b]]
                d = sum(geo.distance_m(*p, *q) for p, q in itertools.pairwise(pts))
                out[a, b] = out[b, a] = d
        out.setflags(write=False)
        return out

    def crossings(self, a: tuple[float, float], b: tuple[float, float]) -> list[tuple[int, float]]:
        """(zone index, least distance m) of every zone the straight segment a→b (lat, lon)
        comes within the margin of (1 cm of tolerance for the degE7 rounding of the wire)."""
        line = LineString([self.to_xy(*a), self.to_xy(*b)])
        margin = self.airspace.margin_m
        out = []
        for k, zone in enumerate(self.zones_xy):
            d = float(zone.distance(line))
            if d < margin - 0.01 or (margin == 0 and zone.intersects(line)):
                out.append((k, d))
        return out

    def outlines(self) -> list[tuple[str, list[tuple[float, float]]]]:
        """(label, ring of (lat, lon)) of every zone, then ``("area", ...)`` of the operating
        area: the shapes as declared (circles as 64-gons), for pictures."""
        rings = [(z.name, g) for z, g in zip(self.airspace.zones, self.zones_xy, strict=True)]
        if self.area_xy is not None:
            rings.append(("area", self.area_xy))
        out = []
        for name, g in rings:
            xy = np.asarray(g.exterior.coords)
            lat, lon = self.frame.to_lat_lon(xy[:, 0], xy[:, 1])
            out.append((name, [(float(a), float(b)) for a, b in zip(lat, lon, strict=True)]))
        return out

    def breach(self, lat: float, lon: float) -> str | None:
        """Where the point (lat, lon) breaches the airspace (inside a zone: its label; outside
        the operating area), or None."""
        p = Point(*self.to_xy(lat, lon))
        for k, zone in enumerate(self.zones_xy):
            if zone.contains(p):
                return f"inside {zone_label(self.airspace.zones, k)}"
        if self.area_xy is not None and not self.area_xy.covers(p):
            return "outside the operating area"
        return None

    def leaves_area(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """True when the straight segment a→b (lat, lon) leaves the operating area."""
        if self.area_xy is None:
            return False
        line = LineString([self.to_xy(*a), self.to_xy(*b)])
        return not self.area_xy.buffer(_TOUCH_M).covers(line)

    def route_around(
        self, a: tuple[float, float], b: tuple[float, float]
    ) -> tuple[tuple[float, float], ...]:
        """Turn points of the shortest clear path between two arbitrary free points (lat, lon)."""
        g = len(self.points_xy)
        pa, pb = np.array(self.to_xy(*a)), np.array(self.to_xy(*b))
        if self.clear(pa[None, :], pb[None, :])[0]:
            return ()
        # the graph with a (index g) and b (g + 1) added, places left out (never turn points)
        w = np.full((g + 2, g + 2), np.inf)
        w[:g, :g] = self._weight
        for k, p in ((g, pa), (g + 1, pb)):
            ok = self.clear(np.repeat(p[None, :], g, 0), self.points_xy)
            ok[: self._n] = False
            w[k, :g] = w[:g, k] = np.where(ok, np.hypot(*(self.points_xy - p).T), np.inf)
        w[: self._n, :] = w[:, : self._n] = np.inf
        dist, prev = _dijkstra(w, g, 0)
        if not np.isfinite(dist[g + 1]):
            raise AirspaceError("no clear path between the two points")
        seq = [int(prev[g + 1])]
        while seq[-1] != g:
            seq.append(int(prev[seq[-1]]))
        return tuple(self.points_latlon[k] for k in reversed(seq[:-1]))


def _dijkstra(weight: np.ndarray, src: int, places: int) -> tuple[np.ndarray, np.ndarray]:
    """Shortest distances and predecessors from ``src`` on a dense weight matrix (inf: no
    edge); the first ``places`` points are reached but never passed through."""
    g = len(weight)
    dist = np.full(g, np.inf)
    prev = np.full(g, -1)
    done = np.zeros(g, dtype=bool)
    dist[src] = 0.0
    for _ in range(g):
        u = int(np.argmin(np.where(done, np.inf, dist)))
        if done[u] or not np.isfinite(dist[u]):
            break
        done[u] = True
        if u < places and u != src:
            continue  # a place is an end, never a turn point
        via = dist[u] + weight[u]
        better = (via < dist - 1e-9) & ~done
        dist[better] = via[better]
        prev[better] = u
    return dist, prev


def _tangent(
    pts: np.ndarray, prev: np.ndarray, nxt: np.ndarray, at: np.ndarray, to: np.ndarray
) -> np.ndarray:
    """(M,) bool: the line from ``pts[at]`` towards ``pts[to]`` has both ring neighbours of
    ``pts[at]`` on one side (or touches one): it may be part of a shortest path there."""
    d = pts[to] - pts[at]
    a, b = prev[at] - pts[at], nxt[at] - pts[at]
    with np.errstate(invalid="ignore", divide="ignore"):
        # sines of the angles from the line to each neighbour (a little slack for collinear)
        s1 = (d[:, 0] * a[:, 1] - d[:, 1] * a[:, 0]) / (np.hypot(*d.T) * np.hypot(*a.T))
        s2 = (d[:, 0] * b[:, 1] - d[:, 1] * b[:, 0]) / (np.hypot(*d.T) * np.hypot(*b.T))
        same = s1 * s2 >= -1e-9
    return np.where(np.isnan(s1) | np.isnan(s2), True, same)


@lru_cache(maxsize=32)
def leg_geometry(
    airspace: Airspace, places: tuple[tuple[float, float], ...], names: tuple[str, ...]
) -> LegGeometry:
    """A cached :class:`LegGeometry`: copies of a scenario (``dataclasses.replace`` with
    another vehicle, say) share one visibility graph instead of building it again."""
    return LegGeometry(airspace, places, names)


def polygon_problem(points: Sequence[tuple[float, float]]) -> str | None:
    """Why ``points`` (lat, lon) are not a simple polygon, or None (checked in a local frame)."""
    ring = _ring(points)
    if len(ring) < 3:
        return f"has {len(ring)} distinct points; a polygon needs at least 3"
    frame = geo.LocalFrame.around([p[0] for p in ring], [p[1] for p in ring])
    x, y = frame.to_xy([p[0] for p in ring], [p[1] for p in ring])
    poly = Polygon(np.column_stack([x, y]))
    if not poly.is_valid:
        why = explain_validity(poly).split("[")[0].strip().lower()
        return f"is not a simple polygon ({why}): its edges cross"
    if poly.area < 1.0:
        return "encloses no area (its points are on a line)"
    return None


__all__ = [
    "CIRCLE_VERTICES",
    "MAX_GRAPH_VERTICES",
    "MAX_ZONES",
    "MAX_ZONE_POINTS",
    "SLACK_M",
    "Airspace",
    "AirspaceError",
    "LegGeometry",
    "Zone",
    "leg_geometry",
    "polygon_problem",
    "zone_label",
]
