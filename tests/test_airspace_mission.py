"""Airspace in the mission (issue 24): turn points, the fence, the checks, the stub flight.

Every clearance here is measured from the *written file* (the .waypoints text parsed by
hand, pymavlink's own fence loader, the .plan JSON), with shapely in the test's own frame
(tests/test_airspace.py's ``clearance_m``), never through the planner.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_airspace import base, clearance_m, ll
from test_protocol import mission as plain_mission
from test_protocol import new_server, simulate

from mavferry.cli import main
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import load_scenario, scenario_from_dict
from mavferry.dtn.metrics import analytic_ad
from mavferry.link.protocol import DownloadClient, UploadClient
from mavferry.mission.checks import airspace_problems, check_track
from mavferry.mission.compiler import compile_mission, compile_sortie
from mavferry.mission.fence import (
    FENCE,
    fence_diffs,
    fence_from_plan,
    from_wire,
    scenario_fence,
    to_wire,
    waypoints_text,
)
from mavferry.mission.formats import read_mission, write_mission
from mavferry.mission.items import Mission, mavlink
from mavferry.pipeline.validate import validate_mission
from mavferry.planners.baselines import best_cycle
from mavferry.timing.flight import scenario_flight

MISSION_TOML = Path(__file__).resolve().parent.parent / "missions" / "airspace1.toml"
AIRSPACE1 = load_scenario(MISSION_TOML)


@pytest.fixture(scope="module")
def airspace1():
    return AIRSPACE1


@pytest.fixture(scope="module")
def doc(missions_dir):
    return tomllib.loads((missions_dir / "airspace1.toml").read_text())


def no_zones(doc: dict):
    """The same scenario without zones nor area: every leg straight."""
    plain = {k: v for k, v in doc.items() if k not in ("no_fly", "airspace")}
    return scenario_from_dict(plain)


def flown_polyline(path) -> list[tuple[float, float]]:
    """The positions a QGC WPL 110 file flies, read by hand: home, the NAV_WAYPOINTs in seq
    order, back to the DO_JUMP target once, home again (RTL)."""
    rows = [line.split("\t") for line in path.read_text().splitlines()[1:]]
    home = (float(rows[0][8]), float(rows[0][9]))
    pts, jump_to = [home], None
    for r in rows[1:]:
        cmd = int(r[3])
        if cmd == mavlink.MAV_CMD_NAV_WAYPOINT:
            pts.append((float(r[8]), float(r[9])))
        elif cmd == mavlink.MAV_CMD_DO_JUMP:
            jump_to = int(float(r[4]))
            pts.append((float(rows[jump_to][8]), float(rows[jump_to][9])))
    return [*pts, home]


def test_compiled_legs_clear_every_zone_in_the_written_file(airspace1, doc, tmp_path):
    route = best_cycle(airspace1)
    cm = compile_mission(airspace1, route, laps=3)
    path = write_mission(cm, tmp_path / "m.waypoints")
    pts = flown_polyline(path)
    margin = doc["airspace"]["margin_m"]
    for z in doc["no_fly"]:
        assert clearance_m(pts, z) >= margin - 0.05, z["name"]
    # the straight legs of this very route cross both zones: the detours are needed
    crossed = set()
    idx = route.validate(airspace1)
    for k in range(len(idx)):
        a, b = airspace1.nodes[idx[k]], airspace1.nodes[idx[(k + 1) % len(idx)]]
        for z in doc["no_fly"]:
            if clearance_m([(a.lat_deg, a.lon_deg), (b.lat_deg, b.lon_deg)], z) < margin:
                crossed.add(z["name"])
    assert crossed == {"hospital", "airfield"}
    # turn points are waypoints without a hold or a node; every node keeps its visits
    turns = [it for it in cm.mission.items[3:] if it.command == 16 and it.node_id is None]
    assert turns and all(it.param1 == 0 for it in turns)
    visits = cm.planned_visits()
    assert [v.node_id for v in visits] == list(cm.route.nodes) * 3
    assert airspace_problems(cm.mission, airspace1, where="m") == []


def test_ad_is_scored_with_the_detours(airspace1, doc):
    route = best_cycle(airspace1)
    straight = no_zones(doc)
    assert analytic_ad(airspace1, route) > analytic_ad(straight, route)
    cm = compile_mission(airspace1, route, laps=4)
    # the planned timeline of the items (turn points flown) has the lap the tables use
    done = [v.done_s for v in cm.planned_visits()]
    m = len(route)
    lap = scenario_flight(airspace1).lap_s(airspace1, cm.route)
    assert done[2 * m] - done[m] == pytest.approx(lap, rel=1e-9)


@pytest.mark.parametrize("hover_s", [0.0, 5.0])
def test_multicopter_tables_match_the_timeline_through_turn_points(airspace1, hover_s):
    """timing.detour's one-number leg equals the interpreter's segment-by-segment timing,
    flying through every node or holding at each (the turn points are always flown through)."""
    sc = replace(airspace1, uav=replace(airspace1.uav, hover_s=hover_s))
    route = best_cycle(airspace1)
    flight = scenario_flight(sc, "multicopter")
    cm = compile_mission(sc, route, laps=4, flight=flight)
    done = [v.done_s for v in cm.planned_visits()]
    m = len(route)
    lap = flight.lap_s(sc, cm.route)
    assert done[3 * m] - done[2 * m] == pytest.approx(lap, rel=1e-9)


def test_validate_refuses_legs_that_cross_zones_one_line_each(airspace1):
    cm = compile_mission(airspace1, Route(tuple("ABCDEF")), laps=3)
    bare = no_turns(cm.mission)
    lines = airspace_problems(bare, airspace1, where="m.waypoints")
    assert len(lines) == 2
    assert "crosses no_fly[0] ('hospital')" in lines[0]
    assert "crosses no_fly[1] ('airfield')" in lines[1]
    with pytest.raises(Exception) as err:
        validate_mission(airspace1, bare, where="m.waypoints")
    assert str(err.value).splitlines() == lines


def test_fence_items_and_protocol_upload_on_the_stub_server(airspace1):
    fence = scenario_fence(airspace1)
    cmds = [it.command for it in fence]
    assert cmds[0] == mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION  # the area, 1500 m
    assert cmds[1] == mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION  # hospital, 150 m
    assert cmds[2:] == [mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION] * 5
    assert [it.param1 for it in fence] == [1500.0, 150.0] + [5.0] * 5
    server = new_server()
    server.items = plain_mission(4)
    up = UploadClient(items=to_wire(fence), mission_type=FENCE)
    simulate(up, server, drop=0.2, dup=0.1, reorder=0.2, seed=3)
    assert up.error is None
    down = DownloadClient(mission_type=FENCE)
    simulate(down, server, drop=0.2, seed=4)
    assert down.error is None and fence_diffs(fence, from_wire(down.received)) == []
    assert len(server.items) == 4  # the mission is untouched
    mission_down = DownloadClient()
    simulate(mission_down, server)
    assert len(mission_down.received) == 4


def test_plan_geofence_and_mavproxy_fence_file(airspace1, tmp_path):
    fence = scenario_fence(airspace1)
    cm = compile_mission(airspace1, best_cycle(airspace1), laps=3)
    plan = json.loads(write_mission(cm, tmp_path / "m.plan").read_text())
    gf = plan["geoFence"]
    assert gf["version"] == 2 and len(gf["circles"]) == 2 and len(gf["polygons"]) == 1
    assert gf["circles"][0]["inclusion"] is True and gf["polygons"][0]["inclusion"] is False
    # QGC uploads polygons first: the same items, in another order
    back = fence_from_plan(gf)
    key = sorted((it.command, it.param1, round(it.lat_deg, 7), round(it.lon_deg, 7)) for it in back)
    want = sorted(
        (it.command, it.param1, round(it.lat_deg, 7), round(it.lon_deg, 7)) for it in fence
    )
    assert key == want
    # pymavlink's fence loader (what MAVProxy's `fence load` calls; MAVLink 2 only, a
    # process-wide switch, hence a child process) reads our file
    path = tmp_path / "fence.waypoints"
    path.write_text(waypoints_text(fence))
    code = (
        "import json, sys; from pymavlink import mavwp; "
        "w = mavwp.MissionItemProtocol_Fence(target_system=1, target_component=1); "
        "n = w.load(sys.argv[1]); "
        "print(json.dumps([n, [[i.command, i.param1, i.x, i.y] for i in "
        "(w.item(k) for k in range(w.count()))]]))"
    )
    env = {**os.environ, "MAVLINK20": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code, str(path)], capture_output=True, text=True, env=env,
        check=True, timeout=60,
    )  # fmt: skip
    n, got = json.loads(out.stdout)
    assert n == len(fence)
    assert [g[0] for g in got] == [it.command for it in fence]
    assert [g[1] for g in got] == [it.param1 for it in fence]
    assert np.allclose([g[2] for g in got], [it.lat_deg for it in fence], atol=1e-7)
    assert np.allclose([g[3] for g in got], [it.lon_deg for it in fence], atol=1e-7)


def test_validate_on_the_stub_uploads_the_fence_and_passes(airspace1):
    cm = compile_mission(airspace1, best_cycle(airspace1), laps=3)
    res = validate_mission(airspace1, cm.mission)
    assert res.passed, res
    assert any("fence of 7 items uploaded and verified" in n for n in res.notes), res.notes


def run_cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return (0 if exc.value.code is None else int(exc.value.code)), out.out, out.err


def test_compile_fence_and_check_commands(missions_dir, tmp_path, capsys):
    sc = str(missions_dir / "airspace1.toml")
    wp, fence = tmp_path / "m.waypoints", tmp_path / "fence.txt"
    code, _, err = run_cli(
        ["compile", sc, "-o", str(wp), "--route", "A,F,E,D,C,B", "--laps", "3",
         "--fence", str(fence), "--json"], capsys,
    )  # fmt: skip
    assert code == 0, err
    assert (
        fence.read_text().splitlines()[0] == "QGC WPL 110"
        and len(fence.read_text().splitlines()) == 8
    )
    code, out, err = run_cli(["check", str(wp), sc, "--json"], capsys)
    assert code == 0, err
    res = json.loads(out)
    assert res["verdict"] == "OK" and res["zones"] == 2 and res["turn_points"] > 0
    flown = Route(tuple(res["route"]))  # rotated: the closing leg straight, approach short
    assert flown.canonical() == Route(tuple("AFEDCB")).canonical() and res["laps"] == 3
    # the same lap with straight legs: one line per crossing, exit 2, nothing flown
    bare = no_turns(read_mission(wp))
    write_mission(bare, tmp_path / "bare.waypoints")
    code, out, err = run_cli(["check", str(tmp_path / "bare.waypoints"), sc], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 2, err
    assert "no_fly[0] ('hospital')" in err and "no_fly[1] ('airfield')" in err
    # --fence on a scenario without zones is refused before anything is written
    code, _, err = run_cli(
        ["compile", "network1", "-o", str(tmp_path / "n.waypoints"), "--route", "A,B,C,D",
         "--fence", str(tmp_path / "f.txt")], capsys,
    )  # fmt: skip
    assert code == 2 and "declares no zone nor area" in err
    assert not (tmp_path / "n.waypoints").exists() and not (tmp_path / "f.txt").exists()


def no_turns(mission: Mission) -> Mission:
    """The mission without its turn points (waypoints at no node), DO_JUMP targets renumbered."""
    nodes = {(round(n.lat_deg, 6), round(n.lon_deg, 6)) for n in AIRSPACE1.nodes}
    keep = [0] + [
        s
        for s, it in enumerate(mission.items)
        if s > 0
        and not (it.command == 16 and (round(it.lat_deg, 6), round(it.lon_deg, 6)) not in nodes)
    ]
    new_seq = {old: k for k, old in enumerate(keep)}
    items = []
    for s in keep:
        it = mission.items[s]
        if it.command == mavlink.MAV_CMD_DO_JUMP:
            it = replace(it, param1=float(new_seq[int(it.param1)]))
        items.append(it)
    return Mission(tuple(items))


def test_a_track_inside_a_zone_or_a_breach_report_fails_the_flight(airspace1):
    hospital = tuple(tomllib.loads(MISSION_TOML.read_text())["no_fly"][0]["center"])
    ok = [(0.0, 0.0, 0.0), (1.0, airspace1.home_lat_deg, airspace1.home_lon_deg)]
    note = check_track(airspace1, ok, scenario_fence(airspace1), 0)
    assert "no breach reported" in note and "2 positions" in note
    with pytest.raises(MavferryError) as err:
        check_track(airspace1, [*ok, (7.5, *hospital)], (), 0)
    assert "t = 7.5 s" in str(err.value) and "inside no_fly[0] ('hospital')" in str(err.value)
    assert err.value.exit_code == 1
    with pytest.raises(MavferryError, match="reported 2 fence breach"):
        check_track(airspace1, ok, (), 2)


def test_bench_airspace_runs_small(capsys):
    code, out, err = run_cli(
        ["bench", "airspace", "--nodes", "8", "--zones", "3", "--seeds", "1", "--kicks", "0",
         "--span-m", "2000", "--json"], capsys,
    )  # fmt: skip
    assert code == 0, err
    (row,) = json.loads(out)["results"]
    assert row["zones"] == 3 and row["nodes"] == 8
    assert 0 < row["geometry_s"] <= row["plan_zones_s"]
    assert row["ratio"] == pytest.approx(row["plan_zones_s"] / row["plan_plain_s"])


@pytest.mark.parametrize(
    ("nodes", "laps", "end"),
    [("AFEDCB", 1, "rtl"), ("AFEDCB", 2, "land"), ("ABDEFC", 3, "rtl"), ("ABDEFC", 2, "land")],
)
def test_every_layout_flies_clear_and_visits_in_order(airspace1, nodes, laps, end):
    """One lap or several, RTL or LAND, a route whose every rotation has a bent or a
    straight closing leg: no leg the items fly comes near a zone, and the visits are the
    route's, lap after lap."""
    cm = compile_mission(airspace1, Route(tuple(nodes)), laps=laps, end=end)
    assert airspace_problems(cm.mission, airspace1, where="m") == []
    assert [v.node_id for v in cm.planned_visits()] == list(cm.route.nodes) * laps


