"""mavferry run --uavs K: train, plan every fleet strategy, compile K missions, fly, report."""

from __future__ import annotations

import json
import math

import matplotlib.image
import psutil
import pytest
from pymavlink import mavwp

from mavferry.cli import main
from mavferry.core.route import Route
from mavferry.core.scenario import load_scenario
from mavferry.dtn.fleet import FleetPlan, fleet_ad
from mavferry.pipeline import plots
from mavferry.pipeline.run import run_files
from mavferry.pipeline.run_fleet import choose, exchange_nodes, fleet_run_files
from mavferry.planners.fleet import partition, shared_route


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def no_stub_left() -> bool:
    return not [
        p for p in psutil.Process().children(recursive=True) if "sitl_stub" in " ".join(p.cmdline())
    ]


@pytest.mark.sitl
@pytest.mark.slow
def test_run_uavs_2_end_to_end(missions_dir, tmp_path, capsys):
    out = tmp_path / "fleet"
    net = str(missions_dir / "network1.toml")
    argv = ["run", net, "--uavs", "2", "--episodes", "30", "--laps", "10", "--out", str(out)]
    code, stdout, err = run([*argv, "--json"], capsys)
    assert code == 0, (err, stdout[-3000:])  # a failed vehicle's error is in the JSON
    doc = json.loads(stdout)
    assert sorted(p.name for p in out.iterdir()) == sorted(fleet_run_files("td0", 2))
    fl = doc["fleet"]
    # network1 declares no pack: the run flies without energy, and says so in one line
    assert doc["battery_source"] == "none" and doc["energy"]["energy"] == "ignored"
    assert "battery: none declared by the scenario: flying without energy" in err
    # report.json carries the plan: every vehicle's visit timeline over one period
    plan = doc["plan"]
    assert plan["uavs"] == 2 and [len(v["timeline"]) > 0 for v in plan["vehicles"]] == [True] * 2
    assert fl["uavs"] == 2 and doc["verdict"] == fl["flights"]["verdict"] == "PASS"
    # the plan: K routes, K offsets, its AD and strategy, and it is the lowest AD of the rows
    assert len(fl["routes"]) == len(fl["offsets_s"]) == 2
    rows = fl["strategies"]
    assert [r["chosen"] for r in rows].count(True) == 1
    chosen = next(r for r in rows if r["chosen"])
    assert chosen["strategy"] == fl["strategy"] and chosen["routes"] == fl["routes"]
    assert chosen["ad_s"] == fl["ad_s"] == min(r["ad_s"] for r in rows)
    assert {r["strategy"].split(" (")[0] for r in rows} >= {"shared", "shared-tsp", "shared-K"}
    assert any(r["strategy"] == "shared (learned td0 route)" for r in rows) or fl["notes"]
    sc = load_scenario(net)
    plan = FleetPlan(tuple(Route(tuple(r)) for r in fl["routes"]), tuple(fl["offsets_s"]))
    assert fleet_ad(sc, plan).ad_s == pytest.approx(fl["ad_s"], rel=1e-12)
    for r in rows:
        assert r["vs_lower_bound"] == pytest.approx(r["ad_s"] / fl["lower_bound_s"])
        assert r["vs_single_best"] == pytest.approx(r["ad_s"] / fl["single_best"]["ad_s"])
    # the single-ferry best is the best of the single-ferry rows; K = 1 of the table equals it
    single = min(r["ad_s"] for r in doc["routes"] if math.isfinite(r["ad_s"]))
    assert fl["single_best"]["ad_s"] == single
    per_k = {r["uavs"]: r for r in fl["per_k"]}
    assert sorted(per_k) == [1, 2, 3]
    assert per_k[1]["ad_s"] == pytest.approx(single, rel=1e-9)
    assert per_k[2]["flown"] and per_k[2]["ad_s"] == fl["ad_s"]
    assert per_k[1]["ad_s"] > per_k[2]["ad_s"] > per_k[3]["ad_s"] > per_k[3]["lower_bound_s"]
    # two missions, flown: flown vs planned within the validation tolerance, per vehicle too
    fli = fl["flights"]
    assert abs(fli["flown_ad_s"] / fli["planned_ad_s"] - 1) <= fli["tolerance"] == 0.02
    assert [v["vehicle"] for v in fli["vehicles"]] == [1, 2]
    for v, m in zip(fli["vehicles"], fl["missions"]["vehicles"], strict=True):
        assert v["flown_visits"] == v["planned_visits"] > 0 and not v["error"]
        assert abs(v["lap_gap"]) < 0.02 and v["sysid"] == m["sysid"]
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(out / m["mission"])) > 0
    for f, m in enumerate(fl["missions"]["vehicles"]):  # each flies its plan route, rotated
        assert Route(tuple(m["route"])).canonical() == Route(tuple(fl["routes"][f])).canonical()
    assert [r["learned"] for r in rows] == [
        r["strategy"].startswith("shared (learned") for r in rows
    ]
    assert fl["missions"]["vehicles"][1]["altitude_m"] - fl["missions"]["vehicles"][0][
        "altitude_m"
    ] == pytest.approx(10.0)
    img = matplotlib.image.imread(out / "fleet_map.png")
    assert img.shape[0] > 100 and img.shape[1] > 100
    md = (out / "report.md").read_text()
    assert "## A fleet of 2 ferries" in md and "![every vehicle's route](fleet_map.png)" in md
    assert json.loads((out / "report.json").read_text())["fleet"]["strategy"] == fl["strategy"]
    assert no_stub_left()
    # a second run into the same folder refuses to overwrite
    code, _, err = run(argv, capsys)
    assert code == 2 and "already exists (an earlier complete run" in err and "--force" in err


