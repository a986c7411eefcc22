"""The fence that goes with a mission (issue 24): a scenario's zones as MAVLink fence items.

ArduPilot (and PX4) store a fence through the mission protocol with ``mission_type``
``MAV_MISSION_TYPE_FENCE`` (seq from 0, no home item), one item per polygon vertex or
circle (MAVLink common.xml, MAV_CMD 5001-5004):

=========================================  ==========================  =================
zone                                       command                     params
=========================================  ==========================  =================
``[[no_fly]] points``                      FENCE_POLYGON_VERTEX_EXCLUSION  param1 = vertices
``[[no_fly]] center``/``radius_m``         FENCE_CIRCLE_EXCLUSION      param1 = radius (m)
``[airspace] area``                        FENCE_POLYGON_VERTEX_INCLUSION  param1 = vertices, param2 = group 0
``[airspace] area_radius_m`` (home)        FENCE_CIRCLE_INCLUSION      param1 = radius, param2 = group 0
=========================================  ==========================  =================

The fence is the zones themselves, not grown by the margin: the margin is the planner's
own buffer, the fence the line the vehicle must not cross. ``ceiling_m`` is not a fence
item: on ArduPilot it is the FENCE_ALT_MAX parameter. The same items are written as
QGroundControl's ``.plan`` ``geoFence`` section (version 2: ``polygons`` with
``inclusion``, ``circles`` with ``circle.center``/``circle.radius``) and as a QGC WPL 110
file of fence items, which MAVProxy's ``fence load`` reads (its
``MissionItemProtocol_Fence`` loader falls back to the WPL formats).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from mavferry.core.airspace import Airspace
from mavferry.core.scenario import Scenario
from mavferry.mission.items import (
    Mission,
    MissionItem,
    WireItem,
    lat_lon_to_int,
    mavlink,
    same_value,
)
from mavferry.mission.items import from_wire as mission_from_wire
from mavferry.mission.items import to_wire as mission_to_wire

FENCE = mavlink.MAV_MISSION_TYPE_FENCE
_POLY_IN = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
_POLY_EX = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
_CIRCLE_IN = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
_CIRCLE_EX = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
FENCE_COMMANDS = frozenset({_POLY_IN, _POLY_EX, _CIRCLE_IN, _CIRCLE_EX})


def _ring(points: tuple[tuple[float, float], ...]) -> list[tuple[float, float]]:
    pts = list(points)
    return pts[:-1] if len(pts) > 1 and pts[0] == pts[-1] else pts


def _vertices(cmd: int, points: tuple[tuple[float, float], ...]) -> list[MissionItem]:
    ring = _ring(points)
    return [
        MissionItem(
            cmd,
            frame=mavlink.MAV_FRAME_GLOBAL,
            param1=float(len(ring)),
            lat_deg=lat,
            lon_deg=lon,
            autocontinue=False,
        )
        for lat, lon in ring
    ]


def compile_fence(airspace: Airspace) -> tuple[MissionItem, ...]:
    """The fence items of ``airspace``: the operating area first (inclusion), then every
    zone in scenario order (exclusion); empty when it declares neither."""
    out: list[MissionItem] = []
    if airspace.area:
        out += _vertices(_POLY_IN, airspace.area)
    elif airspace.area_radius_m is not None and airspace.area_center is not None:
        lat, lon = airspace.area_center
        out.append(
            MissionItem(
                _CIRCLE_IN,
                frame=mavlink.MAV_FRAME_GLOBAL,
                param1=airspace.area_radius_m,
                lat_deg=lat,
                lon_deg=lon,
                autocontinue=False,
            )
        )
    for z in airspace.zones:
        if z.center is not None:
            out.append(
                MissionItem(
                    _CIRCLE_EX,
                    frame=mavlink.MAV_FRAME_GLOBAL,
                    param1=z.radius_m,
                    lat_deg=z.center[0],
                    lon_deg=z.center[1],
                    autocontinue=False,
                )
            )
        else:
            out += _vertices(_POLY_EX, z.points)
    return tuple(out)


def scenario_fence(scenario: Scenario) -> tuple[MissionItem, ...]:
    """:func:`compile_fence` of the scenario's airspace."""
    return compile_fence(scenario.airspace)


def to_wire(items: tuple[MissionItem, ...]) -> list[WireItem]:
    """Fence items as MISSION_ITEM_INT fields: seq from 0 (no home), ``mission_type`` FENCE,
    none ``current`` (the mission's wire conversion otherwise)."""
    if not items:
        return []
    return [replace(w, current=0, mission_type=FENCE) for w in mission_to_wire(Mission(items))]