def test_a_sortie_with_a_tail_flies_clear(airspace1):
    sortie = compile_sortie(airspace1, Route(tuple("ABDEFC")), 9)
    assert airspace_problems(sortie.mission, airspace1, where="m") == []
    assert [v.node_id for v in sortie.planned_visits()] == list("ABDEFC") + list("ABD")


@pytest.mark.parametrize("end", ["rtl", "land"])
def test_every_closing_leg_bent_flies_it_once_more_and_stays_clear(end):
    """Two nodes with a disc between them (home off to the side): both legs bend, so the
    closing leg is flown before the DO_JUMP and, on the last lap, before the end."""
    doc = base(
        [(-600.0, 0.0), (600.0, 0.0)],
        no_fly=[{"name": "disc", "center": ll(0.0, 0.0), "radius_m": 200.0}],
        airspace={"margin_m": 25.0},
        home={"lat": ll(0.0, -900.0)[0], "lon": ll(0.0, -900.0)[1]},
    )
    sc = scenario_from_dict(doc)
    cm = compile_mission(sc, Route(("A", "B")), laps=3, end=end)
    assert airspace_problems(cm.mission, sc, where="m") == []
    assert [v.node_id for v in cm.planned_visits()] == list(cm.route.nodes) * 3
    turns = [it for it in cm.mission.items if it.command == 16 and it.node_id is None]
    assert len(turns) >= 3  # the approach is straight; A→B, B→A (closing) bent
    sortie = compile_sortie(sc, Route(("A", "B")), 5)
    assert airspace_problems(sortie.mission, sc, where="m") == []
    assert [v.node_id for v in sortie.planned_visits()] == ["A", "B", "A", "B", "A"]


def test_route_map_draws_the_zones_and_the_bent_legs(airspace1, tmp_path, monkeypatch):
    import matplotlib.axes

    from mavferry.pipeline import plots

    filled, lines = [], []
    real_fill, real_plot = matplotlib.axes.Axes.fill, matplotlib.axes.Axes.plot
    monkeypatch.setattr(
        matplotlib.axes.Axes, "fill", lambda ax, *a, **k: filled.append(a) or real_fill(ax, *a, **k)
    )
    monkeypatch.setattr(matplotlib.axes.Axes, "plot",
                        lambda ax, *a, **k: lines.append(a) or real_plot(ax, *a, **k))  # fmt: skip
    path = plots.route_map(airspace1, best_cycle(airspace1), tmp_path / "map.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(filled) == 2  # the hospital and the airfield
    # the operating area (dashed) and the two bent legs (through 5 and 1 turn points)
    assert sorted(len(a[0]) for a in lines) == [2, 6, 65]
