"""``mavferry bench scale`` (issue 28): generated layouts, commands as child processes,
growth exponents, and one-line refusals of bad flags."""

from __future__ import annotations

import json
import math

import pytest

from mavferry.core.errors import MavferryError
from mavferry.core.scenario import load_scenario
from mavferry.learners.scale_layouts import FAMILIES, scale_scenario, scenario_toml
from mavferry.pipeline.scale_bench import (
    CommandRun,
    _record,
    growth_exponents,
    parse_layouts,
    parse_sweep,
    recorded_rows,
    same_settings,
)


@pytest.mark.parametrize("family", FAMILIES)
def test_layouts_round_trip_and_keep_legs_near_a_km(tmp_path, family):
    sc = scale_scenario(60, family)
    path = tmp_path / "s.toml"
    path.write_text(scenario_toml(sc))
    back = load_scenario(path)
    assert back.rates == sc.rates and back.n == 60
    d = back.distance_m + 1e12 * (back.distance_m == 0)
    nearest = d.min(axis=1)
    assert 100 < float(nearest.mean()) < 1500  # sparse but not empty: legs of a km or so
    assert back.total_rate == pytest.approx(0.01 * 60 * 59 + 3 * 59 * 0.04)


def test_growth_exponents_fit_a_power_law():
    rows = [CommandRun(f"square{n}-s0", n, "evaluate", 0, 0.5 * n**1.5, 1.0, "", ())
            for n in (50, 100, 200)]  # fmt: skip
    rows.append(CommandRun("square400-s0", 400, "evaluate", None, 9e9, 1.0, "timeout", ()))
    got = growth_exponents(rows, "square")
    assert got["evaluate"] == pytest.approx(1.5)
    assert "train" not in got
    # CPU less the start-up: a command of 0.5 N^1.5 s of work on top of 2 s of imports
    cpu = [CommandRun(f"square{n}-s0", n, "train", 0, 1.0, 100.0 * n, "", (), 2.0 + 0.5 * n**1.5)
           for n in (50, 100, 200)]  # fmt: skip
    start = CommandRun("startup", 0, "startup", 0, 1.0, 50.0, "", (), 2.0)
    assert growth_exponents(cpu, "square", "cpu_s", startup=start)["train"] == pytest.approx(1.5)
    assert growth_exponents(cpu, "square", "cpu_s")["train"] < 1.5  # flattened without it
    assert growth_exponents(cpu, "square", "peak_rss_mb")["train"] == pytest.approx(1.0)


def test_rows_recorded_in_earlier_runs_join_the_fit(tmp_path):
    for n, cpu in ((50, 1.0), (100, 9.0), (100, 4.0), (200, math.nan)):  # 100 measured twice
        _record(tmp_path, CommandRun(f"square{n}-s0", n, "train", 0, cpu, 10.0, "", ("x",), cpu))
    rows = recorded_rows(tmp_path)
    assert sorted((r.nodes, r.wall_s) for r in rows if r.nodes < 200) == [(50, 1.0), (100, 4.0)]
    assert math.isnan(next(r.cpu_s for r in rows if r.nodes == 200))
    assert growth_exponents(rows, "square")["train"] == pytest.approx(2.0)  # nan left out
    with (tmp_path / "results.jsonl").open("a") as fh:
        fh.write('{"layout": "square400-s0", "nodes": 4')  # a bench killed mid-line
    assert len(recorded_rows(tmp_path)) == len(rows)


def test_rows_of_other_seeds_or_laps_stay_out_of_the_fit():
    def row(n: int, seed: int, laps: int, wall: float) -> CommandRun:
        argv = ("train", f"square{n}-s{seed}.toml", "--seed", str(seed), "--sim-laps", str(laps))
        return CommandRun(f"square{n}-s{seed}", n, "train", 0, wall, 1.0, "", argv)

    now = [row(200, 0, 400, 4.0)]
    recorded = [row(50, 0, 400, 0.25), row(100, 0, 20, 99.0), row(100, 1, 400, 99.0), *now]
    fitted = same_settings(recorded, now)
    assert [r.nodes for r in fitted] == [50, 200]
    assert growth_exponents(fitted, "square")["train"] == pytest.approx(2.0)


def test_sweep_is_one_familys_sizes():
    assert parse_sweep("valley:50, 100,200") == [("valley", 50), ("valley", 100), ("valley", 200)]
    for bad in ("cube:50", "square:50,x", "square:3", "50,100"):
        with pytest.raises(MavferryError, match="--sweep") as exc:
            parse_sweep(bad)
        assert "\n" not in str(exc.value)


def test_bad_layouts_are_one_line():
    assert parse_layouts("square:50, valley:100") == [("square", 50), ("valley", 100)]
    for bad in ("cube:50", "square:x", "square:2"):
        with pytest.raises(MavferryError, match="--layouts") as exc:
            parse_layouts(bad)
        assert "\n" not in str(exc.value)


def test_bench_scale_runs_commands_as_a_user_does(tmp_path, capsys):
    from mavferry.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["bench", "scale", "--out", str(tmp_path), "--layouts", "square:6",
              "--commands", "evaluate,compile", "--sim-laps", "20", "--json"])  # fmt: skip
    assert exc.value.code in (0, None)
    doc = json.loads(capsys.readouterr().out)
    rows = {r["command"]: r for r in doc["results"]}
    assert set(rows) == {"evaluate", "compile"}
    assert all(
        r["exit_code"] == 0 and r["peak_rss_mb"] > 10 and r["cpu_s"] > 0.1 for r in rows.values()
    )
    assert "multicopter" in rows["evaluate"]["detail"] and "sorties" in rows["compile"]["detail"]
    assert math.isfinite(doc["load_avg"][0])
    assert doc["startup"]["exit_code"] == 0 and doc["startup"]["cpu_s"] > 0.1
    assert set(doc["growth_exponents"]["square"]) == {"wall_s", "cpu_s", "peak_rss_mb"}
    assert doc["growth_left_out"] == 0
    assert (tmp_path / "square6-s0" / "mission-s01.waypoints").exists()
