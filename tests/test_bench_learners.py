"""``mavferry bench learners``: the verdict logic and one short real run."""

from __future__ import annotations

import json

import pytest

from mavferry.cli import main
from mavferry.core.route import Route
from mavferry.dtn.metrics import analytic_ad
from mavferry.learners.bench import SEED_RL_S, verdict
from mavferry.learners.benchrun import run, scenario_of
from mavferry.planners.baselines import tsp


def test_scenario_specs():
    assert scenario_of("network1").name == "network1"
    assert scenario_of("random:5:1").n == 5


def test_verdict():
    base = {"scenario": "network1", "nodes": 4, "algo": "td0", "peak_rss_mb": 60.0}
    assert verdict({**base, "vs_tsp": 0.8, "vs_best": 1.01, "train_s": 3.0}) == "ok"
    assert "2% best" in verdict({**base, "vs_tsp": 0.8, "vs_best": 1.03, "train_s": 3.0})
    assert "time" in verdict({**base, "vs_tsp": 0.8, "vs_best": 1.0, "train_s": 31.0})
    assert "RSS" in verdict(
        {**base, "vs_tsp": 0.8, "vs_best": 1.0, "train_s": 1.0, "peak_rss_mb": 200}
    )


def test_verdict_at_scale():
    base = {"scenario": "hot50-s0", "nodes": 50, "algo": "td0", "peak_rss_mb": 90.0}
    ok = {**base, "vs_tsp": 1.0, "vs_best": 1.02, "train_s": 40.0, "covers": True}
    assert verdict(ok) == "ok"
    assert "misses nodes" in verdict({**ok, "covers": False})
    assert ">3% best" in verdict({**ok, "vs_best": 1.031})
    assert "time" in verdict({**ok, "train_s": 61.0})
    assert verdict({**ok, "nodes": 80, "train_s": 170.0}) == "ok"
    assert "RSS" in verdict({**ok, "peak_rss_mb": 1200.0})


def test_scale_scenario_specs():
    assert scenario_of("hot:20:1").name == "hot20-s1"
    assert scenario_of("cluster:14:0").n == 14


def test_worker_summary():
    out = run("td0", "network1", 0, 3)
    assert out["route"] and out["train_s"] > 0 and out["peak_rss_mb"] > 0
    assert out["extraction"] in ("cycle", "best-window")
    assert out["covers"] and out["features"] == "position"


@pytest.mark.slow
def test_bench_learners_json(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "learners", "--algos", "td0", "--episodes", "3", "--random", "", "--json"])
    assert exc.value.code in (0, None)
    doc = json.loads(capsys.readouterr().out)
    assert [r["scenario"] for r in doc["results"]] == [f"network{k}" for k in range(1, 5)]
    # The derived figures are what they say: the seed's Table II time over this run's
    # train time (a 3-episode run proves nothing about speed, so no claim like "> 1"
    # is made here: the full-budget figure is in docs/learners.md), and the AD ratios
    # are the route's analytic AD over TSP's and best-cycle's, recomputed here.
    for r in doc["results"]:
        sc = scenario_of(r["scenario"])
        ad = analytic_ad(sc, Route(tuple(r["route"])))
        assert r["ad_s"] == pytest.approx(ad)
        assert r["vs_tsp"] == pytest.approx(ad / analytic_ad(sc, tsp(sc)))
        assert r["seed_time_ratio"] == pytest.approx(SEED_RL_S[r["scenario"]] / r["train_s"])