@pytest.mark.sitl
@pytest.mark.slow
def test_run_uavs_1_is_the_single_ferry_run(missions_dir, tmp_path, capsys):
    out = tmp_path / "one"
    code, stdout, err = run(
        ["run", str(missions_dir / "network1.toml"), "--uavs", "1", "--episodes", "20",
         "--out", str(out), "--json"],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(stdout)
    # the single-ferry run, as shipped: network1 declares no pack, one mission, no fleet key
    assert "fleet" not in doc and doc["battery_source"] == "none"
    assert doc["mission"]["files"][0] == "mission.waypoints"
    names = {p.name for p in out.iterdir()}
    assert names <= set(run_files("td0"))
    assert set(doc) == {"sorties", "scenario", "train", "kinematics", "routes", "lower_bound_s",
                        "both_models", "mission", "validation", "verdict", "out_dir", "wall_s",
                        "battery_source", "power_model_extrapolated", "energy", "warnings",
                        "operator"}  # fmt: skip


def with_fleet(missions_dir, tmp_path, value: str):
    path = tmp_path / "fleet.toml"
    path.write_text((missions_dir / "network1.toml").read_text() + f"\n[fleet]\nuavs = {value}\n")
    return path


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--uavs", "0"], "--uavs 0: a fleet needs at least 1 ferry"),
     (["--uavs", "-3"], "--uavs -3: a fleet needs at least 1 ferry"),
     (["--uavs", "5"], "--uavs 5: more ferries than the 4 nodes of scenario 'network1'"),
     (["--uavs", "2", "--connect", "udpin:127.0.0.1:1"], "--uavs 2 needs 2 autopilots"),
     (["--uavs", "2", "--fallback", "best-cycle"], "--uavs 2 --fallback"),
     (["--uavs", "two"], "--uavs")],
)  # fmt: skip
def test_run_uavs_bad_input(missions_dir, tmp_path, capsys, args, message):
    out = tmp_path / "o"
    code, stdout, err = run(["run", str(missions_dir / "network1.toml"), *args, "--out",
                             str(out)], capsys)  # fmt: skip
    assert code == 2, err
    assert message in err and len(err.strip().splitlines()) == 1 and not stdout
    assert not out.exists()  # refused before anything was trained or written


