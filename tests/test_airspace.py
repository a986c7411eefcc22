"""Airspace (issue 24): zones in the scenario, legs around them, checked independently.

The geometry is held against closed forms (the tangent-arc-tangent path around a circle)
and against shapely run here on the turn points, in a frame of the test's own (centred on
the zone, not on the scenario), never through the planner's own clearance test.
"""

from __future__ import annotations

import math
import tomllib
from functools import lru_cache

import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon

from mavferry.core import geo
from mavferry.core.airspace import SLACK_M
from mavferry.core.scenario import ScenarioError, load_scenario, scenario_from_dict

FRAME = geo.LocalFrame(41.3, -7.75)


def ll(x: float, y: float) -> list[float]:
    lat, lon = FRAME.to_lat_lon(x, y)
    return [float(lat[0]), float(lon[0])]


def base(nodes: list[tuple[float, float]], **extra: object) -> dict:
    """A scenario dict with nodes at frame positions (m), home at the first."""
    doc: dict = {
        "name": "z",
        "uav": {"speed_m_s": 10.0, "altitude_m": 40.0},
        "nodes": [
            {"id": chr(65 + k), "lat": ll(*p)[0], "lon": ll(*p)[1]} for k, p in enumerate(nodes)
        ],
        "traffic": {"default_rate": 0.05},
    }
    doc.update(extra)
    return doc


def tangent_arc_length(d_half: float, r: float) -> float:
    """Shortest path between (-d, 0) and (d, 0) around a disc of radius r at the origin:
    two tangents and the arc between their points of contact."""
    tangent = math.sqrt(d_half**2 - r**2)
    # each tangent point is at angle acos(r/d) from the x axis; the arc spans pi - 2*that
    arc = r * (math.pi - 2 * math.acos(r / d_half))
    return 2 * tangent + arc


def test_circle_detour_matches_the_closed_form():
    r, margin, d = 200.0, 25.0, 1000.0
    sc = scenario_from_dict(
        base(
            [(-d, 0.0), (d, 0.0), (0.0, 2000.0)],
            no_fly=[{"name": "disc", "center": ll(0.0, 0.0), "radius_m": r}],
            airspace={"margin_m": margin},
        )
    )
    exact = tangent_arc_length(d, r + margin)
    got = float(sc.distance_m[0, 1])
    # the planner flies a circumscribed 32-gon grown by SLACK_M more: a little longer, never shorter
    assert exact <= got <= tangent_arc_length(d, (r + margin + SLACK_M) / math.cos(math.pi / 32))
    assert got - exact < 0.01 * exact
    # the leg to C is straight and keeps its geodesic length
    a, c = sc.nodes[0], sc.nodes[2]
    assert sc.distance_m[0, 2] == pytest.approx(
        geo.distance_m(a.lat_deg, a.lon_deg, c.lat_deg, c.lon_deg)
    )
    assert sc.leg_turns(0, 2) == ()
    # symmetric, and the reverse leg has the same turns reversed
    assert sc.distance_m[1, 0] == sc.distance_m[0, 1]
    assert sc.leg_turns(1, 0) == tuple(reversed(sc.leg_turns(0, 1)))


@lru_cache
def _zone_shape(key: str) -> tuple[geo.LocalFrame, Polygon]:
    zone = eval(key)  # the test's own repr of a dict of numbers
    if "center" in zone:
        frame = geo.LocalFrame(*zone["center"])
        return frame, Point(0.0, 0.0).buffer(zone["radius_m"], quad_segs=256)
    lats, lons = [p[0] for p in zone["points"]], [p[1] for p in zone["points"]]
    frame = geo.LocalFrame(lats[0] + 0.001, lons[0] - 0.001)  # not the planner's centre
    x, y = frame.to_xy(lats, lons)
    return frame, Polygon(np.column_stack([x, y]))


