"""--uavs K on evaluate and baselines, [fleet] uavs in a scenario, and their errors."""

from __future__ import annotations

import json

import pytest

from mavferry.cli import main
from mavferry.core.route import Route
from mavferry.core.scenario import ScenarioError, load_scenario
from mavferry.dtn.metrics import analytic_ad


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def with_fleet(missions_dir, tmp_path, value: str):
    text = (missions_dir / "network1.toml").read_text()
    path = tmp_path / "fleet.toml"
    path.write_text(text + f"\n[fleet]\nuavs = {value}\n")
    return path


def test_evaluate_uavs_json(missions_dir, capsys):
    net = str(missions_dir / "network1.toml")
    code, out, _ = run(
        ["evaluate", net, "--route", "A,B,C,D", "--uavs", "2", "--sim-laps", "50", "--json"], capsys
    )
    assert code == 0
    data = json.loads(out)
    (plan,) = data["plans"]
    assert plan["strategy"] == "shared"
    assert plan["routes"] == [["A", "B", "C", "D"]] * 2
    lap = Route.parse("A,B,C,D").lap_time_s(load_scenario(net))
    assert plan["offsets_s"] == pytest.approx([0.0, lap / 2])
    # a tour: the wait halves, the ride stays (test_fleet.py derives it)
    one = analytic_ad(load_scenario(net), Route.parse("A,B,C,D"))
    assert plan["ad_s"] == pytest.approx(one - lap / 4)
    assert data["uavs"] == 2 and plan["ad_s"] > data["lower_bound_s"]


def test_evaluate_two_routes(missions_dir, capsys):
    code, out, _ = run(
        ["evaluate", str(missions_dir / "network1.toml"), "--route", "A,B;B,C,D,C",
         "--sim-laps", "50", "--json"],
        capsys,
    )  # fmt: skip
    assert code == 0
    plan = json.loads(out)["plans"][0]
    assert plan["routes"] == [["A", "B"], ["B", "C", "D", "C"]]
    assert plan["offsets_s"] == [0.0, 0.0]


def test_baselines_uavs_table(missions_dir, capsys):
    code, out, _ = run(
        ["baselines", str(missions_dir / "network1.toml"), "--uavs", "2", "--sim-laps", "50"],
        capsys,
    )
    assert code == 0
    for word in ("2 ferries", "shared", "shared-tsp", "partition"):
        assert word in out


def test_scenario_fleet_table(missions_dir, tmp_path, capsys):
    path = with_fleet(missions_dir, tmp_path, "2")
    assert load_scenario(path).uavs == 2
    assert load_scenario(missions_dir / "network1.toml").uavs == 1
    code, out, _ = run(["evaluate", str(path), "--route", "A,B,C,D", "--sim-laps", "50"], capsys)
    assert code == 0 and "2 ferries" in out


@pytest.mark.parametrize(
    ("value", "message"),
    [("0", "fleet.uavs = 0 must be between 1 and the 4 nodes"),
     ("5", "fleet.uavs = 5 must be between 1"),
     ("1.5", "fleet.uavs = 1.5 is not an integer"),
     ("true", "fleet.uavs = True is not an integer")],
)  # fmt: skip
def test_scenario_fleet_errors(missions_dir, tmp_path, value, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(with_fleet(missions_dir, tmp_path, value))


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["baselines", "--uavs", "0"], "--uavs 0: a fleet needs at least 1 ferry"),
     (["baselines", "--uavs", "5"], "--uavs 5: more ferries than the 4 nodes"),
     (["evaluate", "--route", "A,B;C,D", "--uavs", "3"], "2 routes for --uavs 3"),
     (["evaluate", "--route", "A,B;B,C"], "no ferry visits D"),
     (["evaluate", "--route", "A,B;C,D"], "no chain of routes sharing a node joins A and C")],
)  # fmt: skip
def test_cli_errors(missions_dir, capsys, argv, message):
    argv = [argv[0], str(missions_dir / "network1.toml"), *argv[1:]]
    code, out, err = run(argv, capsys)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1 and not out


def test_bench_fleet_json(capsys):
    argv = ["bench", "fleet", "network3", "--fleet-sizes", "2", "--sim-laps", "20", "--json"]
    code, out, _ = run([*argv, "--no-learner"], capsys)  # the learner's row: test_fleet_learner
    assert code in (0, None)
    rows = [r for r in json.loads(out)["results"] if r["strategy"] != "(all)"]
    assert [r["strategy"].split()[0] for r in rows] == [
        "shared", "shared-tsp", "shared-K", "partition"
    ]  # fmt: skip
    for r in rows:
        assert r["uavs"] == 2 and r["ad_s"] >= r["lower_bound_s"] and r["plan_s"] >= 0
