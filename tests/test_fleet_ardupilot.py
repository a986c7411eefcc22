"""A fleet against ArduPilot itself: two ArduCopter SITL instances flown together.

``validate --uavs 2 --connect URL1;URL2`` on a compiled two-vehicle plan of network1
(10 m/s, the shared route A,B,C,D,C,B at half a lap apart, ``--kinematics multicopter``):
each instance on its own free ``-I N`` in its own folder, its system id set at boot by a
second defaults file (``MAV_SYSID 1`` / ``2``: this build's name for SYSID_THISMAV), both
at ``--speedup 40``, stopped by PID at teardown, also on failure. Skipped, with the reason, where the binary is absent.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_ardupilot import BINARY, ROOT, ArduCopter, mavferry, scenario_10ms

pytestmark = [
    pytest.mark.ardupilot,
    pytest.mark.skipif(
        not BINARY.is_file(),
        reason=f"ArduCopter SITL not found at {BINARY} (../shared/ardupilot/arducopter)",
    ),
]


@pytest.fixture
def two_copters(tmp_path: Path) -> Iterator[tuple[ArduCopter, ArduCopter]]:
    taken: set[int] = set()
    copters = [ArduCopter(tmp_path / f"sitl{s}", s, taken) for s in (1, 2)]
    try:
        for c in copters:
            c.start()
        yield copters[0], copters[1]
    finally:
        for c in copters:
            c.stop()
        assert all(c.proc is None for c in copters)


@pytest.mark.slow
def test_validate_two_arducopters_passes_within_2_percent(two_copters, tmp_path):
    a, b = two_copters
    sc = scenario_10ms(tmp_path, 1)
    out = tmp_path / "fleet.waypoints"
    c = mavferry("compile", str(sc), "--uavs", "2", "--route", "A,B,C,D,C,B", "--laps", "4",
                 "--kinematics", "multicopter", "-o", str(out))  # fmt: skip
    assert c.returncode == 0, c.stderr
    t0 = time.monotonic()
    p = mavferry("validate", str(sc), str(tmp_path / "plan.json"), "--uavs", "2",
                 "--connect", f"{a.url};{b.url}", "--timeout-s", "20", "--json",
                 timeout=300)  # fmt: skip
    wall = time.monotonic() - t0
    assert p.returncode in (0, 1), p.stderr[-3000:]
    res = json.loads(p.stdout)
    print(json.dumps({k: res[k] for k in ("planned_ad_s", "flown_ad_s", "gap", "verdict",
                                          "wall_s")}), f"wall {wall:.1f} s")  # fmt: skip
    for v in res["vehicles"]:
        print(json.dumps(v))
    assert res["kinematics"] == "multicopter"  # the default with --connect to multirotors
    assert [v["sysid"] for v in res["vehicles"]] == [1, 2]
    assert all(v["autopilot"].startswith("ArduPilot") for v in res["vehicles"]), res
    assert res["verdict"] == "PASS" and abs(res["gap"]) < 0.02, res
    for v in res["vehicles"]:
        assert v["flown_visits"] == v["planned_visits"] == 24 and not v["error"], v
        assert abs(v["lap_gap"]) < 0.02 and abs(v["gap"]) < 0.02, v


@pytest.mark.slow
def test_locked_hand_over_plan_on_two_arducopters_passes(two_copters, tmp_path):
    """Two routes, a hand-over at B: compile locks the laps (B,C,D,C slowed to 9.59 m/s so
    that it laps exactly twice the shuttle A,B) and picks the phase; flown on two real
    ArduCopters the phase holds and the fleet AD is within 2 % of the plan."""
    a, b = two_copters
    sc = scenario_10ms(tmp_path, 1)
    out = tmp_path / "ho.waypoints"
    c = mavferry("compile", str(sc), "--uavs", "2", "--route", "A,B;B,C,D,C", "--duration-s",
                 "1200", "--kinematics", "multicopter", "-o", str(out))  # fmt: skip
    assert c.returncode == 0, c.stderr
    manifest = json.loads((tmp_path / "plan.json").read_text())
    assert manifest["strategy"] == "given locked" and manifest["speeds_m_s"][1] < 10.0
    p = mavferry("validate", str(sc), str(tmp_path / "plan.json"), "--uavs", "2",
                 "--connect", f"{a.url};{b.url}", "--timeout-s", "20", "--json",
                 timeout=300)  # fmt: skip
    assert p.returncode in (0, 1), p.stderr[-3000:]
    res = json.loads(p.stdout)
    print(json.dumps({k: res[k] for k in ("planned_ad_s", "flown_ad_s", "gap", "wall_s")}))
    for v in res["vehicles"]:
        print(json.dumps(v))
    assert res["verdict"] == "PASS" and abs(res["gap"]) < 0.02, res
    assert [v["route"] for v in res["vehicles"]] == [["A", "B"], ["B", "C", "D", "C"]]
    for v in res["vehicles"]:
        assert v["flown_visits"] == v["planned_visits"] and abs(v["lap_gap"]) < 0.01, v


@pytest.mark.slow
def test_a_copter_that_dies_mid_flight_is_named_and_the_other_reported(two_copters, tmp_path):
    """SITL 2 is killed (by its PID) while both fly: vehicle 2 fails (its link goes silent),
    vehicle 1 is followed to the end and reported, and the verdict names vehicle 2."""
    a, b = two_copters
    sc = scenario_10ms(tmp_path, 1)
    out = tmp_path / "fleet.waypoints"
    c = mavferry("compile", str(sc), "--uavs", "2", "--route", "A,B,C,D,C,B", "--laps", "3",
                 "--kinematics", "multicopter", "-o", str(out))  # fmt: skip
    assert c.returncode == 0, c.stderr
    cmd = [sys.executable, "-m", "mavferry", "validate", str(sc),
           str(tmp_path / "plan.json"), "--uavs", "2", "--connect", f"{a.url};{b.url}",
           "--timeout-s", "20", "--json"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200"}
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          cwd=ROOT, env=env) as proc:  # fmt: skip
        try:
            # boots, uploads and arming take ~5-10 s of wall time, the 3 laps ~25-35 s: at
            # 18 s vehicle 2 is in the air (its flown visits are printed, to see)
            time.sleep(18.0)
            b.stop()
            stdout, stderr = proc.communicate(timeout=240)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 1 and stdout, (proc.returncode, stdout[-2000:], stderr[-3000:])
    res = json.loads(stdout)
    v1, v2 = res["vehicles"]
    print(json.dumps({k: res[k] for k in ("verdict", "failed", "flown_ad_s", "notes")}))
    print(json.dumps(v2))
    assert res["failed"] == [2] and res["verdict"] == "FAIL (vehicle 2 failed)", res
    assert v1["flown_visits"] == v1["planned_visits"] == 18 and not v1["error"], v1
    assert v2["flown_visits"] < v2["planned_visits"] and v2["error"], v2


@pytest.mark.slow
@pytest.mark.timeout(900)  # six take-offs and landings (measured 7 min at load 16 here)
def test_a_battery_plan_on_two_arducopters_passes_within_2_percent(two_copters, tmp_path):
    """Issue 22: two quadcopters with 5 Ah packs (network1 at 10 m/s: one-lap sorties, 120 s
    swaps, staggered half a period apart), ``validate --plan plan.json --connect 'A;B'``:
    every sortie of both vehicles flown on its own ArduCopter SITL (3 periods: the fewest
    whose common window is not empty for one-lap sorties), the fleet AD across the swaps
    within 2 % of the planned."""
    import dataclasses

    from mavferry.core.route import Route
    from mavferry.core.scenario import load_scenario
    from mavferry.core.vehicle import VehicleProfile
    from mavferry.mission.plan import battery_fleet
    from mavferry.pipeline.plan import PLAN_MANIFEST, write_plan
    from mavferry.timing.flight import scenario_flight

    a, b = two_copters
    path = scenario_10ms(tmp_path, 1)
    sc = dataclasses.replace(load_scenario(path), vehicle=VehicleProfile(battery_mah=5000))
    fleet = battery_fleet(sc, Route.parse("A,B,C,D,C,B"), 2, scenario_flight(sc, "multicopter"),
                          strategy="shared")  # fmt: skip
    assert fleet.plan.airborne_always() and fleet.plan.sorties == 2
    write_plan(tmp_path / "plan", fleet, sc.vehicle)
    t0 = time.monotonic()
    p = mavferry("validate", str(path), "--plan", str(tmp_path / "plan" / PLAN_MANIFEST),
                 "--connect", f"{a.url};{b.url}", "--timeout-s", "20", "--json",
                 timeout=880)  # fmt: skip
    wall = time.monotonic() - t0
    assert p.returncode in (0, 1), p.stderr[-3000:]
    res = json.loads(p.stdout)
    print(json.dumps({k: res[k] for k in ("referee_ad_s", "planned_ad_s", "flown_ad_s", "gap",
                                          "wall_s")}), f"wall {wall:.1f} s")  # fmt: skip
    for v in res["vehicles"]:
        print(json.dumps({k: v[k] for k in v if k != "flights"}))
    assert all(v["autopilot"].startswith("ArduPilot") for v in res["vehicles"]), res
    for v in res["vehicles"]:
        assert v["sorties_flown"] == 3 and v["visits_flown"] == v["visits_planned"] == 18, v
    assert res["verdict"] == "PASS" and abs(res["gap"]) < 0.02, res
