"""Mission files: golden files, round trips, pymavlink's loader, other tools' files, errors."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavwp

from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.mission.compiler import compile_mission
from mavferry.mission.formats import (
    FORMATS,
    MissionFileError,
    dumps,
    format_for,
    loads,
    read_mission,
    write_mission,
)
from mavferry.mission.interpret import nav_sequence
from mavferry.mission.items import Mission, MissionItem, mavlink, same_item

M = mavlink
DATA = Path(__file__).resolve().parent / "data"
EXT = {"waypoints": "waypoints", "plan": "plan", "geojson": "geojson", "kml": "kml"}


@pytest.fixture(scope="module")
def compiled(network1):
    return compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=3)


def assert_same(a: Mission, b: Mission) -> None:
    assert len(a) == len(b)
    for seq, (x, y) in enumerate(zip(a.items, b.items, strict=True)):
        assert same_item(x, y), (seq, x, y)


@pytest.mark.parametrize("fmt", FORMATS)
def test_golden_network1(compiled, fmt):
    golden = DATA / f"network1.{EXT[fmt]}"
    assert dumps(compiled, fmt) == golden.read_text(encoding="utf-8")
    assert_same(read_mission(golden), compiled.mission)


@pytest.mark.parametrize("fmt", FORMATS)
def test_write_read_round_trip(compiled, fmt, tmp_path):
    path = write_mission(compiled, tmp_path / f"m.{EXT[fmt]}")
    back = read_mission(path)
    assert_same(back, compiled.mission)
    assert nav_sequence(back) == nav_sequence(compiled.mission)


def test_map_formats_keep_node_ids(compiled):
    for fmt in ("geojson", "kml"):
        back = loads(dumps(compiled, fmt), fmt)
        assert [it.node_id for it in back.items] == list(compiled.node_ids)


def test_pymavlink_loader_reads_ours(compiled, tmp_path):
    path = write_mission(compiled, tmp_path / "m.waypoints")
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(compiled.mission)
    for seq, it in enumerate(compiled.mission.items):
        w = loader.wp(seq)
        assert (w.seq, w.command, w.frame) == (seq, it.command, it.frame)
        assert abs(w.x - it.lat_deg) < 1e-7 and abs(w.y - it.lon_deg) < 1e-7
        assert abs(w.z - it.alt_m) < 1e-6 and abs(w.param1 - it.param1) < 1e-6
    assert loader.wp(0).current == 1


def test_we_read_pymavlink_saved_file(compiled, tmp_path):
    src = write_mission(compiled, tmp_path / "m.waypoints")
    loader = mavwp.MAVWPLoader()
    loader.load(str(src))
    loader.save(str(tmp_path / "saved.waypoints"))  # pymavlink writes %f (6 decimals)
    back = read_mission(tmp_path / "saved.waypoints")
    for x, y in zip(back.items, compiled.mission.items, strict=True):
        assert same_item(x, y, tol_deg=1e-6)


def test_plan_fields(compiled):
    plan = json.loads(dumps(compiled, "plan"))
    assert plan["fileType"] == "Plan" and plan["version"] == 1
    assert plan["geoFence"]["polygons"] == [] and plan["rallyPoints"]["points"] == []
    m = plan["mission"]
    assert (m["firmwareType"], m["vehicleType"], m["version"]) == (3, 2, 2)
    assert m["cruiseSpeed"] == m["hoverSpeed"] == 20.0
    assert m["plannedHomePosition"] == [41.3, -7.75, 0.0]
    items = m["items"]
    assert len(items) == len(compiled.mission) - 1  # home is not an item
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    jump = items[compiled.jump_seq - 1]
    target = next(it for it in items if it["doJumpId"] == jump["params"][0])
    assert target["command"] == M.MAV_CMD_NAV_WAYPOINT and target["params"][4:6] == [41.3, -7.75]
    assert all(len(it["params"]) == 7 and it["type"] == "SimpleItem" for it in items)
    assert items[0]["AltitudeMode"] == 1 and items[0]["Altitude"] == 40.0


def test_plan_dojumpid_not_seq(compiled):
    """A QGC-edited plan whose doJumpIds are not the seqs: the jump still finds its item."""
    plan = json.loads(dumps(compiled, "plan"))
    for it in plan["mission"]["items"]:
        it["doJumpId"] *= 10
    jump = plan["mission"]["items"][compiled.jump_seq - 1]
    jump["params"][0] = compiled.first_wp_seq * 10
    back = loads(json.dumps(plan), "plan")
    assert back.items[compiled.jump_seq].param1 == compiled.first_wp_seq
    assert_same(back, compiled.mission)


# ---------------------------------------------------------------- property tests

lat = st.floats(-90, 90, allow_nan=False)
lon = st.floats(-180, 180, allow_nan=False)
alt = st.floats(-500, 10_000, allow_nan=False)
param = st.floats(-1e6, 1e6, allow_nan=False)
commands = st.sampled_from(
    [
        M.MAV_CMD_NAV_WAYPOINT,
        M.MAV_CMD_NAV_LOITER_TIME,
        M.MAV_CMD_NAV_TAKEOFF,
        M.MAV_CMD_NAV_LAND,
        M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        M.MAV_CMD_DO_CHANGE_SPEED,
        M.MAV_CMD_DO_SET_SERVO,
        M.MAV_CMD_CONDITION_DELAY,
    ]
)
frames = st.sampled_from(
    [
        M.MAV_FRAME_GLOBAL,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        M.MAV_FRAME_MISSION,
    ]
)
items = st.builds(
    MissionItem,
    command=commands,
    frame=frames,
    param1=param,
    param2=param,
    param3=param,
    param4=param | st.just(float("nan")),
    lat_deg=lat,
    lon_deg=lon,
    alt_m=alt,
    autocontinue=st.booleans(),
)


@st.composite
def missions(draw: st.DrawFn) -> Mission:
    home = MissionItem(
        M.MAV_CMD_NAV_WAYPOINT,
        frame=M.MAV_FRAME_GLOBAL,
        lat_deg=draw(lat),
        lon_deg=draw(lon),
        alt_m=draw(alt),
    )
    body = draw(st.lists(items, min_size=0, max_size=12))
    n = 1 + len(body)
    if body and draw(st.booleans()):
        at = draw(st.integers(1, len(body)))
        jump = MissionItem(
            M.MAV_CMD_DO_JUMP,
            frame=M.MAV_FRAME_MISSION,
            param1=float(draw(st.integers(1, n))),  # n: the jump itself after insertion
            param2=float(draw(st.integers(-1, 100))),
        )
        body.insert(at, jump)
    return Mission((home, *body))


@pytest.mark.parametrize("fmt", FORMATS)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mission=missions())
def test_property_round_trip(fmt, mission):
    back = loads(dumps(mission, fmt), fmt)
    assert_same(back, mission)


# ---------------------------------------------------------------- other tools' files

MISSION_PLANNER = (
    "QGC WPL 110\r\n"
    "0\t1\t0\t0\t0\t0\t0\t0\t41.300000\t-7.750000\t512.340000\t1\r\n"
    "# a comment Mission Planner does not write but MAVProxy does\r\n"
    "1\t0\t3\t22\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t40.000000\t1\r\n"
    "\r\n"
    "2  0  3  16  0  0  0  0  41.3009  -7.745224  40  1\r\n"
    "3\t0\t3\t177\t2\t4\t0\t0\t0\t0\t0\t1\r\n"
    "4\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1\r\n"
)


def test_reads_mission_planner_file(tmp_path):
    path = tmp_path / "mp.waypoints"
    path.write_bytes(("\ufeff" + MISSION_PLANNER).encode("utf-8"))
    m = read_mission(path)
    assert len(m) == 5
    assert m.home.command == M.MAV_CMD_NAV_WAYPOINT and m.home.alt_m == 512.34
    assert m.items[2].lat_deg == 41.3009
    assert nav_sequence(m) == [1, 2, 2, 2, 2, 2, 4]  # 4 jumps: item 2 flown 5 times


# ---------------------------------------------------------------- broken files

GOOD_ROWS = [
    "0\t1\t0\t16\t0\t0\t0\t0\t41.3\t-7.75\t0\t1",
    "1\t0\t3\t22\t0\t0\t0\t0\t41.3\t-7.75\t40\t1",
    "2\t0\t3\t16\t0\t0\t0\t0\t41.3009\t-7.745224\t40\t1",
]


def wpl(*rows: str, header: str = "QGC WPL 110") -> str:
    return "\n".join([header, *rows]) + "\n"


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("", r"is empty"),
        (wpl(*GOOD_ROWS, header="QGC WPL 100"), r"m\.waypoints:1: header = 'QGC WPL 100'"),
        (wpl(*GOOD_ROWS, header="hello"), r":1: header"),
        (wpl(*GOOD_ROWS, "3\t0\t3\t16\t0\t0\t0"), r"m\.waypoints:5: has 7 columns, expected 12"),
        (
            wpl(*GOOD_ROWS, "3\t0\t3\t16\t0\tx\t0\t0\t1\t1\t40\t1"),
            r":5: param2 = 'x' is not a number",
        ),
        (
            wpl(*GOOD_ROWS, "3\t0\t3\t16.5\t0\t0\t0\t0\t1\t1\t40\t1"),
            r":5: command = '16.5' is not an integer",
        ),
        (
            wpl(*GOOD_ROWS, "3\t0\t3\t16\t0\t0\t0\t0\t91\t1\t40\t1"),
            r":5: latitude = 91.0 is outside \[-90, 90\]",
        ),
        (
            wpl(*GOOD_ROWS, "3\t0\t3\t16\t0\t0\t0\t0\t1\t181\t40\t1"),
            r":5: longitude = 181.0 is outside",
        ),
        (
            wpl(*GOOD_ROWS, "3\t0\t3\t9999\t0\t0\t0\t0\t1\t1\t40\t1"),
            r":5: command = 9999 is not a known MAV_CMD",
        ),
        (
            wpl(*GOOD_ROWS, "3\t0\t2\t177\t7\t1\t0\t0\t0\t0\t0\t1"),
            r":5: MAV_CMD_DO_JUMP target = 7 is not an item of this mission \(seq 1\.\.3\)",
        ),
        (
            wpl(*GOOD_ROWS, "3\t0\t2\t177\t0\t1\t0\t0\t0\t0\t0\t1"),
            r":5: MAV_CMD_DO_JUMP target = 0",
        ),
        (
            wpl(*GOOD_ROWS, "3\t0\t2\t177\t1\t-2\t0\t0\t0\t0\t0\t1"),
            r":5: MAV_CMD_DO_JUMP repeat = -2",
        ),
        (wpl(*GOOD_ROWS, "5\t0\t3\t16\t0\t0\t0\t0\t1\t1\t40\t1"), r":5: seq = 5, expected 3"),
        (wpl(*GOOD_ROWS, "3\t0\t3\t16\t0\t0\t0\t0\t1\tinf\t40\t1"), r":5: longitude is infinite"),
    ],
)
def test_bad_waypoints(tmp_path, text, pattern):
    path = tmp_path / "m.waypoints"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(MissionFileError, match=pattern):
        read_mission(path)


def _plan(compiled, edit) -> str:
    plan = json.loads(dumps(compiled, "plan"))
    edit(plan)
    return json.dumps(plan, indent=1)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda p: p.update(fileType="Mission"), r"fileType = 'Mission', expected 'Plan'"),
        (lambda p: p.pop("mission"), r"mission is missing"),
        (lambda p: p["mission"].update(plannedHomePosition=[1, 2]), r"plannedHomePosition must be"),
        (
            lambda p: p["mission"]["items"][2].update(type="ComplexItem"),
            r"items\[2\]\.type = 'ComplexItem'",
        ),
        (
            lambda p: p["mission"]["items"][2]["params"].pop(),
            r"items\[2\]\.params must be a list of 7",
        ),
        (
            lambda p: p["mission"]["items"][2]["params"].__setitem__(4, "x"),
            r"items\[2\]\.params\[4\] = 'x' is not a number",
        ),
        (
            lambda p: p["mission"]["items"][2]["params"].__setitem__(4, 95.0),
            r"items\[2\]: latitude = 95\.0",
        ),
        (
            lambda p: p["mission"]["items"][2].update(command=4242),
            r"items\[2\]: command = 4242 is not a known",
        ),
        (
            lambda p: p["mission"]["items"][8]["params"].__setitem__(0, 77),
            r"items\[8\]\.params\[0\] = 77: DO_JUMP to a doJumpId that no item has",
        ),
    ],
)
def test_bad_plan(compiled, tmp_path, edit, pattern):
    path = tmp_path / "m.plan"
    path.write_text(_plan(compiled, edit), encoding="utf-8")
    with pytest.raises(MissionFileError, match=pattern):
        read_mission(path)


def test_bad_json_and_xml(tmp_path):
    (tmp_path / "a.plan").write_text('{\n "fileType": "Plan",\n oops}\n')
    with pytest.raises(MissionFileError, match=r"a\.plan:3: invalid JSON"):
        read_mission(tmp_path / "a.plan")
    (tmp_path / "b.geojson").write_text('{"type": "FeatureCollection", "features": []}')
    with pytest.raises(MissionFileError, match="holds no mission items"):
        read_mission(tmp_path / "b.geojson")
    (tmp_path / "c.kml").write_text("<kml><Document>\n<Placemark></kml>")
    with pytest.raises(MissionFileError, match=r"c\.kml:2: invalid XML"):
        read_mission(tmp_path / "c.kml")
    (tmp_path / "d.kml").write_text('<!DOCTYPE kml [<!ENTITY a "b">]><kml/>')
    with pytest.raises(MissionFileError, match="DTDs and entities"):
        read_mission(tmp_path / "d.kml")


def test_paths_and_overwrite(compiled, tmp_path):
    with pytest.raises(MissionFileError, match="no such mission file"):
        read_mission(tmp_path / "none.waypoints")
    with pytest.raises(MissionFileError, match="cannot tell the format"):
        format_for(tmp_path / "m.docx")
    with pytest.raises(MissionFileError, match="is not one of"):
        format_for(tmp_path / "m.plan", "csv")
    assert format_for(tmp_path / "M.WAYPOINTS") == "waypoints"
    assert format_for(tmp_path / "m.bin", "plan") == "plan"
    path = write_mission(compiled, tmp_path / "m.plan")
    with pytest.raises(MissionFileError, match="already exists"):
        write_mission(compiled, path)
    write_mission(compiled.mission, path, force=True)  # a bare Mission works too
    assert_same(read_mission(path), compiled.mission)
    (tmp_path / "bin.waypoints").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(MissionFileError, match="not UTF-8"):
        read_mission(tmp_path / "bin.waypoints")


def test_geojson_shows_route_and_traffic(compiled):
    data = json.loads(dumps(compiled, "geojson"))
    kinds = [f["properties"]["kind"] for f in data["features"]]
    assert kinds.count("route") == 1 and kinds.count("node") == 4
    assert kinds.count("item") == len(compiled.mission)
    route = data["features"][0]
    coords = route["geometry"]["coordinates"]
    assert route["geometry"]["type"] == "LineString" and len(coords) == 7
    assert coords[0] == coords[-1] == [-7.75, 41.3, 40.0]  # [lon, lat, alt], closed
    assert route["properties"]["route"] == ["A", "B", "C", "D", "C", "B"]
    c = next(f for f in data["features"] if f["properties"].get("id") == "C")
    assert c["geometry"] == {"type": "Point", "coordinates": [-7.740448, 41.3]}
    assert c["properties"]["to"] == {"A": 0.15, "B": 0.15, "D": 0.15}
    assert c["properties"]["out_msg_s"] == 0.45
    jump = next(f for f in data["features"] if f["properties"].get("name") == "MAV_CMD_DO_JUMP")
    assert jump["geometry"] is None


def test_kml_has_no_point_for_items_without_position(compiled):
    import xml.etree.ElementTree as ET

    root = ET.fromstring(dumps(compiled, "kml"))
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    names = {
        pm.findtext("k:name", namespaces=ns): pm.find("k:Point", ns) is not None
        for pm in root.iter("{http://www.opengis.net/kml/2.2}Placemark")
    }
    assert names["9 DO_JUMP"] is False and names["10 NAV_RETURN_TO_LAUNCH"] is False
    assert names["3 NAV_WAYPOINT"] is True and names["node D"] is True


QGC_PLAN = """{
    "fileType": "Plan",
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 3,
        "globalPlanAltitudeMode": 1,
        "hoverSpeed": 5,
        "items": [
            {"AMSLAltAboveTerrain": null, "Altitude": 30, "AltitudeMode": 1, "autoContinue": true,
             "command": 22, "doJumpId": 1, "frame": 3,
             "params": [0, 0, 0, null, 47.3985, 8.5451, 30], "type": "SimpleItem"},
            {"AMSLAltAboveTerrain": null, "Altitude": 30, "AltitudeMode": 1, "autoContinue": true,
             "command": 16, "doJumpId": 2, "frame": 3,
             "params": [0, 0, 0, null, 47.3990, 8.5460, 30], "type": "SimpleItem"},
            {"AMSLAltAboveTerrain": null, "Altitude": 30, "AltitudeMode": 1, "autoContinue": true,
             "command": 16, "doJumpId": 3, "frame": 3,
             "params": [5, 0, 0, null, 47.3995, 8.5470, 30], "type": "SimpleItem"},
            {"autoContinue": true, "command": 177, "doJumpId": 4, "frame": 2,
             "params": [2, 1, 0, 0, 0, 0, 0], "type": "SimpleItem"},
            {"autoContinue": true, "command": 20, "doJumpId": 5, "frame": 2,
             "params": [0, 0, 0, 0, 0, 0, 0], "type": "SimpleItem"}
        ],
        "plannedHomePosition": [47.3977, 8.5456, 488.0],
        "vehicleType": 2,
        "version": 2
    },
    "rallyPoints": {"points": [], "version": 2},
    "version": 1
}
"""


def test_reads_qgc_written_plan(tmp_path):
    path = tmp_path / "qgc.plan"
    path.write_text(QGC_PLAN.replace("\n", "\r\n"), encoding="utf-8")
    m = read_mission(path)
    assert len(m) == 6
    assert (m.home.lat_deg, m.home.lon_deg, m.home.alt_m) == (47.3977, 8.5456, 488.0)
    assert m.items[1].command == M.MAV_CMD_NAV_TAKEOFF and m.items[1].alt_m == 30
    assert m.items[2].param4 != m.items[2].param4  # null → NaN (yaw unchanged)
    assert m.items[4].param1 == 2.0  # doJumpId 2 is seq 2
    assert nav_sequence(m) == [1, 2, 3, 2, 3, 5]
    assert_same(loads(dumps(m, "plan"), "plan"), m)


@pytest.mark.parametrize(
    ("col", "value", "msg"),
    [
        (2, "99", "frame = 99 is not a known MAV_FRAME"),
        (6, "1e39", "param3 = 1e+39 does not fit a MAVLink float32"),
    ],
)
def test_waypoints_unknown_frame_and_float32_overflow(tmp_path, col, value, msg):
    from mavferry.mission.formats import read_mission

    lines = [
        "QGC WPL 110",
        "0\t1\t0\t16\t0\t0\t0\t0\t41.3\t-7.75\t0\t1",
        "1\t0\t3\t16\t0\t0\t0\t0\t41.3\t-7.74\t40\t1",
    ]
    cells = lines[2].split("\t")
    cells[col] = value
    lines[2] = "\t".join(cells)
    p = tmp_path / "bad.waypoints"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(MavferryError, match=re.escape(msg)):
        read_mission(p)