def from_wire(items: list[WireItem]) -> tuple[MissionItem, ...]:
    """Fence items downloaded (seq order) back into :class:`MissionItem`."""
    return mission_from_wire(items).items if items else ()


def fence_diffs(sent: tuple[MissionItem, ...], got: tuple[MissionItem, ...]) -> list[str]:
    """How a downloaded fence differs from the one uploaded (empty: the same): the count,
    and per item the command, the vertex count or radius (float32), the position (degE7)."""
    if len(sent) != len(got):
        return [f"{len(got)} fence items on the vehicle, {len(sent)} uploaded"]
    out = []
    for seq, (a, b) in enumerate(zip(sent, got, strict=True)):
        if a.command != b.command:
            out.append(f"fence item {seq}: command {b.command}, uploaded {a.command}")
        elif not same_value(a.param1, b.param1, 1e-3):
            out.append(f"fence item {seq}: param1 {b.param1:g}, uploaded {a.param1:g}")
        elif lat_lon_to_int(a.lat_deg) != lat_lon_to_int(b.lat_deg) or lat_lon_to_int(
            a.lon_deg
        ) != lat_lon_to_int(b.lon_deg):
            out.append(
                f"fence item {seq}: at {b.lat_deg:.7f}, {b.lon_deg:.7f}, uploaded "
                f"{a.lat_deg:.7f}, {a.lon_deg:.7f}"
            )
    return out


def plan_geofence(items: tuple[MissionItem, ...]) -> dict[str, Any]:
    """QGroundControl's ``.plan`` ``geoFence`` object (version 2) for the fence items."""
    polygons: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []
    k = 0
    while k < len(items):
        it = items[k]
        if it.command in (_CIRCLE_IN, _CIRCLE_EX):
            circles.append(
                {
                    "circle": {"center": [it.lat_deg, it.lon_deg], "radius": it.param1},
                    "inclusion": it.command == _CIRCLE_IN,
                    "version": 1,
                }
            )
            k += 1
            continue
        n = int(it.param1)
        ring = items[k : k + n]
        polygons.append(
            {
                "inclusion": it.command == _POLY_IN,
                "polygon": [[v.lat_deg, v.lon_deg] for v in ring],
                "version": 1,
            }
        )
        k += n
    return {"circles": circles, "polygons": polygons, "version": 2}


def fence_from_plan(geofence: dict[str, Any]) -> tuple[MissionItem, ...]:
    """Fence items back from a ``.plan`` ``geoFence`` object (polygons first, as QGC uploads
    them, then circles)."""
    out: list[MissionItem] = []
    for poly in geofence.get("polygons", []):
        cmd = _POLY_IN if poly.get("inclusion") else _POLY_EX
        out += _vertices(cmd, tuple((float(p[0]), float(p[1])) for p in poly["polygon"]))
    for c in geofence.get("circles", []):
        cmd = _CIRCLE_IN if c.get("inclusion") else _CIRCLE_EX
        lat, lon = c["circle"]["center"]
        out.append(
            MissionItem(
                cmd,
                frame=mavlink.MAV_FRAME_GLOBAL,
                param1=float(c["circle"]["radius"]),
                lat_deg=float(lat),
                lon_deg=float(lon),
                autocontinue=False,
            )
        )
    return tuple(out)


def waypoints_text(items: tuple[MissionItem, ...]) -> str:
    """The fence as a QGC WPL 110 file of fence items (what MAVProxy's ``fence load`` and
    ``fence save`` read and write): seq, current, frame, command, param1-4, lat, lon, alt,
    autocontinue, tab-separated."""
    lines = ["QGC WPL 110"]
    for seq, it in enumerate(items):
        fields = [
            str(seq), "0", str(it.frame), str(it.command), f"{it.param1:.6f}", f"{it.param2:.6f}",
            f"{it.param3:.6f}", f"{it.param4:.6f}", f"{it.lat_deg:.8f}", f"{it.lon_deg:.8f}",
            "0.000000", "0",
        ]  # fmt: skip
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


__all__ = [
    "FENCE",
    "FENCE_COMMANDS",
    "compile_fence",
    "fence_diffs",
    "fence_from_plan",
    "from_wire",
    "plan_geofence",
    "scenario_fence",
    "to_wire",
    "waypoints_text",
]
