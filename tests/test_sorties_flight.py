"""Sorties flown on the stub (issue 16): every sortie in order, the AD across the swaps."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import psutil
import pytest

from mavferry.cli import main
from mavferry.core.io import MISSIONS_DIR
from mavferry.core.route import Route
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.sorties import plan_sorties
from mavferry.pipeline.sorties import planned_timeline, specs_of_plan, validate_sorties
from mavferry.timing.flight import MulticopterFlight, scenario_flight

pytestmark = pytest.mark.sitl


def _no_stub_left() -> bool:
    kids = psutil.Process().children(recursive=True)
    return not [p for p in kids if "sitl_stub" in " ".join(p.cmdline())]


@pytest.mark.parametrize("kinematics", ["constant", "multicopter"])
def test_sorties_fly_in_order_and_the_ad_includes_the_swaps(network1, kinematics):
    sc = dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=5000))
    plan = plan_sorties(
        sc, Route.parse("A,B,C,D,C,B"), laps=6, flight=scenario_flight(sc, kinematics)
    )
    files = [f"s{s.number:02d}.waypoints" for s in plan.sorties]
    flown = validate_sorties(plan, files=files, flight=scenario_flight(plan.scenario, kinematics))
    val, flights = flown.validation, flown.flights
    assert val.passed and abs(val.gap) < 0.01
    assert [f.visits_flown for f in flights] == [s.visits for s in plan.sorties]
    if kinematics == "multicopter":  # the stub's own battery against the plan, per sortie
        for f in flights:
            assert f.energy_used_wh == pytest.approx(f.energy_planned_wh, rel=0.02)
    # the replay on the planned timeline estimates the analytic long-run AD with the swaps
    assert val.planned_ad_s == pytest.approx(plan.ad_s, rel=0.05)
    assert val.planned_ad_s > 1.5 * plan.ad_without_swaps_s  # 120 s swaps are no detail here
    visits, starts = planned_timeline(sc, specs_of_plan(plan, files))
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    expected = [s.touchdown_s + 120.0 for s in plan.sorties[:-1]]
    assert gaps == pytest.approx(expected)
    assert len(visits) == 6 * len(plan.cycle)
    assert _no_stub_left()


def test_a_pack_smaller_than_planned_fails_naming_the_sortie_and_leg(network1):
    from mavferry.core.errors import MavferryError

    planned_for = dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=10000))
    plan = plan_sorties(
        planned_for,
        Route.parse("A,B,C,D,C,B"),
        laps=3,
        flight=scenario_flight(planned_for, "multicopter"),
    )
    with pytest.raises(
        MavferryError, match=r"s01: FAIL: sortie 1 ended on leg \w→\w after .*Crash"
    ):
        validate_sorties(
            plan, files=["s01", "s02"][: len(plan.sorties)],
            flight=MulticopterFlight(VehicleProfile(battery_mah=5000)),  # half the plan's pack
        )  # fmt: skip
    assert _no_stub_left()


@pytest.mark.slow
def test_run_plans_and_flies_sorties_for_a_vehicle_with_a_pack(tmp_path, capsys):
    quad = tmp_path / "quad.toml"
    quad.write_text("[vehicle]\nbattery_mah = 5000\n")
    out = tmp_path / "run"
    argv = ["run", "network1", "--episodes", "40", "--laps", "4", "--out", str(out)]
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--vehicle", str(quad), "--json"])
    cap = capsys.readouterr()
    assert exc.value.code == 0, cap.err
    doc = json.loads(cap.out)
    so = doc["sorties"]
    assert so["count"] == len(so["flights"]) >= 2 and doc["verdict"] == "PASS"
    assert doc["battery_source"] == so["battery_source"] == "scenario"
    assert "battery: the scenario's 5000 mAh at 12.6 V less 20 % reserve" in cap.err
    assert so["ad_with_swaps_s"] > so["ad_without_swaps_s"]
    assert doc["validation"]["analytic_ad_s"] == pytest.approx(so["ad_with_swaps_s"])
    assert all(f["energy_planned_wh"] <= so["usable_wh"] for f in so["flights"])
    assert not (out / "mission.waypoints").exists()  # no unsplit mission the pack cannot fly
    files = [f["file"] for f in so["flights"]]  # one file per distinct sortie, in flying order
    assert all(Path(f).is_file() for f in files) and Path(files[0]).name == "mission-s01.waypoints"
    assert len({Path(f).read_text() for f in set(files)}) == len(set(files))
    assert "## Energy and sorties" in (out / "report.md").read_text()
    assert _no_stub_left()


def test_validate_flies_sortie_files_in_order(tmp_path, capsys):
    """``mavferry validate SCEN FILE...``: the sortie files of compile --sorties, each flown
    after a swap; energy planned vs used per sortie, the AD across the swaps."""
    quad = tmp_path / "quad.toml"
    quad.write_text("[vehicle]\nbattery_mah = 5000\n")
    out = tmp_path / "m.waypoints"
    common = ["--vehicle", str(quad), "--kinematics", "multicopter"]
    argv = ["compile", "network1", "--route", "A,B,C,D,C,B", "--laps", "3", "-o", str(out)]
    with pytest.raises(SystemExit) as exc:
        main([*argv, *common, "--sorties", "--json"])
    files = [r["file"] for r in json.loads(capsys.readouterr().out)["sorties"]]
    assert exc.value.code in (0, None) and len(files) >= 2
    with pytest.raises(SystemExit) as exc:
        main(["validate", "network1", *files, *common, "--json"])
    cap = capsys.readouterr()
    assert exc.value.code in (0, None), cap.err
    doc = json.loads(cap.out)
    assert doc["verdict"] == "PASS" and doc["ad_s"] == doc["flown_ad_s"]
    assert [s["file"] for s in doc["sorties"]] == files
    for s in doc["sorties"]:
        assert s["energy_used_wh"] == pytest.approx(s["energy_planned_wh"], rel=0.02)
    assert doc["analytic_ad_s"] > 1.5 * 199.49  # the swaps: network1's best cycle, no landing
    with pytest.raises(SystemExit) as exc:
        main(["validate", "network1", *files, "--fly-laps", "3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "--fly-laps" in err[0]
    assert _no_stub_left()


def test_validate_refuses_a_mission_the_pack_cannot_fly_before_take_off(tmp_path, capsys):
    quad = tmp_path / "quad.toml"
    quad.write_text("[vehicle]\nbattery_mah = 5000\n")
    whole = tmp_path / "whole.waypoints"
    argv = ["compile", "network1", "--route", "A,B,C,D,C,B", "--laps", "3", "-o", str(whole)]
    with pytest.raises(SystemExit) as exc:
        main(argv)  # no pack declared: compiled
    assert exc.value.code in (0, None)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["validate", "network1", str(whole), "--vehicle", str(quad)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1, err
    assert "needs 90.1 Wh" in err[0] and "50.4 Wh usable" in err[0] and "before take-off" in err[0]
    assert _no_stub_left()


def test_validate_flies_charging_sorties_from_the_base(tmp_path, capsys):
    """``[sorties] base`` and ``charge_w``: compile --sorties, then validate flies the files
    on a stub started at the base; the energy it reads back is the plan's (taking off from
    and landing at home A instead would cost the ~1 km legs to and from C: ~10 %)."""
    scen = tmp_path / "based.toml"
    text = (MISSIONS_DIR / "network1.toml").read_text()
    scen.write_text(
        text + '\n[sorties]\nbase = "C"\n\n[vehicle]\nbattery_mah = 5000\ncharge_w = 400\n'
    )
    out = tmp_path / "m.waypoints"
    argv = ["compile", str(scen), "--route", "A,B,C,D,C,B", "--laps", "2", "-o", str(out)]
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--kinematics", "multicopter", "--sorties", "--json"])
    files = [r["file"] for r in json.loads(capsys.readouterr().out)["sorties"]]
    assert exc.value.code in (0, None) and len(files) == 2
    with pytest.raises(SystemExit) as exc:
        main(["validate", str(scen), *files, "--kinematics", "multicopter", "--json"])
    cap = capsys.readouterr()
    assert exc.value.code in (0, None), cap.err
    doc = json.loads(cap.out)
    assert doc["verdict"] == "PASS" and "charging at 400 W" in " ".join(doc["notes"])
    assert "at C" in " ".join(doc["notes"])
    for s in doc["sorties"]:
        assert s["energy_used_wh"] == pytest.approx(s["energy_planned_wh"], rel=0.02)
    assert _no_stub_left()


def test_part_lap_sorties_fly_each_visiting_some_nodes():
    """A pack too small for a lap: network3 on the default 5 Ah pack flies 2-3 visits per
    sortie; a sortie need not visit every node, the sorties together do."""
    from mavferry.core.scenario import load_scenario

    sc = load_scenario(MISSIONS_DIR / "network3.toml")
    sc = dataclasses.replace(sc, vehicle=VehicleProfile(battery_mah=5000))
    plan = plan_sorties(
        sc, Route.parse("D,C,B,A,F,C,E"), laps=1, flight=scenario_flight(sc, "multicopter")
    )
    assert len(plan.sorties) >= 2 and all(s.visits < 7 for s in plan.sorties)
    files = [f"s{s.number:02d}.waypoints" for s in plan.sorties]
    flown = validate_sorties(
        plan, files=files, flight=scenario_flight(plan.scenario, "multicopter")
    )
    val, flights = flown.validation, flown.flights
    assert val.passed and [f.visits_flown for f in flights] == [s.visits for s in plan.sorties]
    assert _no_stub_left()
