"""Plans (issue 22): K vehicles with sorties and swaps, scored exactly, flown, re-read.

The fleet-with-battery plan is re-scored here by an independent computation over the
timelines that report.json carries (a forward earliest-arrival scan per message on a
grid of generation times), not by the referee."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario, resolve_scenario
from mavferry.dtn.plan import plan_ad, simulate_plan
from mavferry.mission.plan import battery_fleet
from mavferry.mission.sorties import plan_sorties
from mavferry.pipeline.plan import PLAN_MANIFEST, load_plan, write_plan
from mavferry.timing.flight import scenario_flight

ROUTE = Route.parse("A,B,C,D,C,B")
#: run network1-quad --kinematics multicopter: the single quadcopter's AD with swaps (flown).
SINGLE_QUAD_AD_S = 364.7


@pytest.fixture(scope="module")
def quad() -> Scenario:
    return resolve_scenario("network1-quad")


@pytest.fixture(scope="module")
def two(quad):
    return battery_fleet(quad, ROUTE, 2, scenario_flight(quad, "multicopter"), strategy="shared")


def independent_ad(scenario: Scenario, plan_doc: dict, grid: int = 300) -> float:
    """The AD of the periodic timelines in ``plan_doc`` (report.json's ``plan``), computed
    without the referee: for each pair i→j with traffic, messages generated at ``grid``
    evenly spaced instants of one period each follow the earliest chain of visits (a store at
    every node, hand-overs allowed) to j."""
    period = plan_doc["period_s"]
    visits = []  # (t, node, vehicle) over several periods
    for v in plan_doc["vehicles"]:
        assert v["period_s"] == pytest.approx(period, rel=1e-9)
        for t, node in v["timeline"]:
            for m in range(-1, 6):
                visits.append((t + m * period, node, v["vehicle"]))
    visits.sort()
    ids = scenario.ids
    lam = scenario.rate_matrix
    total, acc = 0.0, 0.0
    for i, src in enumerate(ids):
        for j, dst in enumerate(ids):
            if lam[i, j] <= 0:
                continue
            delays = []
            for q in range(grid):
                g = (q + 0.5) * period / grid
                have = {("node", src)}
                arrival = math.inf
                k = 0
                while k < len(visits) and math.isinf(arrival):
                    t0 = visits[k][0]
                    if t0 <= g:  # visits before (or at) the generation instant carry nothing
                        k += 1
                        continue
                    same = [x for x in visits[k:] if x[0] == t0]
                    for _ in range(2):  # simultaneous visits exchange both ways
                        for _, node, veh in same:
                            if ("node", node) in have or ("uav", veh) in have:
                                have |= {("node", node), ("uav", veh)}
                                if node == dst:
                                    arrival = t0
                    k += len(same)
                delays.append(arrival - g)
            acc += lam[i, j] * sum(delays) / grid
            total += lam[i, j]
    return acc / total


def test_one_vehicle_is_the_single_ferry_sortie_plan(quad):
    fl = scenario_flight(quad, "multicopter")
    one = battery_fleet(quad, ROUTE, 1, fl, strategy="shared")
    single = plan_sorties(quad, ROUTE, laps=4, flight=fl)
    assert one.ad.periodic and one.ad.ad_s == pytest.approx(single.ad_s, rel=1e-12)
    assert one.plan.period_s == pytest.approx(single.cycle_s, rel=1e-12)


def test_two_quadcopters_with_swaps_beat_three_quarters_of_one(two):
    """Issue 22's target: AD with the downtime ≤ 0.75 × the single quad's (364.7 s)."""
    plan = two.plan
    assert two.ad.periodic and two.ad.ad_s <= 0.75 * SINGLE_QUAD_AD_S
    assert plan.airborne_always()  # staggered: one ferry is always flying
    assert plan.sorties == 2 and [v.altitude_m for v in plan.vehicles] == [40.0, 50.0]
    assert plan.vehicles[0].period_s == plan.vehicles[1].period_s == plan.period_s
    for v in plan.vehicles:
        for s in v.sorties:
            assert s.energy_wh <= 50.4 + 1e-9 and s.downtime_s >= 120.0  # the pack, the swap


def test_the_plan_is_rescored_by_an_independent_computation(quad, two):
    doc = json.loads(json.dumps(two.plan.to_json()))  # what report.json carries
    ref = plan_ad(quad, two.plan).ad_s
    assert independent_ad(quad, doc) == pytest.approx(ref, rel=0.01)
    sim = simulate_plan(quad, two.plan, periods=60, seed=1)
    assert abs(sim.ad_s - ref) < 3 * sim.ci95_s


def test_staggering_matters(quad, two):
    """Both vehicles in phase: the downtime is not covered, the AD is worse."""
    together = dataclasses.replace(
        two.plan, vehicles=tuple(dataclasses.replace(v, offset_s=0.0) for v in two.plan.vehicles)
    )
    assert not together.airborne_always()
    assert plan_ad(quad, together).ad_s > 1.2 * two.ad.ad_s


def test_a_written_plan_is_read_back_from_its_files(quad, two, tmp_path):
    fl = scenario_flight(quad, "multicopter")
    write_plan(tmp_path, two, fl.profile)
    doc = json.loads((tmp_path / PLAN_MANIFEST).read_text())
    assert [s["mission"] for v in doc["vehicles"] for s in v["sorties"]] == [
        "v1-s01.waypoints", "v2-s01.waypoints"
    ]  # fmt: skip
    back = load_plan(tmp_path / PLAN_MANIFEST, quad)  # the visits from the files' items
    assert plan_ad(quad, back.plan).ad_s == pytest.approx(back.manifest_ad_s, rel=1e-9)
    assert [v.offset_s for v in back.plan.vehicles] == [v.offset_s for v in two.plan.vehicles]
    assert back.flight.kinematics == "multicopter" and back.flight.profile.battery_mah == 5000
    with pytest.raises(MavferryError, match="already exists"):
        write_plan(tmp_path, two, fl.profile)


def test_a_plan_records_its_wind_and_is_flown_in_it(quad, two, tmp_path):
    """plan.json records the wind it was planned in; load_plan uses it, saying so when the
    scenario's differs, and an older manifest without one flies the scenario's, said so."""
    from mavferry.core.wind import make_wind

    fl = scenario_flight(quad, "multicopter")
    wind = make_wind(1.0, 270.0, source="option", where="--wind")
    write_plan(tmp_path, two, fl.profile, wind=wind)
    path = tmp_path / PLAN_MANIFEST
    doc = json.loads(path.read_text())
    assert doc["wind"]["speed_m_s"] == 1.0 and doc["wind"]["from_deg"] == 270.0
    back = load_plan(path, quad)  # the scenario is calm
    assert back.flight.wind == wind
    assert len(back.notes) == 1 and "1 m/s from 270°" in back.notes[0] and "calm" in back.notes[0]
    same = load_plan(path, dataclasses.replace(quad, wind=wind))
    assert same.notes == () and same.flight.wind == wind
    del doc["wind"]
    path.write_text(json.dumps(doc))
    old = load_plan(path, quad)
    assert old.flight.wind == quad.wind and "records no wind" in old.notes[0]
    doc["wind"] = {"speed_m_s": "fast"}
    path.write_text(json.dumps(doc))
    with pytest.raises(MavferryError, match=r"plan.json: wind: speed_m_s must be a number"):
        load_plan(path, quad)


def test_bad_manifests_are_refused_in_one_line(quad, tmp_path):
    path = tmp_path / PLAN_MANIFEST
    path.write_text(json.dumps({"pack": {"battery_mah": 5000, "volts": 3}, "vehicles": []}))
    with pytest.raises(MavferryError, match=r"plan.json: pack.volts is not a pack field"):
        load_plan(path, quad)
    path.write_text(json.dumps({"pack": {}, "kinematics": "multicopter", "vehicles": [{}]}))
    with pytest.raises(MavferryError, match=r"vehicles\[0\]: altitude_m must be a number"):
        load_plan(path, quad)


def _cli(argv, capsys):
    from mavferry.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


@pytest.mark.sitl
def test_validate_plan_flies_the_whole_operation(quad, two, tmp_path, capsys):
    write_plan(tmp_path, two, scenario_flight(quad, "multicopter").profile)
    code, stdout, err = _cli(
        ["validate", "network1-quad", "--plan", str(tmp_path / PLAN_MANIFEST), "--json"], capsys
    )
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["verdict"] == "PASS" and doc["periods_flown"] == 3 and abs(doc["gap"]) < 0.01
    assert doc["manifest_ad_s"] == pytest.approx(two.ad.ad_s) == doc["referee_ad_s"]
    assert [v["sorties_flown"] for v in doc["vehicles"]] == [3, 3]
    assert all(v["visits_flown"] == v["visits_planned"] == 18 for v in doc["vehicles"])
    code, _, err = _cli(
        ["validate", "network1-quad", "--plan", str(tmp_path / PLAN_MANIFEST), "--connect",
         "udpin:127.0.0.1:14550"], capsys,
    )  # fmt: skip
    assert code == 2 and "--uavs 2 needs 2 autopilots" in err and len(err.splitlines()) == 1


@pytest.mark.slow
@pytest.mark.sitl
def test_run_two_quadcopters_with_their_packs(quad, tmp_path, capsys):
    """Issue 22: run network1-quad --uavs 2 --kinematics multicopter plans two quads with
    their 5 Ah sorties and swaps, flies every sortie of both, PASSes; report.json's plan
    re-scores independently."""
    out = tmp_path / "two"
    code, stdout, err = _cli(
        ["run", "network1-quad", "--uavs", "2", "--kinematics", "multicopter", "--episodes",
         "20", "--laps", "6", "--out", str(out), "--json"], capsys,
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["verdict"] == "PASS" and doc["battery_source"] == "scenario"
    fl, plan = doc["fleet"], doc["plan"]
    assert fl["ad_s"] <= 0.75 * SINGLE_QUAD_AD_S and plan["airborne_always"]
    assert fl["flights"]["kind"] == "sorties" and abs(fl["flights"]["gap"]) <= 0.02
    flown = fl["flights"]["vehicles"]
    assert all(v["visits_flown"] == v["visits_planned"] > 0 for v in flown)
    assert independent_ad(quad, plan) == pytest.approx(fl["ad_s"], rel=0.01)
    md = (out / "report.md").read_text()
    assert (out / PLAN_MANIFEST).is_file() and "Each vehicle's schedule" in md
    # the operator section says which sortie files each vehicle flies, in order
    top = md.split("## Learned route")[0]
    assert f"**Fleet average delay (AD): {fl['ad_s']:.1f} s**" in top and PLAN_MANIFEST in top
    for v in plan["vehicles"]:
        row = next(ln for ln in top.splitlines() if ln.startswith(f"| {v['vehicle']} | +"))
        assert all(f"`{x['mission']}`" in row for x in v["sorties"])


def test_too_few_periods_are_refused_before_anything_flies(quad, two):
    from mavferry.pipeline.plan import fly_plan
    from mavferry.pipeline.validate import FlyOptions

    missions = [tuple(s.compiled.mission for s in v) for v in two.sorties]
    with pytest.raises(MavferryError, match=r"overlap too little.*fly more periods"):
        fly_plan(quad, two.plan, missions, scenario_flight(quad, "multicopter"),
                 FlyOptions(connect="udpout:127.0.0.1:9;udpout:127.0.0.1:9"), periods=2)  # fmt: skip
