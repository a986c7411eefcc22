"""Hostile mission files and missions validate cannot finish (issue 15): one line, exit 2,
before anything flies; the float32-aware comparison; a seeded fuzz family over the readers."""

from __future__ import annotations

import json
import math
import random
import time
from dataclasses import replace
from pathlib import Path

import pytest

from mavferry.cli import main
from mavferry.core import limits
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.mission.compiler import compile_mission
from mavferry.mission.formats import MissionFileError, read_mission, write_mission
from mavferry.mission.items import (
    Mission,
    MissionItem,
    from_wire,
    mavlink,
    same_item,
    same_value,
    to_wire,
)
from mavferry.pipeline.validate import FlyOptions, validate_mission

DATA = Path(__file__).resolve().parent / "data"
WAYPOINTS = (DATA / "network1.waypoints").read_text()
PLAN = json.loads((DATA / "network1.plan").read_text())

#: An autopilot that is never there: a check that passes goes on to connect and fails
#: with "no heartbeat" (exit 1); a check that refuses never gets that far (exit 2).
NOWHERE = "udpout:127.0.0.1:9"


def waypoints_with(tmp_path: Path, row: int, col: int, value: str) -> Path:
    lines = WAYPOINTS.splitlines()
    cells = lines[row + 1].split("\t")
    cells[col] = value
    lines[row + 1] = "\t".join(cells)
    path = tmp_path / "m.waypoints"
    path.write_text("\n".join(lines) + "\n")
    return path


