"""Issue 12's sizes pass the supported input range (issue 15), and the comparison tables
stay within a message budget at those sizes, saying how much they simulate (issue 28)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavferry.core import limits
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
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


def test_a_heavy_row_simulates_a_stated_sample_of_the_messages():
    """Issue 28: a heavy row simulates every asked lap on a thinned sample of the traffic
    within the budget, says how much in the row and the note, and the sample still
    estimates the exact AD."""
    sc = issue_scenario(50, kind="hot")
    row = route_row(sc, "tsp", tsp(sc), seed=0, laps=400, flight=scenario_flight(sc))
    assert row["sim_laps"] == 400
    assert 0 < row["sim_share"] < 1
    assert row["sim_messages"] <= limits.SIM_MESSAGE_BUDGET * 1.01  # Poisson around the budget
    assert row["sim_ad_s"] == pytest.approx(row["ad_s"], rel=0.05)  # still the referee's AD
    note = sim_laps_note([row], 400)
    assert note is not None and "tsp" in note and "sample" in note and "\n" not in note
    assert sim_laps_note([row | {"sim_share": 1.0}], 400) is None


def test_the_issues_200_node_square_loads_and_evaluates_without_a_ceiling(tmp_path):
    """The 200-node square of issue 28 (422 msg/s, ~44 M messages per round-robin lap) was
    refused at loading; now it loads, and its row is exact and sampled."""
    from mavferry.learners.scale_layouts import scale_scenario, scenario_toml

    sc = scale_scenario(200, "square")
    path = tmp_path / "square200.toml"
    path.write_text(scenario_toml(sc))
    loaded = load_scenario(path)
    assert loaded.n == 200 and loaded.total_rate > 400
    route = Route(loaded.ids)  # tsp takes ~25 s at 200 nodes: the scenario order
    row = route_row(
        loaded, "scenario order", route, seed=0, laps=20, flight=scenario_flight(loaded)
    )
    assert math.isfinite(row["ad_s"]) and row["sim_share"] < 1
    assert row["sim_ad_s"] == pytest.approx(row["ad_s"], rel=0.05)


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


def test_a_row_asked_for_too_many_laps_simulates_fewer_and_says_so(network1, monkeypatch):
    """Issue 28: a table row is never a refusal after the work (a learned route's row comes
    after the training): beyond MAX_SIM_VISITS it simulates fewer laps, stated."""
    from mavferry.core.route import Route

    monkeypatch.setattr(limits, "MAX_SIM_VISITS", 6_000)  # the real 2 M takes ~5 s
    r = Route(("A", "B", "C", "D", "C", "B"))
    row = route_row(network1, "r", r, seed=0, laps=10**9, flight=scenario_flight(network1))
    assert (row["sim_laps"] + 3) * 6 <= limits.MAX_SIM_VISITS < (row["sim_laps"] + 4) * 6
    note = sim_laps_note([row], 10**9)
    assert note is not None and f"r {row['sim_laps']} laps" in note


def test_a_rollout_that_never_settles_is_cut_at_a_sampled_window():
    """Above 60 nodes best_window scores the windows from 64 evenly spaced starts: the
    shortest covering one and those closing on their start (issue 28: every window of a
    200-node rollout ran past 4 min in td0's extraction, past 10 min in greedy)."""
    from mavferry.core import route as route_mod
    from mavferry.learners.scale_layouts import scale_scenario
    from mavferry.planners.baselines import greedy

    rng = np.random.default_rng(0)
    seq = [0]
    while len(seq) < 3000:  # a wandering walk over 70 nodes, no repeat in a row
        k = int(rng.integers(70))
        if k != seq[-1]:
            seq.append(k)
    calls = []

    def score(w):
        calls.append(len(w))
        return float(len(w))

    win = route_mod.best_window(seq, 70, score)
    assert win is not None and set(win) == set(range(70)) and win[0] != win[-1]
    assert len(calls) <= route_mod.BEST_WINDOW_STARTS * 20  # not every window (~10^6)
    sc = scale_scenario(80, "square")
    assert set(greedy(sc).nodes) == set(sc.ids)
