"""Issue 12's sizes pass the supported input range (issue 15), and the comparison tables
stay within a message budget at those sizes, saying so when they simulate fewer laps."""

from __future__ import annotations

import pytest

from mavferry.core import limits
from mavferry.core.errors import MavferryError
from mavferry.core.scenario import load_scenario
from mavferry.learners.benchrun import issue_scenario
from mavferry.planners.baselines import tsp
from mavferry.planners.compare import route_row, sim_laps_note, sim_laps_within_budget
from mavferry.timing.flight import scenario_flight


def scenario_toml(sc) -> str:
    lines = ["name = 'scale'", "[uav]", "speed_m_s = 20.0", "altitude_m = 40.0"]
    for nd in sc.nodes:
        lines += ["[[nodes]]", f"id = '{nd.id}'", f"lat = {nd.lat_deg!r}", f"lon = {nd.lon_deg!r}"]
    rows = ", ".join("[" + ", ".join(repr(x) for x in row) + "]" for row in sc.rates)
    return "\n".join([*lines, "[traffic]", f"rates = [{rows}]"]) + "\n"


def test_issue12_80_node_scenario_file_loads(tmp_path):
    sc = issue_scenario(80, kind="hot")
    path = tmp_path / "hot80.toml"
    path.write_text(scenario_toml(sc))
    loaded = load_scenario(path)
    assert loaded.n == 80
    assert loaded.rates == sc.rates


def test_more_nodes_than_supported_is_one_line(tmp_path):
    lines = ["name = 'big'", "[uav]", "speed_m_s = 20.0", "altitude_m = 40.0"]
    for k in range(limits.MAX_NODES + 1):
        lines += ["[[nodes]]", f"id = 'N{k}'", f"lat = {41.0 + k * 1e-3}", "lon = -7.75"]
    lines += ["[traffic]", "default_rate = 0.001"]
    path = tmp_path / "big.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(MavferryError, match=rf"at most {limits.MAX_NODES}") as exc:
        load_scenario(path)
    assert "\n" not in str(exc.value)


def test_sim_laps_budget():
    assert sim_laps_within_budget(100.0, 400) == 400
    per_lap = limits.SIM_MESSAGE_BUDGET / 50
    used = sim_laps_within_budget(per_lap, 400)
    assert used < 400 and (used + 1) * per_lap <= limits.SIM_MESSAGE_BUDGET
    # never below the floor, never above what was asked
    assert sim_laps_within_budget(limits.SIM_MESSAGE_BUDGET * 10, 400) == limits.MIN_SIM_LAPS
    assert sim_laps_within_budget(limits.SIM_MESSAGE_BUDGET * 10, 5) == 5


def test_a_heavy_row_simulates_fewer_laps_and_says_so():
    sc = issue_scenario(50, kind="hot")
    row = route_row(sc, "tsp", tsp(sc), seed=0, laps=400, flight=scenario_flight(sc))
    assert row["sim_laps"] < 400
    assert row["sim_ad_s"] == pytest.approx(row["ad_s"], rel=0.05)  # still the referee's AD
    note = sim_laps_note([row], 400)
    assert note is not None and f"tsp {row['sim_laps']}" in note
    assert sim_laps_note([row | {"sim_laps": 400}], 400) is None


def _cli(argv, capsys):
    from mavferry.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    return exc.value.code, capsys.readouterr().err


def test_sortie_laps_are_bounded(tmp_path, capsys):
    code, err = _cli(["compile", "network1-quad", "--route", "A,B,C,D", "--laps", "1001",
                      "--sorties", "-o", str(tmp_path / "m.waypoints")], capsys)  # fmt: skip
    assert code == 2 and "at most 1,000 laps" in err and err.count("\n") == 1
    assert not list(tmp_path.iterdir())


def test_fleet_separation_is_bounded(tmp_path, capsys):
    code, err = _cli(["compile", "network1", "--route", "A,B,C,D", "--uavs", "2",
                      "--separation-m", "1e9", "-o", str(tmp_path / "f.waypoints")], capsys)  # fmt: skip
    assert code == 2 and "above the supported" in err and err.count("\n") == 1


def test_fleet_rows_simulate_within_the_budget(network1):
    from mavferry.core.route import Route
    from mavferry.dtn.fleet import FleetPlan
    from mavferry.planners.fleet import even_offsets, fleet_row

    r = Route(("A", "B", "C", "D", "C", "B"))
    plan = FleetPlan((r, r), even_offsets(r, network1, 2), "shared")
    row = fleet_row(network1, plan, single_best_s=96.2, seed=0, laps=10**9)
    assert limits.MIN_SIM_LAPS <= row["sim_laps"] < 10**9
    assert row["sim_ad_s"] == pytest.approx(row["ad_s"], rel=0.05)