def pack_all(mission: Mission) -> None:
    """Every item packs into MISSION_ITEM_INT (the upload would not hit struct.error)."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    mavlink.MAVLink_mission_count_message(1, 1, len(mission), 0).pack(mav)
    for w in to_wire(mission):
        mavlink.MAVLink_mission_item_int_message(
            1, 1, w.seq, w.frame, w.command, w.current, w.autocontinue, w.param1, w.param2,
            w.param3, w.param4, w.x, w.y, w.z, w.mission_type,
        ).pack(mav)  # fmt: skip


@pytest.mark.parametrize("row", [2, 9, 10], ids=["DO_CHANGE_SPEED", "DO_JUMP", "RTL"])
@pytest.mark.parametrize(("col", "value"), [(8, "nan"), (9, "nan"), (8, "1000"), (9, "-500")])
def test_bad_lat_lon_on_items_without_a_position(tmp_path, row, col, value):
    lines = WAYPOINTS.splitlines()
    assert int(lines[row + 1].split("\t")[3]) in (
        mavlink.MAV_CMD_DO_CHANGE_SPEED,
        mavlink.MAV_CMD_DO_JUMP,
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    )
    path = waypoints_with(tmp_path, row, col, value)
    what = "latitude" if col == 8 else "longitude"
    with pytest.raises(MissionFileError, match=rf"^{path}:{row + 2}: {what} = "):
        read_mission(path)


def test_more_items_than_mission_count_carries(tmp_path):
    row = WAYPOINTS.splitlines()[4]
    lines = ["QGC WPL 110"] + [
        "\t".join([str(k), "0", *row.split("\t")[2:]]) for k in range(70_000)
    ]
    path = tmp_path / "big.waypoints"
    path.write_text("\n".join(lines) + "\n")
    t0 = time.monotonic()
    with pytest.raises(
        MissionFileError, match="holds 70,000 items; a MAVLink mission has at most 65,535"
    ):
        read_mission(path)
    assert time.monotonic() - t0 < 15


@pytest.mark.parametrize("repeat", ["40000", "-2", "1.5"])
def test_jump_repeat_must_fit_int16(tmp_path, repeat):
    path = waypoints_with(tmp_path, 9, 5, repeat)  # the DO_JUMP
    with pytest.raises(
        MissionFileError, match=r"repeat = .* must be a whole number in \[-1, 32767\]"
    ):
        read_mission(path)


@pytest.mark.parametrize(
    ("where", "value", "msg"),
    [
        ("version", 99, "version = 99: this reader knows version 1 only"),
        ("version", "one", "version = 'one'"),
        ("mission.version", 3, "mission.version = 3: this reader knows version 2 only"),
        ("mission.version", None, "mission.version = None"),
    ],
)
def test_plan_versions_are_checked(tmp_path, where, value, msg):
    data = json.loads(json.dumps(PLAN))
    obj = data if where == "version" else data["mission"]
    obj["version"] = value
    path = tmp_path / "v.plan"
    path.write_text(json.dumps(data))
    with pytest.raises(MissionFileError, match=msg):
        read_mission(path)


_JSON_BOMBS = {
    "deep.plan": "[" * 100_000 + "]" * 100_000,
    "digits.plan": '{"fileType": "Plan", "version": ' + "9" * 5000 + "}",
    "inside.plan": json.dumps(PLAN).replace(
        '"cruiseSpeed": 20.0', '"cruiseSpeed": ' + "[" * 50_000
    ),
    "deep.geojson": "[" * 100_000 + "]" * 100_000,
}


@pytest.mark.parametrize("name", sorted(_JSON_BOMBS))
def test_json_parser_failures_are_one_line(tmp_path, name):
    (tmp_path / name).write_text(_JSON_BOMBS[name])
    with pytest.raises(MissionFileError, match=rf"^{tmp_path / name}(:\d+)?: invalid JSON"):
        read_mission(tmp_path / name)


@pytest.mark.parametrize("value", ["1" + "0" * 400, "Infinity", "-Infinity"])
def test_plan_huge_or_infinite_params(tmp_path, value):
    text = json.dumps(PLAN, indent=1)
    first = text.index('"params": [') + len('"params": [')
    path = tmp_path / "h.plan"
    path.write_text(text[:first] + value + text[text.index(",", first) :])
    with pytest.raises(
        MissionFileError, match=r"mission.items\[0\](\.params\[0\]|: param1 = -?inf)"
    ):
        read_mission(path)


def test_geojson_integer_too_large_for_a_float(tmp_path):
    big = tmp_path / "b.geojson"
    big.write_text('{"type": "FeatureCollection", "features": [{"properties": {"kind": "item", '
                   '"params": [' + "9" * 400 + ', 0, 0, 0]}}]}')  # fmt: skip
    with pytest.raises(MissionFileError, match="too large a number"):
        read_mission(big)


def test_float32_aware_comparison():
    assert same_value(1e30, 1.0000000150474662e30, 1e-3)  # 1e30 after a float32 round trip
    assert not same_value(1e30, 2e30, 1e-3)
    assert not same_value(40.0, 40.01, 1e-3)
    assert same_value(math.nan, math.nan, 1e-3) and not same_value(math.nan, 0.0, 1e-3)
    assert not same_value(1e39, 1e39 * (1 + 1e-9), 1e-3)  # no float32 holds it: exact only
    item = MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, lat_deg=41.3, lon_deg=-7.75, alt_m=1e30)
    mission = Mission((item, item))
    wire = to_wire(mission)
    mav = mavlink.MAVLink(None)
    back = []
    for w in wire:  # through real MAVLink packing: z becomes a float32
        buf = mavlink.MAVLink_mission_item_int_message(
            1, 1, w.seq, w.frame, w.command, w.current, w.autocontinue, w.param1, w.param2,
            w.param3, w.param4, w.x, w.y, w.z, w.mission_type,
        ).pack(mav)  # fmt: skip
        m = mav.decode(bytearray(buf))
        back.append(replace(w, z=m.z))
    assert back[1].z != 1e30
    assert same_item(from_wire(back).items[1], item)


# ---- validate: refused before anything flies ------------------------------------------------


@pytest.fixture
def n1_compiled(network1):
    return compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=5)


def _refused_before_connecting(network1, mission, match, laps=None, **kw):
    t0 = time.monotonic()
    with pytest.raises(MavferryError, match=match) as exc:
        validate_mission(network1, mission, FlyOptions(connect=NOWHERE, timeout_s=0.5, laps=laps),
                         where="m.waypoints", **kw)  # fmt: skip
    assert exc.value.exit_code == 2
    assert time.monotonic() - t0 < 10


def _passes_checks(network1, mission, laps=None, **kw):
    with pytest.raises(MavferryError, match=r"heartbeat|cannot open|no reply|timed out") as exc:
        validate_mission(network1, mission, FlyOptions(connect=NOWHERE, timeout_s=0.5, laps=laps),
                         where="m.waypoints", **kw)  # fmt: skip
    assert exc.value.exit_code == 1


def test_lap_missing_a_node_is_refused_before_upload(network1, n1_compiled):
    items = list(n1_compiled.mission.items)
    # the loop flies A,B,C only (jump at D's item), D comes after the loop
    d = items[6]
    loop = [*items[:6], replace(items[9], param1=3.0), d, items[10]]
    _refused_before_connecting(
        network1,
        Mission(tuple(loop)),
        r"the lap the mission flies is not a ferry cycle: .*never visits D",
    )


def test_expect_route(network1, n1_compiled):
    _refused_before_connecting(
        network1, n1_compiled.mission, "lap is A,B,C,D,C,B, not the expected route A,B,C,D",
        expect_route=Route.parse("A,B,C,D"),
    )  # fmt: skip
    _passes_checks(network1, n1_compiled.mission, expect_route=Route.parse("C,B,A,B,C,D"))
    tour = compile_mission(network1, Route.parse("A,B,D,C"), laps=4).mission
    _refused_before_connecting(  # the same tour the other way round is another cycle
        network1, tour, "lap is A,B,D,C, not the expected route A,C,D,B",
        expect_route=Route.parse("A,C,D,B"),
    )  # fmt: skip
    _passes_checks(network1, tour, expect_route=Route.parse("D,C,A,B"))
    _refused_before_connecting(
        network1, tour, "--expect-route: route A,B,X: unknown node 'X'",
        expect_route=Route.parse("A,B,X"),
    )  # fmt: skip


def test_expect_route_cli(tmp_path, missions_dir, n1_compiled, capsys):
    path = write_mission(n1_compiled, tmp_path / "m.waypoints")
    with pytest.raises(SystemExit) as exc:
        main(["validate", str(missions_dir / "network1.toml"), str(path), "--connect", NOWHERE,
              "--expect-route", "A,C,D,B"])  # fmt: skip
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "not the expected route A,C,D,B" in err
    assert err.count("\n") == 1


def test_repeat_forever_needs_laps(network1, n1_compiled):
    items = list(n1_compiled.mission.items)
    items[9] = replace(items[9], param2=-1.0)
    forever = Mission(tuple(items))
    _refused_before_connecting(
        network1, forever, r"repeats forever \(repeat -1\): give --fly-laps K"
    )
    _passes_checks(network1, forever, laps=3)


def test_too_many_laps_needs_laps(network1, n1_compiled):
    items = list(n1_compiled.mission.items)
    items[9] = replace(items[9], param2=3500.0)  # 21,006 visits in ~24,500 items
    many = Mission(tuple(items))
    _refused_before_connecting(network1, many, r"21,006 node visits; validate flies at most 20,000")
    _passes_checks(network1, many, laps=4)
    items[9] = replace(items[9], param2=float(limits.MAX_JUMP_REPEAT))
    most = Mission(tuple(items))
    _refused_before_connecting(network1, most, r"executes more than 80,000 items")
    _passes_checks(network1, most, laps=4)


def test_a_plan_cut_at_the_item_cap_needs_laps(network1, n1_compiled):
    """Many DO items per visit: the 80,000 planned items run out before 20,000 visits."""
    items = list(n1_compiled.mission.items)
    speed = items[2]
    body = [x for wp in items[3:9] for x in (wp, *[speed] * 20)]
    jump = replace(items[9], param1=3.0, param2=2000.0)
    cut = Mission((*items[:3], *body, jump, items[10]))
    _refused_before_connecting(network1, cut, "executes more than 80,000 items")


@pytest.mark.parametrize(
    ("seq", "field", "value", "match"),
    [
        (2, "param2", 1e-9, r"item 2 \(MAV_CMD_DO_CHANGE_SPEED\) speed = 1e-09 m/s is outside"),
        (4, "param1", 1e9, r"item 4 \(MAV_CMD_NAV_WAYPOINT\) hold = 1e\+09 s is more than 3600"),
    ],
)
def test_speeds_and_holds_validate_cannot_fly(network1, n1_compiled, seq, field, value, match):
    items = list(n1_compiled.mission.items)
    items[seq] = replace(items[seq], **{field: value})
    _refused_before_connecting(network1, Mission(tuple(items)), match)


def test_long_planned_flight_is_refused(network1, n1_compiled):
    items = list(n1_compiled.mission.items)
    for k in range(3, 9):
        items[k] = replace(items[k], param1=3600.0)
    items[9] = replace(items[9], param2=1000.0)
    _refused_before_connecting(network1, Mission(tuple(items)), "the planned flight lasts")


# ---- fuzz family: seeded mutations of the golden .waypoints and .plan -----------------------

_HOSTILE = [
    "nan", "inf", "-inf", "1e308", "-1e308", "1e39", "5e-324", "1e30", "-1", "0", "65536",
    "2147483648", "-40000", "40000", "9" * 30, "1.5", "x", "", "0x10", "1e400",
]  # fmt: skip


def test_fuzz_mission_files(tmp_path):
    """80 seeded mutations of the golden files: each reads into a mission whose every item
    packs into MISSION_ITEM_INT, or is refused with one MissionFileError line naming the file."""
    rng = random.Random(1515)
    t0 = time.monotonic()
    refused = 0
    lines = WAYPOINTS.splitlines()
    for k in range(80):
        if k % 2 == 0:
            mutated = list(lines)
            for _ in range(rng.randint(1, 3)):
                row = rng.randrange(1, len(mutated))
                cells = mutated[row].split("\t")
                cells[rng.randrange(len(cells))] = rng.choice(_HOSTILE)
                mutated[row] = "\t".join(cells)
            path = tmp_path / f"f{k}.waypoints"
            path.write_text("\n".join(mutated) + "\n")
        else:
            data = json.loads(json.dumps(PLAN))
            for _ in range(rng.randint(1, 3)):
                item = rng.choice(data["mission"]["items"])
                key = rng.choice(["params", "command", "frame", "doJumpId", "autoContinue"])
                raw = rng.choice(_HOSTILE)
                try:
                    val = json.loads(raw) if raw not in ("nan", "inf", "-inf", "x", "") else raw
                except ValueError:
                    val = raw
                if key == "params":
                    item["params"][rng.randrange(7)] = val
                else:
                    item[key] = val
            path = tmp_path / f"f{k}.plan"
            path.write_text(json.dumps(data))
        try:
            mission = read_mission(path)
        except MissionFileError as exc:
            assert str(exc).startswith(str(path)) and "\n" not in str(exc), str(exc)
            refused += 1
            continue
        pack_all(mission)
    assert refused >= 40
    assert time.monotonic() - t0 < 30
