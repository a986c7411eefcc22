"""GeoJSON and KML for map viewers, both readable back into the mission they show.

GeoJSON (RFC 7946, coordinates ``[lon, lat, alt]``) is a FeatureCollection of:

- ``kind: "route"``: a LineString through the cycle waypoints, closed back to the
  first (with the route, laps, lap length/time and analytic AD when compiled);
- ``kind: "node"``: a Point per scenario node with its traffic (``out_msg_s``,
  ``in_msg_s`` and ``to``: the rate to each destination), when compiled;
- ``kind: "item"``: one feature per mission item (seq, command and its name,
  frame, params, autocontinue, node id; a Point when it has a position, else
  ``null`` geometry). The reader rebuilds the mission from these alone.

KML holds the same in Placemarks: a ``route`` LineString, node Points (traffic
in ExtendedData) and one Placemark per item with its fields in ExtendedData (a
Point only for items with a position, so viewers show nothing at 0°, 0°).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import Any

from mavferry.core.io import dumps_json
from mavferry.core.scenario import Scenario
from mavferry.mission.formats.common import (
    MissionFileError,
    check_mission,
    json_integer,
    json_number,
    load_json,
)
from mavferry.mission.items import Mission, MissionItem, command_name

_KML_NS = "http://www.opengis.net/kml/2.2"
_ITEM_FIELDS = (
    "seq",
    "command",
    "frame",
    "param1",
    "param2",
    "param3",
    "param4",
    "lat",
    "lon",
    "alt_m",
    "autocontinue",
)


def _num(x: float) -> float | None:
    return None if math.isnan(x) else x


def _cycle_items(mission: Mission) -> list[MissionItem]:
    return [it for it in mission.items if it.node_id is not None]


def _node_traffic(scenario: Scenario, k: int) -> dict[str, Any]:
    ids = scenario.ids
    rates = scenario.rate_matrix
    return {
        "out_msg_s": round(float(rates[k].sum()), 12),
        "in_msg_s": round(float(rates[:, k].sum()), 12),
        "to": {ids[j]: round(float(rates[k, j]), 12) for j in range(scenario.n) if j != k},
    }


# --------------------------------------------------------------------------- GeoJSON


def geojson_dumps(
    mission: Mission, *, scenario: Scenario | None = None, route_props: dict[str, Any] | None = None
) -> str:
    """GeoJSON text of a mission (nodes and their traffic only when ``scenario`` is given)."""
    feats: list[dict[str, Any]] = []
    cyc = _cycle_items(mission)
    if cyc:
        coords = [[it.lon_deg, it.lat_deg, it.alt_m] for it in [*cyc, cyc[0]]]
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": coords},
                "properties": {"kind": "route", **(route_props or {})},
            }
        )
    if scenario is not None:
        for k, node in enumerate(scenario.nodes):
            feats.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Point", "coordinates": [node.lon_deg, node.lat_deg]},
                    "properties": {"kind": "node", "id": node.id, **_node_traffic(scenario, k)},
                }
            )
    for seq, it in enumerate(mission.items):
        geom = (
            {"type": "Point", "coordinates": [it.lon_deg, it.lat_deg, it.alt_m]}
            if it.has_position or seq == 0
            else None
        )
        feats.append(
            {
                "type": "Feature",
                "geometry": geom,
                "properties": {
                    "kind": "item",
                    "seq": seq,
                    "command": it.command,
                    "name": command_name(it.command),
                    "frame": it.frame,
                    "params": [_num(p) for p in (it.param1, it.param2, it.param3, it.param4)],
                    "lat": it.lat_deg,
                    "lon": it.lon_deg,
                    "alt_m": it.alt_m,
                    "autocontinue": it.autocontinue,
                    "node_id": it.node_id,
                },
            }
        )
    return dumps_json({"type": "FeatureCollection", "features": feats}, indent=2) + "\n"


def geojson_loads(text: str, path: str = "<text>") -> Mission:
    """The mission stored in a mavferry GeoJSON file (its ``kind: "item"`` features)."""
    data = load_json(text, path)
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        raise MissionFileError(f"{path}: type is not 'FeatureCollection'")
    feats = data.get("features")
    if not isinstance(feats, list):
        raise MissionFileError(f"{path}: features is missing or not a list")
    rows: list[tuple[int, MissionItem, str]] = []
    for k, feat in enumerate(feats):
        props = feat.get("properties") if isinstance(feat, dict) else None
        if not isinstance(props, dict) or props.get("kind") != "item":
            continue
        where = f"{path}: features[{k}].properties"
        params = props.get("params")
        if not isinstance(params, list) or len(params) != 4:
            raise MissionFileError(f"{where}.params must be a list of 4 numbers")
        p = [_number(v, f"{where}.params[{j}]", null_ok=True) for j, v in enumerate(params)]
        auto = props.get("autocontinue", True)
        if not isinstance(auto, bool):
            raise MissionFileError(f"{where}.autocontinue = {auto!r} is not true/false")
        node_id = props.get("node_id")
        item = MissionItem(
            command=_integer(props.get("command"), f"{where}.command"),
            frame=_integer(props.get("frame"), f"{where}.frame"),
            param1=p[0],
            param2=p[1],
            param3=p[2],
            param4=p[3],
            lat_deg=_number(props.get("lat"), f"{where}.lat"),
            lon_deg=_number(props.get("lon"), f"{where}.lon"),
            alt_m=_number(props.get("alt_m"), f"{where}.alt_m"),
            autocontinue=auto,
            node_id=node_id if isinstance(node_id, str) else None,
        )
        rows.append((_integer(props.get("seq"), f"{where}.seq"), item, where))
    return _assemble(rows, path)


# --------------------------------------------------------------------------- KML


def kml_dumps(
    mission: Mission, *, scenario: Scenario | None = None, name: str = "mavferry mission"
) -> str:
    """KML text of a mission (nodes and their traffic only when ``scenario`` is given)."""
    ET.register_namespace("", _KML_NS)
    kml = ET.Element(f"{{{_KML_NS}}}kml")
    doc = ET.SubElement(kml, "Document")
    ET.SubElement(doc, "name").text = name
    cyc = _cycle_items(mission)
    if cyc:
        pm = ET.SubElement(doc, "Placemark")
        ET.SubElement(pm, "name").text = "route"
        line = ET.SubElement(pm, "LineString")
        ET.SubElement(line, "altitudeMode").text = "relativeToGround"
        ET.SubElement(line, "coordinates").text = " ".join(
            f"{it.lon_deg!r},{it.lat_deg!r},{it.alt_m!r}" for it in [*cyc, cyc[0]]
        )
    if scenario is not None:
        for k, node in enumerate(scenario.nodes):
            traffic = _node_traffic(scenario, k)
            node_data: dict[str, Any] = {
                "kind": "node",
                "id": node.id,
                "out_msg_s": traffic["out_msg_s"],
                "in_msg_s": traffic["in_msg_s"],
            }
            node_data.update({f"to_{dst}": rate for dst, rate in traffic["to"].items()})
            _placemark(doc, f"node {node.id}", (node.lon_deg, node.lat_deg, 0.0), node_data)
    for seq, it in enumerate(mission.items):
        data: dict[str, Any] = {
            "kind": "item",
            "seq": seq,
            "command": it.command,
            "name": command_name(it.command),
            "frame": it.frame,
            "param1": it.param1,
            "param2": it.param2,
            "param3": it.param3,
            "param4": it.param4,
            "lat": it.lat_deg,
            "lon": it.lon_deg,
            "alt_m": it.alt_m,
            "autocontinue": int(it.autocontinue),
        }
        if it.node_id is not None:
            data["node_id"] = it.node_id
        label = f"{seq} {command_name(it.command).removeprefix('MAV_CMD_')}"
        where = (it.lon_deg, it.lat_deg, it.alt_m) if it.has_position or seq == 0 else None
        _placemark(doc, label, where, data)
    ET.indent(kml)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(kml, encoding="unicode") + "\n"


def _placemark(
    doc: ET.Element,
    name: str,
    lon_lat_alt: tuple[float, float, float] | None,
    data: dict[str, Any],
) -> None:
    """A Placemark with ExtendedData and, when given a position, a Point."""
    pm = ET.SubElement(doc, "Placemark")
    ET.SubElement(pm, "name").text = name
    ext = ET.SubElement(pm, "ExtendedData")
    for key, value in data.items():
        d = ET.SubElement(ext, "Data", name=key)
        ET.SubElement(d, "value").text = repr(value) if isinstance(value, float) else str(value)
    if lon_lat_alt is not None:
        lon, lat, alt = lon_lat_alt
        point = ET.SubElement(pm, "Point")
        ET.SubElement(point, "altitudeMode").text = "relativeToGround"
        ET.SubElement(point, "coordinates").text = f"{lon!r},{lat!r},{alt!r}"


def kml_loads(text: str, path: str = "<text>") -> Mission:
    """The mission stored in a mavferry KML file (its Placemarks of kind ``item``)."""
    if "<!DOCTYPE" in text or "<!ENTITY" in text:
        raise MissionFileError(f"{path}: DTDs and entities are not accepted in KML")
    try:
        root = ET.fromstring(text.lstrip("\ufeff").encode("utf-8"))
    except ET.ParseError as exc:
        raise MissionFileError(f"{path}:{exc.position[0]}: invalid XML: {exc}") from None
    except (RecursionError, ValueError, MemoryError) as exc:
        raise MissionFileError(f"{path}: invalid XML: {type(exc).__name__}") from None
    ns = {"k": _KML_NS}
    rows: list[tuple[int, MissionItem, str]] = []
    for k, pm in enumerate(root.iter(f"{{{_KML_NS}}}Placemark")):
        data = {
            d.get("name", ""): (d.findtext("k:value", default="", namespaces=ns) or "").strip()
            for d in pm.iterfind("k:ExtendedData/k:Data", ns)
        }
        if data.get("kind") != "item":
            continue
        where = f"{path}: Placemark[{k}]"
        vals = {f: _text_num(data.get(f, ""), f"{where}: {f}") for f in _ITEM_FIELDS}
        item = MissionItem(
            command=_integer(vals["command"], f"{where}: command"),
            frame=_integer(vals["frame"], f"{where}: frame"),
            param1=vals["param1"],
            param2=vals["param2"],
            param3=vals["param3"],
            param4=vals["param4"],
            lat_deg=vals["lat"],
            lon_deg=vals["lon"],
            alt_m=vals["alt_m"],
            autocontinue=bool(vals["autocontinue"]),
            node_id=data.get("node_id") or None,
        )
        rows.append((_integer(vals["seq"], f"{where}: seq"), item, where))
    return _assemble(rows, path)


# --------------------------------------------------------------------------- shared


def _assemble(rows: list[tuple[int, MissionItem, str]], path: str) -> Mission:
    if not rows:
        raise MissionFileError(f"{path}: holds no mission items (not a mavferry map file?)")
    rows.sort(key=lambda r: r[0])
    for k, (seq, _, where) in enumerate(rows):
        if seq != k:
            raise MissionFileError(f"{where}: seq = {seq}, expected {k} (seqs 0..n-1, once each)")
    return check_mission([r[1] for r in rows], [r[2] for r in rows], path)


def _text_num(text: str, where: str) -> float:
    try:
        return float(text.strip())
    except ValueError:
        raise MissionFileError(f"{where} = {text.strip()[:30]!r} is not a number") from None


_number = json_number


_integer = json_integer
