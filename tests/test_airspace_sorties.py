"""No-fly zones on the sortie, plan and fleet paths (issue 24 with issues 16 and 22).

A sortie, a plan's vehicle or a fleet vehicle is held to what ``validate`` holds one
mission to: its legs bend through turn points (not nodes, and a part lap need not visit
every node), a leg that crosses a zone is refused before anything flies, and the fence is
uploaded, verified and the flown track checked."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mavferry.cli import main
from mavferry.core.errors import MavferryError
from mavferry.core.io import MISSIONS_DIR
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario, load_scenario
from mavferry.mission.checks import check_waypoints_near_nodes
from mavferry.mission.fence import scenario_fence, waypoints_text
from mavferry.mission.formats import read_mission, write_mission
from mavferry.mission.items import mavlink
from mavferry.mission.plan import battery_fleet
from mavferry.mission.sorties import plan_sorties
from mavferry.mission.visits import label_nodes
from mavferry.pipeline.fleet import load_fleet, validate_fleet
from mavferry.pipeline.plan import FENCE_FILE, PLAN_MANIFEST, write_plan
from mavferry.pipeline.sorties import fly_sorties, specs_of_files, specs_of_plan
from mavferry.timing.flight import scenario_flight

ROUTE = Route.parse("A,B,C,D,E,F")
SOURCE = (MISSIONS_DIR / "airspace1.toml").read_text()
PACK = "\n[vehicle]\nbattery_mah = 5000\n"


def _zone_free(text: str) -> str:
    """airspace1 without its [airspace] and [[no_fly]] tables: the legs go straight."""
    return text.split("[airspace]")[0]


@pytest.fixture(scope="module")
def scen_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("airspace-sorties")
    (d / "zones.toml").write_text(SOURCE + PACK)
    (d / "straight.toml").write_text(_zone_free(SOURCE) + PACK)
    # a fleet of laps flies one mission per vehicle, longer than the pack: no pack declared
    (d / "zones-bare.toml").write_text(SOURCE)
    (d / "straight-bare.toml").write_text(_zone_free(SOURCE))
    return d


@pytest.fixture(scope="module")
def zones(scen_dir) -> Scenario:
    return load_scenario(scen_dir / "zones.toml")


@pytest.fixture(scope="module")
def straight(scen_dir) -> Scenario:
    return load_scenario(scen_dir / "straight.toml")


def _sortie_files(sc: Scenario, out: Path) -> list[tuple[object, str]]:
    plan = plan_sorties(sc, ROUTE, laps=3, flight=scenario_flight(sc, "constant"))
    out.mkdir(exist_ok=True)
    files = []
    for s in plan.sorties:
        p = out / f"s{s.number:02d}.waypoints"
        write_mission(s.compiled, p, force=True)
        files.append((read_mission(p), str(p)))
    return files


def test_part_lap_sorties_whose_legs_bend_are_accepted(zones, tmp_path):
    plan = plan_sorties(zones, ROUTE, laps=3, flight=scenario_flight(zones, "constant"))
    assert len(plan.sorties) > 1  # a 5,000 mAh pack: part laps
    bends = [
        q
        for s in plan.sorties
        for q, it in enumerate(label_nodes(s.compiled.mission, zones, tol_m=5.0).items)
        if q > 0 and it.command == mavlink.MAV_CMD_NAV_WAYPOINT and it.node_id is None
    ]
    assert bends  # turn points around the zones
    specs = specs_of_plan(plan, [f"s{s.number:02d}.waypoints" for s in plan.sorties])
    assert {n for s in specs for n in s.nodes} == set(zones.ids)
    # the files read back (validate SCEN s*.waypoints) too
    read = _sortie_files(zones, tmp_path)
    back = specs_of_files(zones, read, flight=scenario_flight(zones, "constant"))
    assert [s.nodes for s in back] == [s.nodes for s in specs]


def test_a_waypoint_far_from_nodes_and_turn_points_is_named(zones):
    plan = plan_sorties(zones, ROUTE, laps=3, flight=scenario_flight(zones, "constant"))
    mission = label_nodes(plan.sorties[0].compiled.mission, zones, tol_m=5.0)
    check_waypoints_near_nodes(mission, zones, where="s01", radius_m=5.0)  # turn points pass
    q, it = next(
        (q, it)
        for q, it in enumerate(mission.items)
        if q > 0 and it.command == mavlink.MAV_CMD_NAV_WAYPOINT and it.node_id is None
    )
    moved = mission.items[q].__class__(**{**it.__dict__, "lat_deg": it.lat_deg + 0.001})
    bad = mission.__class__(items=(*mission.items[:q], moved, *mission.items[q + 1 :]))
    with pytest.raises(MavferryError, match=rf"s01: item {q} \(NAV_WAYPOINT .* nor near a turn"):
        check_waypoints_near_nodes(bad, zones, where="s01", radius_m=5.0)


def test_a_sortie_crossing_a_zone_is_refused_one_line_per_crossing(zones, straight, tmp_path):
    read = _sortie_files(straight, tmp_path)  # straight legs through the hospital and airfield
    with pytest.raises(MavferryError) as exc:
        specs_of_files(zones, read, flight=scenario_flight(zones, "constant"))
    lines = str(exc.value).splitlines()
    assert lines and all("crosses no_fly" in ln or "comes" in ln for ln in lines)
    assert "s01.waypoints: the leg item" in lines[0]


@pytest.mark.sitl
def test_sorties_fly_with_the_fence_and_the_track_checked(zones):
    plan = plan_sorties(zones, ROUTE, laps=3, flight=scenario_flight(zones, "constant"))
    specs = specs_of_plan(plan, [f"s{s.number:02d}.waypoints" for s in plan.sorties])
    flown = fly_sorties(plan.scenario, specs, analytic_ad_s=plan.ad_s)
    val, flights = flown.validation, flown.flights
    assert all(f.visits_flown == f.visits_planned for f in flights)
    n = len(scenario_fence(zones))
    assert any(f"airspace: fence of {n} items uploaded and verified" in t for t in val.notes)


def test_a_plan_writes_its_fence_next_to_the_manifest(zones, tmp_path):
    fleet = battery_fleet(zones, ROUTE, 2, scenario_flight(zones, "constant"), strategy="shared")
    write_plan(tmp_path, fleet, zones.vehicle)
    doc = json.loads((tmp_path / PLAN_MANIFEST).read_text())
    assert doc["fence"] == FENCE_FILE
    fence = scenario_fence(zones)
    assert fence and (tmp_path / FENCE_FILE).read_text() == waypoints_text(fence)
    with pytest.raises(MavferryError, match="already exists"):
        write_plan(tmp_path, fleet, zones.vehicle)


def _fleet(scen: Path, tmp_path: Path, capsys) -> Path:
    with pytest.raises(SystemExit) as exc:
        main(["compile", str(scen), "--uavs", "2", "--route", "A,B,C,D,E,F", "--laps", "4",
              "-o", str(tmp_path / "m.waypoints")])  # fmt: skip
    assert exc.value.code in (0, None), capsys.readouterr().err
    return tmp_path / "plan.json"


def test_a_fleet_vehicle_crossing_a_zone_is_refused(scen_dir, tmp_path, capsys):
    zones = load_scenario(scen_dir / "zones-bare.toml")
    specs = load_fleet(_fleet(scen_dir / "straight-bare.toml", tmp_path, capsys), zones, 2)
    with pytest.raises(MavferryError, match=r"m-1.waypoints: the leg item .* no_fly"):
        validate_fleet(zones, specs)


@pytest.mark.sitl
def test_a_fleet_flies_with_the_fence_and_the_track_checked(scen_dir, tmp_path, capsys):
    zones = load_scenario(scen_dir / "zones-bare.toml")
    specs = load_fleet(_fleet(scen_dir / "zones-bare.toml", tmp_path, capsys), zones, 2)
    res = validate_fleet(zones, specs, speedup=1000)
    n = len(scenario_fence(zones))
    for v in (1, 2):
        assert any(
            t.startswith(f"vehicle {v}: airspace: fence of {n} items uploaded and verified")
            for t in res.notes
        ), res.notes
