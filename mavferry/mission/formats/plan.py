"""QGroundControl ``.plan`` files (JSON), as QGC's ``MissionController`` writes them.

Top level: ``fileType`` "Plan", ``version`` 1, ``groundStation``, empty
``geoFence`` (the scenario's fence, :mod:`mavferry.mission.fence`; empty without zones)
and ``rallyPoints``, and ``mission`` with ``version`` 2,
``firmwareType`` 3 (MAV_AUTOPILOT_ARDUPILOTMEGA), ``vehicleType`` 2
(MAV_TYPE_QUADROTOR), ``cruiseSpeed``, ``hoverSpeed``, ``globalPlanAltitudeMode``
1 (relative), ``plannedHomePosition`` ``[lat, lon, alt]`` (home is not an item)
and ``items``: one ``SimpleItem`` per mission item after home, with ``command``,
``frame``, ``params`` (7 numbers: param1-4, lat, lon, alt; NaN as null),
``autoContinue``, ``doJumpId`` and, for items with a position, ``Altitude``,
``AltitudeMode`` and ``AMSLAltAboveTerrain``.

DO_JUMP targets: in a ``.plan`` a DO_JUMP's ``param1`` is the target's
``doJumpId``, in ``.waypoints`` and on the wire it is a seq number. QGC writes
``doJumpId`` = the item's seq at save time (1 for the first item after home),
and so does this writer; the reader maps ids back to seqs by looking the id up,
so files whose ids are not their seqs (edited in QGC) load right too. Two items with
one ``doJumpId`` are refused, as is a DO_JUMP to an id no item has (either would upload
a mission that jumps somewhere the file does not say).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, NoReturn

from mavferry.core.io import dumps_json
from mavferry.mission.formats.common import (
    MissionFileError,
    check_mission,
    json_integer,
    json_number,
    load_json,
)
from mavferry.mission.items import Mission, MissionItem, mavlink

#: The ``.plan`` file version and its ``mission`` version that QGC writes and reads.
PLAN_VERSION = 1
MISSION_VERSION = 2

FIRMWARE_ARDUPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA  # 3
VEHICLE_QUADROTOR = mavlink.MAV_TYPE_QUADROTOR  # 2

#: QGC's AltMode for each frame (QGroundControlQmlGlobal::AltMode).
_ALT_MODE = {
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: 1,
    mavlink.MAV_FRAME_GLOBAL: 2,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT: 4,
}


def _num(x: float) -> float | None:
    return None if math.isnan(x) else x


def dumps(
    mission: Mission,
    *,
    cruise_speed_m_s: float | None = None,
    geofence: dict[str, Any] | None = None,
) -> str:
    """The ``.plan`` JSON of a mission (speeds default to the first DO_CHANGE_SPEED);
    ``geofence``: the ``geoFence`` object (:func:`mavferry.mission.fence.plan_geofence`),
    default an empty one."""
    if cruise_speed_m_s is None:
        cruise_speed_m_s = next(
            (
                it.param2
                for it in mission.items
                if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0
            ),
            15.0,
        )
    items: list[dict[str, Any]] = []
    for seq, it in enumerate(mission.items[1:], start=1):
        p1 = it.param1
        if it.command == mavlink.MAV_CMD_DO_JUMP:
            p1 = float(int(p1))  # target seq == target doJumpId (ids are the seqs)
        obj: dict[str, Any] = {
            "autoContinue": it.autocontinue,
            "command": it.command,
            "doJumpId": seq,
            "frame": it.frame,
            "params": [
                _num(p1),
                _num(it.param2),
                _num(it.param3),
                _num(it.param4),
                it.lat_deg,
                it.lon_deg,
                it.alt_m,
            ],
            "type": "SimpleItem",
        }
        if it.has_position:
            obj["AMSLAltAboveTerrain"] = None
            obj["Altitude"] = it.alt_m
            obj["AltitudeMode"] = _ALT_MODE.get(it.frame, 1)
        items.append(dict(sorted(obj.items())))
    home = mission.home
    plan = {
        "fileType": "Plan",
        "geoFence": geofence or {"circles": [], "polygons": [], "version": 2},
        "groundStation": "mavferry",
        "mission": {
            "cruiseSpeed": cruise_speed_m_s,
            "firmwareType": FIRMWARE_ARDUPILOT,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": cruise_speed_m_s,
            "items": items,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m],
            "vehicleType": VEHICLE_QUADROTOR,
            "version": MISSION_VERSION,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": PLAN_VERSION,
    }
    return dumps_json(plan, indent=4) + "\n"


def loads(text: str, path: str = "<text>") -> Mission:
    """Parse ``.plan`` JSON; MissionFileError names ``path`` and the JSON field."""
    data = load_json(text, path)
    r = _Reader(path)
    if not isinstance(data, dict) or data.get("fileType") != "Plan":
        got = data.get("fileType") if isinstance(data, dict) else type(data).__name__
        raise MissionFileError(f"{path}: fileType = {str(got)[:40]!r}, expected 'Plan'")
    r.version(data.get("version"), "version", PLAN_VERSION)
    mission = r.obj(data, "mission", "mission")
    r.version(mission.get("version"), "mission.version", MISSION_VERSION)
    home = mission.get("plannedHomePosition")
    if not isinstance(home, list) or len(home) != 3:
        r.fail("mission.plannedHomePosition", "must be [lat, lon, alt]")
    home_vals = [r.number(v, f"mission.plannedHomePosition[{k}]") for k, v in enumerate(home)]
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        r.fail("mission.items", "is missing or not a list")
    items = [
        MissionItem(
            mavlink.MAV_CMD_NAV_WAYPOINT,
            frame=mavlink.MAV_FRAME_GLOBAL,
            lat_deg=home_vals[0],
            lon_deg=home_vals[1],
            alt_m=home_vals[2],
        )
    ]
    wheres = [f"{path}: mission.plannedHomePosition"]
    ids: dict[int, int] = {}
    for k, raw in enumerate(raw_items):
        where = f"mission.items[{k}]"
        if not isinstance(raw, dict):
            r.fail(where, "is not an object")
        kind = raw.get("type")
        if kind != "SimpleItem":
            r.fail(f"{where}.type", f"= {kind!r}: only SimpleItem is supported (no ComplexItem)")
        params = raw.get("params")
        if not isinstance(params, list) or len(params) != 7:
            r.fail(f"{where}.params", "must be a list of 7 numbers")
        p = [r.number(v, f"{where}.params[{j}]", null_ok=j < 4) for j, v in enumerate(params)]
        auto = raw.get("autoContinue", True)
        if not isinstance(auto, bool):
            r.fail(f"{where}.autoContinue", f"= {auto!r} is not true/false")
        items.append(
            MissionItem(
                command=r.integer(raw.get("command"), f"{where}.command"),
                frame=r.integer(raw.get("frame"), f"{where}.frame"),
                param1=p[0],
                param2=p[1],
                param3=p[2],
                param4=p[3],
                lat_deg=p[4],
                lon_deg=p[5],
                alt_m=p[6],
                autocontinue=auto,
            )
        )
        wheres.append(f"{path}: {where}")
        if "doJumpId" in raw:
            item_id = r.integer(raw["doJumpId"], f"{where}.doJumpId")
            if item_id in ids:  # a DO_JUMP to it would have two targets
                r.fail(
                    f"{where}.doJumpId",
                    f"= {item_id} duplicates mission.items[{ids[item_id] - 1}].doJumpId (each id names "
                    "one item: a DO_JUMP to it would go to either)",
                )
            ids[item_id] = k + 1
    # DO_JUMP param1: doJumpId → seq.
    for seq, it in enumerate(items):
        if it.command == mavlink.MAV_CMD_DO_JUMP and seq > 0:
            jid = it.param1
            if not (math.isfinite(jid) and jid == int(jid) and int(jid) in ids):
                r.fail(
                    f"mission.items[{seq - 1}].params[0]",
                    f"= {jid:g}: DO_JUMP to a doJumpId that no item has",
                )
            items[seq] = replace(it, param1=float(ids[int(jid)]))
    return check_mission(items, wheres, path)


class _Reader:
    """Small helpers raising MissionFileError with ``path: field ...``."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, where: str, msg: str) -> NoReturn:
        raise MissionFileError(f"{self.path}: {where} {msg}")

    def obj(self, data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
        val = data.get(key)
        if not isinstance(val, dict):
            self.fail(where, "is missing or not an object")
        assert isinstance(val, dict)
        return val

    def number(self, val: Any, where: str, *, null_ok: bool = False) -> float:
        return json_number(val, f"{self.path}: {where}", null_ok=null_ok)

    def integer(self, val: Any, where: str) -> int:
        return json_integer(val, f"{self.path}: {where}")

    def version(self, val: Any, where: str, expected: int) -> None:
        """QGC refuses a plan of another version; so do we (``99`` or ``"one"`` included)."""
        if isinstance(val, bool) or not isinstance(val, int) or val != expected:
            self.fail(where, f"= {repr(val)[:20]}: this reader knows version {expected} only")


__all__ = ["FIRMWARE_ARDUPILOT", "VEHICLE_QUADROTOR", "dumps", "loads"]