def clearance_m(points: list[tuple[float, float]], zone: dict) -> float:
    """Least distance from the polyline through ``points`` (lat, lon) to ``zone``, in a frame
    centred on the zone (pyproj aeqd via geo, shapely for the distance)."""
    if "center" in zone:
        frame = geo.LocalFrame(*zone["center"])
        shape = Point(0.0, 0.0).buffer(zone["radius_m"], quad_segs=256)
    else:
        frame = geo.LocalFrame.around(
            [p[0] for p in zone["points"]], [p[1] for p in zone["points"]]
        )
        x, y = frame.to_xy([p[0] for p in zone["points"]], [p[1] for p in zone["points"]])
        shape = Polygon(np.column_stack([x, y]))
    x, y = frame.to_xy([p[0] for p in points], [p[1] for p in points])
    return float(shape.distance(LineString(np.column_stack([x, y]))))


@pytest.mark.parametrize("seed", range(6))
def test_every_leg_keeps_the_margin_on_random_layouts(seed):
    """Random nodes and zones (circles and convex/concave polygons): each leg's polyline
    keeps the margin from every zone, and no leg is shorter than its straight line."""
    rng = np.random.default_rng(seed)
    margin = float(rng.uniform(10, 60))
    zones: list[dict] = []
    while len(zones) < 4:
        cx, cy = rng.uniform(-800, 800, size=2)
        if rng.random() < 0.5:
            zones.append(
                {
                    "name": f"c{len(zones)}",
                    "center": ll(cx, cy),
                    "radius_m": float(rng.uniform(50, 200)),
                }
            )
        else:
            k = int(rng.integers(3, 8))
            ang = 2 * np.pi * (np.arange(k) + rng.uniform(0, 0.8, size=k)) / k  # star-shaped
            rad = rng.uniform(60, 220, size=k)
            pts = [
                ll(cx + r * math.cos(a), cy + r * math.sin(a))
                for a, r in zip(ang, rad, strict=True)
            ]
            zones.append({"name": f"p{len(zones)}", "points": pts})
    shapes = []
    for z in zones:
        shapes.append(
            Point(*FRAME.to_xy(*z["center"])).buffer(z["radius_m"])
            if "center" in z
            else Polygon([tuple(np.ravel(FRAME.to_xy(*p))) for p in z["points"]])
        )
    nodes: list[tuple[float, float]] = []
    while len(nodes) < 8:
        p = tuple(rng.uniform(-1200, 1200, size=2))
        if all(s.distance(Point(p)) > margin + 10 for s in shapes):
            nodes.append(p)
    sc = scenario_from_dict(base(nodes, no_fly=zones, airspace={"margin_m": margin}))
    bent = 0
    for i in range(sc.n):
        for j in range(sc.n):
            if i == j:
                continue
            pts = [
                (sc.nodes[i].lat_deg, sc.nodes[i].lon_deg),
                *sc.leg_turns(i, j),
                (sc.nodes[j].lat_deg, sc.nodes[j].lon_deg),
            ]
            bent += len(pts) > 2
            for z in zones:
                assert clearance_m(pts, z) >= margin - 0.05, (i, j, z["name"])
            straight = geo.distance_m(*pts[0], *pts[-1])
            assert sc.distance_m[i, j] >= straight - 1e-6
    assert bent > 0  # the layouts do bend legs


def test_bundled_airspace1_straight_legs_cross_two_zones(missions_dir):
    sc = load_scenario(missions_dir / "airspace1.toml")
    doc = tomllib.loads((missions_dir / "airspace1.toml").read_text())
    crossed = set()
    for i in range(sc.n):
        j = (i + 1) % sc.n
        a, b = sc.nodes[i], sc.nodes[j]
        straight = [(a.lat_deg, a.lon_deg), (b.lat_deg, b.lon_deg)]
        for z in doc["no_fly"]:
            if clearance_m(straight, z) < doc["airspace"]["margin_m"]:
                crossed.add(z["name"])
    assert crossed == {"hospital", "airfield"}