def test_run_reads_fleet_uavs_from_the_scenario(missions_dir, tmp_path, capsys):
    bad = with_fleet(missions_dir, tmp_path, "9")
    code, _, err = run(["run", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and str(bad) in err and "fleet.uavs = 9" in err
    assert len(err.strip().splitlines()) == 1
    two = with_fleet(missions_dir, tmp_path, "2")  # the scenario's K reaches run
    code, _, err = run(["run", str(two), "--fallback", "best-cycle", "--out",
                        str(tmp_path / "o")], capsys)  # fmt: skip
    assert code == 2 and "--uavs 2 --fallback" in err


def test_choose_lowest_first_of_equals():
    rows = [{"strategy": s, "ad_s": a} for s, a in [("a", 70.0), ("b", 65.0), ("c", 65.0),
                                                     ("d", 80.0)]]  # fmt: skip
    pick, why = choose(rows)
    assert pick == 1 and "equal to c" in why and "next a at 70.00 s (+7.7 %)" in why
    pick, why = choose(rows[:1])
    assert pick == 0 and "next" not in why


def test_exchange_nodes_and_fleet_map(missions_dir, tmp_path):
    sc = load_scenario(missions_dir / "network3.toml")
    assert exchange_nodes(shared_route(sc, 2)) == []
    plan = partition(sc, 3)
    exch = exchange_nodes(plan)
    shared = {n for n in sc.ids if sum(n in r.nodes for r in plan.routes) > 1}
    assert exch == sorted(shared) and exch  # the hub of the partition
    path = plots.fleet_map(sc, plan.routes, plan.offsets_s, plan.strategy, tmp_path / "m.png",
                           exchange=exch)  # fmt: skip
    img = matplotlib.image.imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 300


@pytest.mark.sitl
@pytest.mark.slow
def test_run_uavs_a_failed_vehicle_is_named(missions_dir, tmp_path, capsys, monkeypatch):
    from mavferry.pipeline import run_fleet as mod

    real = mod.validate_fleet

    def vehicle_2_answers_as_9(*args, **kwargs):  # vehicle 2's autopilot has another id
        return real(*args, **kwargs, stub_args={2: ("--sysid", "9")})

    monkeypatch.setattr(mod, "validate_fleet", vehicle_2_answers_as_9)
    out = tmp_path / "f"
    code, stdout, err = run(
        ["run", str(missions_dir / "network1.toml"), "--uavs", "2", "--episodes", "5",
         "--laps", "6", "--out", str(out)],
        capsys,
    )  # fmt: skip
    assert code == 1, err
    assert "verdict: FAIL (vehicle 2 failed)" in stdout
    doc = json.loads((out / "report.json").read_text())
    fli = doc["fleet"]["flights"]
    assert doc["verdict"] == "FAIL (vehicle 2 failed)" and fli["failed"] == [2]
    one, two = fli["vehicles"]
    assert one["flown_visits"] == one["planned_visits"] > 0 and not one["error"]
    assert two["flown_visits"] == 0 and "system 9" in two["error"]
    assert "**FAIL (vehicle 2 failed)**" in (out / "report.md").read_text()
    assert no_stub_left()


def test_run_uavs_battery_none_drops_a_declared_pack():
    """--battery none with a fleet: the declared pack is dropped (energy ignored), as the
    single-ferry run does; --battery default takes the SITL quad's pack (one function)."""
    from mavferry.core.scenario import resolve_scenario
    from mavferry.pipeline.sorties import DEFAULT_PACK_MAH, run_battery

    sc = resolve_scenario("network1-quad")
    assert sc.vehicle.usable_wh is not None
    assert run_battery(sc.vehicle, "auto").profile == sc.vehicle
    kept = run_battery(sc.vehicle, "none").profile
    assert kept.usable_wh is None and kept.speed_cap_m_s == sc.vehicle.speed_cap_m_s
    bare = resolve_scenario("network1").vehicle
    assert run_battery(bare, "auto").source == "none"
    assert run_battery(bare, "default").profile.battery_mah == DEFAULT_PACK_MAH
