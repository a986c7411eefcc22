"""``mavferry simulate`` and ``bench adaptive``: JSON, a saved model, clean errors (issue 18)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mavferry.cli import main
from mavferry.core.scenario import load_scenario
from mavferry.dtn.metrics import analytic_ad
from mavferry.planners.online import oracle_cycle


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_simulate_fixed_json_matches_the_analytic_ad(missions_dir, capsys):
    code, out, _ = run(
        ["simulate", "network1", "--duration-h", "8", "--seed", "2", "--json"], capsys
    )
    assert code == 0
    data = json.loads(out)
    for key in ("ad_s", "ad_ci95_s", "delivery_ratio", "lost", "train_s", "decide_ms_max"):
        assert key in data
    assert data["controller"] == "fixed" and data["knowledge"] == "full" and data["train_s"] is None
    sc = load_scenario(missions_dir / "network1.toml")
    oracle = oracle_cycle(sc)
    assert data["oracle_route"] == list(oracle.nodes)
    assert abs(data["ad_s"] - analytic_ad(sc, oracle)) <= data["ad_ci95_s"]
    assert data["lost"] == 0


def test_simulate_td0_trains_or_loads_a_model(tmp_path, capsys):
    from mavferry.learners import td0

    sc = load_scenario("missions/network1-onoff.toml")
    res = td0.train(td0.TD0Config(episodes=10, seed=0), sc)
    res.agent.save(tmp_path)
    argv = ["simulate", "missions/network1-onoff.toml", "--controller", "td0", "--knowledge",
            "beacons", "--duration-h", "0.5", "--from", str(tmp_path), "--json"]  # fmt: skip
    code, out, _ = run(argv, capsys)
    assert code == 0
    a = json.loads(out)
    assert a["controller"] == "td0" and a["knowledge"] == "beacons" and a["train_s"] is None
    code, out, _ = run(argv, capsys)
    b = json.loads(out)
    for d in (a, b):
        del d["decide_ms_mean"], d["decide_ms_max"]
    assert a == b  # same seed, same flight (timings aside)
    code, out, _ = run([*argv[:-3], "--episodes", "10", "--json"], capsys)  # trained first
    b = json.loads(out)
    assert code == 0 and b["train_s"] > 0 and np.isfinite(b["ad_s"])


def test_simulate_table(capsys):
    code, out, _ = run(
        ["simulate", "network1-outage", "--controller", "replan", "--duration-h", "1.2"], capsys
    )
    assert code == 0 and "network1-outage: replan with full knowledge" in out and "lost" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "nosuch"], "nosuch: no such scenario file"),
        (
            ["simulate", "network1", "--controller", "td0", "--from", "/nonexistent"],
            "no saved model",
        ),
        (["simulate", "network1", "--from", "/tmp"], "--from: only for a learning controller"),
        (
            ["simulate", "network1", "--duration-h", "1", "--warmup-s", "3600"],
            "--warmup-s 3600.0: must be in",
        ),
        (
            ["simulate", "network1", "--controller", "td0", "--episodes", "0"],
            "simulate: Invalid value for '--episodes'",
        ),
        (["simulate", "network1", "--duration-h", "5000"], "would generate ~21,604,320 messages"),
    ],
)
def test_simulate_bad_input(argv, message, capsys):
    code, _, err = run(argv, capsys)
    assert code == 2
    assert err.startswith("mavferry: error: ") and message in err and err.count("\n") == 1


def test_simulate_model_of_another_scenario(tmp_path, missions_dir, capsys):
    from mavferry.learners import td0

    res = td0.train(
        td0.TD0Config(episodes=2, max_steps=10), load_scenario(missions_dir / "network3.toml")
    )
    res.agent.save(tmp_path)
    code, _, err = run(
        ["simulate", "network1", "--controller", "td0", "--from", str(tmp_path)], capsys
    )
    assert code == 2 and "not on 'network1'" in err


def test_bench_adaptive_rows():
    from mavferry.pipeline.simulate import bench_adaptive

    sc = load_scenario("missions/network1-outage.toml")
    rows = bench_adaptive(
        [sc], hours=1.5, modes=("full", "beacons"), controllers=("fixed", "replan")
    )
    assert [(r["knowledge"], r["controller"]) for r in rows] == [
        ("full", "fixed"), ("full", "replan"), ("beacons", "fixed"), ("beacons", "replan")]  # fmt: skip
    assert rows[0]["vs_fixed"] == 0.0 and rows[0]["ad_s"] == rows[2]["ad_s"]
    assert all(r["lost"] == 0 for r in rows)


def test_a_fleet_is_refused(tmp_path, missions_dir, capsys):
    text = (missions_dir / "network1.toml").read_text() + "\n[fleet]\nuavs = 2\n"
    path = tmp_path / "fleet.toml"
    path.write_text(text)
    code, _, err = run(["simulate", str(path)], capsys)
    assert code == 2 and "fleet.uavs = 2: the online ferry" in err and err.count("\n") == 1


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--episodes", "5"], "--episodes: only when a learning controller"),
        (["--online-episodes", "5"], "--online-episodes: only when td0"),
        (["--controller", "dqn", "--online-episodes", "5"], "--online-episodes: only when td0"),
        (["--beacon-period-s", "5"], "only with --knowledge beacons"),
        (["--knowledge", "observed", "--beacon-delay-s", "9"], "only with --knowledge beacons"),
    ],
)
def test_options_without_effect_are_refused(extra, says, capsys):
    """An option the chosen controller or knowledge would ignore is one line, exit 2, not a
    run that silently differs from what was asked."""
    code, _, err = run(["simulate", "network1", "--duration-h", "1", *extra], capsys)
    assert code == 2 and says in err and err.count("\n") == 1, err


def test_bench_adaptive_json(capsys):
    """``bench adaptive SCENARIO --json``: one row per knowledge × controller on the same
    traffic, and the on/off regimes' table (pipeline.benches.AdaptiveBench)."""
    argv = ["bench", "adaptive", "network2-onoff", "--duration-h", "0.05", "--online-episodes", "0"]
    code, out, _ = run([*argv, "--json"], capsys)
    doc = json.loads(out)
    assert code in (0, None) and (doc["bench"], doc["hours"], doc["seed"]) == ("adaptive", 0.05, 0)
    cells = [(r["knowledge"], r["controller"]) for r in doc["results"]]
    assert cells == [
        (k, c) for k in ("full", "observed", "beacons") for c in ("fixed", "replan", "td0")
    ]
    fixed = [r["ad_s"] for r in doc["results"] if r["controller"] == "fixed"]
    assert len(set(fixed)) == 1 and all(r["scenario"] == "network2-onoff" for r in doc["results"])
    (regime,) = doc["regimes"]
    assert regime["gain"] == pytest.approx(1 - regime["regime_ad_s"] / regime["fixed_ad_s"])