NECK_AREA = [(-200, -200), (700, -200), (700, -40), (850, -40), (850, -150), (1150, -150),
             (1150, 150), (850, 150), (850, 40), (700, 40), (700, 1100), (-200, 1100)]  # fmt: skip
BOWTIE = [(400, -100), (600, 100), (600, -100), (400, 100)]
BAD = [
    ({"no_fly": [{"name": "pad", "center": (0, 0), "radius_m": 100.0}]},
     "nodes[0] ('A') is inside no_fly[0] ('pad')"),
    ({"no_fly": [{"name": "pad", "center": (60, 0), "radius_m": 50.0}], "airspace": {"margin_m": 20.0}},
     "nodes[0] ('A') is 10.0 m from no_fly[0] ('pad')"),
    ({"no_fly": [{"name": "bow", "points": BOWTIE}]}, "no_fly[0] ('bow').points is not a simple polygon"),
    ({"no_fly": [{"name": "x", "points": [(400, 0), (500, 0)]}]}, "no_fly[0] ('x').points has 2 distinct points"),
    ({"no_fly": [{"name": "x", "center": (400, 400)}]}, "no_fly[0] ('x').radius_m is missing"),
    ({"no_fly": [{"name": "x", "center": (400, 400), "points": [(1, 2)]}]}, "needs either points"),
    ({"airspace": {"area_radius_m": 500.0}}, "nodes[1] ('B') is outside the operating area"),
    ({"airspace": {"area": [(-100, -100), (1100, -100), (1100, 1100), (-100, 1100)]},
      "home": (-500, -500)}, "home is outside the operating area"),
    ({"airspace": {"area_radius_m": 5000.0, "ceiling_m": 30.0}},
     "uav.altitude_m = 40 m is above airspace.ceiling_m = 30 m"),
    ({"airspace": {"margin": 3}}, "airspace.margin is not a known key"),
    ({"no_fly": [{"name": "plug", "center": (775, 0), "radius_m": 50.0}], "airspace": {"area": NECK_AREA}},
     "no path from nodes[0] ('A') to nodes[1] ('B')"),
]  # fmt: skip


@pytest.mark.parametrize(("extra", "line"), BAD)
def test_bad_airspace_is_one_line_naming_the_zone(extra, line, tmp_path):
    """Positions in the cases are frame metres, turned into [lat, lon] here."""
    doc = base([(0.0, 0.0), (1000.0, 0.0), (0.0, 1000.0)])
    for z in extra.get("no_fly", []):
        z = dict(z)
        if "center" in z:
            z["center"] = ll(*z["center"])
        if "points" in z:
            z["points"] = [ll(*p) for p in z["points"]]
        doc.setdefault("no_fly", []).append(z)
    if "airspace" in extra:
        doc["airspace"] = dict(extra["airspace"])
        if "area" in doc["airspace"]:
            doc["airspace"]["area"] = [ll(*p) for p in doc["airspace"]["area"]]
    if "home" in extra:
        lat, lon = ll(*extra["home"])
        doc["home"] = {"lat": lat, "lon": lon}
    path = tmp_path / "z.toml"
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(doc, source=str(path))
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{path}: ")
    assert line in msg, msg


def test_too_many_corners_is_one_line():
    """40 circles (32 corners each) beside a blocked leg: more than the solver takes."""
    zones = [{"name": "wall", "center": ll(500.0, 0.0), "radius_m": 100.0}]
    zones += [
        {"name": f"c{k}", "center": ll(-3000.0 + 150.0 * k, 3000.0), "radius_m": 50.0}
        for k in range(40)
    ]
    with pytest.raises(ScenarioError, match=r"have 1,312 corners .* at most 1,200"):
        scenario_from_dict(base([(0.0, 0.0), (1000.0, 0.0)], no_fly=zones))
