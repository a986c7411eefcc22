"""``mavferry run``'s comparison of online controllers (issue 18, item 5): the grid of
controllers × knowledge, AD over time, the report section, and the option checks."""

from __future__ import annotations

import json
import math

import matplotlib.image
import numpy as np
import pytest

from mavferry.cli import main
from mavferry.core.errors import MavferryError
from mavferry.core.scenario import load_scenario, resolve_scenario
from mavferry.dtn.online import KNOWLEDGE_MODES, OnlineSim, run
from mavferry.learners import registry
from mavferry.pipeline import adaptive_report
from mavferry.planners.online import fixed_controller, oracle_cycle


def cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


# ---- AD over time ------------------------------------------------------------------


@pytest.mark.parametrize("window_s", [60.0, 250.0, 7000.0])
def test_window_means_weighted_by_delivered_give_the_ad(window_s):
    """The series is made of exactly the messages of the AD: the delivered-weighted mean of
    the window means is the flight's AD, and the weights add up to the counted messages
    (250 s does not divide the 3,240 s span: the last window is shorter)."""
    sc = resolve_scenario("network1-onoff")
    sim = OnlineSim(sc, horizon_s=3600.0, seed=3)
    res = run(sim, fixed_controller(sc, oracle_cycle(sc)))
    ser = sim.window_ad(window_s)
    assert len(ser.start_s) == math.ceil((3600.0 - res.warmup_s) / window_s)
    assert ser.start_s[0] == res.warmup_s and all(s < res.horizon_s for s in ser.start_s)
    delivered = np.array(ser.delivered)
    assert delivered.sum() == res.counted > 0
    means = np.array(ser.ad_s)
    full = delivered > 0
    assert np.all(np.isnan(means[~full]))
    weighted = float((means[full] * delivered[full]).sum() / delivered.sum())
    assert weighted == pytest.approx(res.ad_s, rel=1e-12)


def test_window_ad_refuses_a_bad_window():
    sim = OnlineSim(resolve_scenario("network1"), horizon_s=600.0)
    with pytest.raises(ValueError, match="window_s"):
        sim.window_ad(0.0)


def test_traffic_changes_follow_the_flight(missions_dir):
    """The on/off pieces are those of the grid's draw (same seed), every break inside the
    flight; a schedule lists its period starts, an outage its node and interval."""
    sc = resolve_scenario("network1-onoff")
    ch = adaptive_report.traffic_changes(sc, 7200.0, seed=5)
    real = OnlineSim(sc, horizon_s=7200.0, seed=5).real
    assert [s["node"] for s in ch["sources"]] == list(sc.ids)
    for s, seg in zip(ch["sources"], real.segments, strict=True):
        assert s["breaks_s"][0] == 0.0 and s["breaks_s"][-1] == 7200.0
        assert len(s["breaks_s"]) == len(s["factors"]) + 1
        mids = (np.array(s["breaks_s"][:-1]) + np.array(s["breaks_s"][1:])) / 2
        assert [seg.at(t) for t in mids] == s["factors"]
    sched = load_scenario(missions_dir / "network1-schedule.toml")
    day = sched.traffic.day_s
    ch = adaptive_report.traffic_changes(sched, 1.5 * day, seed=0)
    starts = [p.start_s for p in sched.traffic.periods]
    assert ch["period_starts_s"] == [*starts, *[day + s for s in starts if day + s < 1.5 * day]]
    out = load_scenario(missions_dir / "network1-outage.toml")
    ch = adaptive_report.traffic_changes(out, 3 * 3600.0, seed=0)
    o = out.traffic.outages[0]
    assert ch["outages"] == [{"node": out.nodes[o.node].id, "start_s": o.start_s, "end_s": o.end_s}]
    assert f"{out.nodes[o.node].id} down" in ch["summary"]
    short = adaptive_report.traffic_changes(out, 0.5 * o.start_s, seed=0)
    assert short["outages"] == [] and "none of its 1 outage(s) starts" in short["summary"]


# ---- when run compares, and what it refuses -------------------------------------------


def test_plan_defaults():
    """Poisson: no comparison unless asked (the default run stays as it was); traffic that
    changes: compared by default, under beacons, with the default budget."""
    poisson, onoff = resolve_scenario("network1"), resolve_scenario("network1-onoff")
    assert adaptive_report.plan(poisson) is None
    req = adaptive_report.plan(onoff, seed=4)
    assert req is not None and req.controller is None and req.knowledge == "beacons"
    assert req.hours == adaptive_report.DEFAULT_HOURS and req.seed == 4
    assert "by default" in req.why and "onoff" in req.why
    assert [req.episodes_of(a) for a in registry.names()] == [
        adaptive_report.DEFAULT_EPISODES[a] for a in registry.names()
    ]
    req = adaptive_report.plan(poisson, controller="replan", hours=2.0, episodes=7)
    assert req is not None and req.knowledge == "beacons" and req.hours == 2.0
    assert req.episodes_of("dqn") == 7 and "--controller replan" in req.why
    assert adaptive_report.plan(onoff, adaptive=False) is None


@pytest.mark.parametrize(
    ("kw", "says"),
    [
        ({"adaptive": False, "controller": "td0"}, "--controller: only with the comparison"),
        ({"adaptive": False, "adaptive_hours": 2.0}, "--adaptive-duration-h: only with"),
        ({"adaptive_hours": 2.0}, "--adaptive-duration-h: only when the comparison runs"),
        ({"adaptive_episodes": 3}, "--adaptive-episodes: only when the comparison runs"),
        ({"controller": "bogus"}, "--controller 'bogus': choose one of"),
        ({"knowledge": "psychic"}, "--knowledge 'psychic': choose one of"),
        ({"controller": "td0", "adaptive_hours": 1e9}, "--adaptive-duration-h 1e+09"),
    ],
)
def test_plan_refuses(kw, says):
    kw = {k.removeprefix("adaptive_"): v for k, v in kw.items()}
    with pytest.raises(MavferryError) as exc:
        adaptive_report.plan(resolve_scenario("network1"), **kw)
    assert says in str(exc.value) and "\n" not in str(exc.value)


def test_plan_refuses_a_fleet(tmp_path, missions_dir):
    path = tmp_path / "fleet.toml"
    path.write_text((missions_dir / "network1-onoff.toml").read_text() + "\n[fleet]\nuavs = 2\n")
    with pytest.raises(MavferryError, match=r"fleet\.uavs = 2: the comparison"):
        adaptive_report.plan(load_scenario(path))
    # the run's own --uavs 2 on a one-UAV scenario is a fleet too
    with pytest.raises(MavferryError, match=r"^--uavs 2: the comparison"):
        adaptive_report.plan(resolve_scenario("network1-onoff"), uavs=2)


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["network1-onoff", "--no-adaptive", "--knowledge", "full"], "--knowledge: only with"),
        (
            ["network1", "--adaptive-duration-h", "2"],
            "--adaptive-duration-h: only when the comparison",
        ),
        (["network1", "--adaptive-episodes", "0"], "Invalid value for '--adaptive-episodes'"),
    ],
)
def test_bad_combinations_are_one_line_exit_2(argv, says, tmp_path, capsys):
    """Refused before anything is trained or flown."""
    code, out, err = cli(["run", *argv, "--out", str(tmp_path / "r")], capsys)
    assert code == 2 and out == "" and says in err and err.count("\n") == 1, err
    assert not (tmp_path / "r").exists()


def test_the_old_adaptive_hours_spelling_still_works_with_a_note(tmp_path, capsys):
    code, out, err = cli(["run", "network1", "--adaptive-hours", "2", "--out", str(tmp_path)],
                         capsys)  # fmt: skip
    assert code == 2 and out == ""
    assert err.splitlines()[0] == (
        "note: --adaptive-hours is now --adaptive-duration-h (the old spelling still works)"
    )
    assert "--adaptive-duration-h: only when the comparison" in err.splitlines()[1]


# ---- the whole run ------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.sitl
def test_run_compares_the_online_controllers(tmp_path, capsys):
    """``run network1-onoff --controller td0 --knowledge beacons`` on a tiny budget: every
    controller × knowledge (fixed once), ratios to the fixed cycle, the asked row, AD over
    time consistent with the rows, the plot, and report.json equal to --json."""
    out = tmp_path / "run"
    code, stdout, err = cli(
        ["run", "network1-onoff", "--episodes", "5", "--laps", "3", "--out", str(out),
         "--controller", "td0", "--knowledge", "beacons", "--adaptive-duration-h", "0.5",
         "--adaptive-episodes", "2", "--json"], capsys,
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["verdict"] == "PASS"  # today's run steps ran unchanged
    ad = doc["adaptive"]
    # network1-onoff declares no pack: the run flies without energy (issue 22), said so
    assert doc["battery_source"] == "none"
    assert (ad["kinematics"], ad["uavs"], ad["energy"]) == ("constant", 1, "ignored")
    assert ad["hours"] == 0.5 and ad["episodes"] == dict.fromkeys(registry.names(), 2)
    rows = ad["rows"]
    cells = [(r["controller"], r["knowledge"]) for r in rows]
    learners = ("replan", "rollout", *registry.names())
    assert cells == [("fixed", "any")] + [(c, m) for m in KNOWLEDGE_MODES for c in learners]
    fixed = rows[0]["ad_s"]
    assert fixed == ad["fixed_ad_s"] and rows[0]["ratio_to_fixed"] == 1.0
    for r in rows:
        assert r["ratio_to_fixed"] == pytest.approx(r["ad_s"] / fixed, rel=1e-12)
        assert r["ad_ci95_s"] > 0 and 0 < r["delivery_ratio"] <= 1 and r["lost"] >= 0
        learned = r["controller"] in registry.names()
        assert (r["train_s"] is not None) == learned and (r["episodes"] == 2) == learned
    assert [(r["controller"], r["knowledge"]) for r in rows if r["asked"]] == [("td0", "beacons")]
    # issue 26: the row picked by measured AD, and the comparison says so
    picked = [r for r in rows if r["picked"]]
    assert len(picked) == 1 and picked[0]["controller"] == ad["pick"]["controller"]
    eligible = [r for r in rows if r["knowledge"] in ("any", "beacons") and r["lost"] == 0
                and r["delivery_ratio"] >= rows[0]["delivery_ratio"] - 0.01]  # fmt: skip
    assert picked[0]["ad_s"] == min(r["ad_s"] for r in eligible)
    assert "picked by measured AD" in ad["pick"]["note"]
    ser = ad["series"]
    assert ser["knowledge"] == "beacons"
    assert [s["controller"] for s in ser["controllers"]] == ["fixed", *learners]
    by_cell = {(r["controller"], r["knowledge"]): r for r in rows}
    for s in ser["controllers"]:
        row = by_cell[(s["controller"], "any" if s["controller"] == "fixed" else "beacons")]
        assert s["ad_s_overall"] == row["ad_s"] and sum(s["delivered"]) == row["counted"]
        pairs = [(a, n) for a, n in zip(s["ad_s"], s["delivered"], strict=True) if n]
        weighted = sum(a * n for a, n in pairs) / sum(n for _, n in pairs)
        assert weighted == pytest.approx(row["ad_s"], rel=1e-9)
    png = out / "ad_over_time.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = matplotlib.image.imread(png)
    assert img.shape[0] > 300 and img.shape[1] > 500
    assert json.loads((out / "report.json").read_text()) == doc
    md = (out / "report.md").read_text()
    assert "## Traffic nobody knows in advance" in md and "![AD over time](ad_over_time.png)" in md
    assert "| **td0 ◀ asked** | **beacons** |" in md and "## Validation in SITL" in md
    assert "**Recommended:** picked by measured AD" in md and "◀ picked (lowest AD)" in md


@pytest.mark.slow
@pytest.mark.sitl
def test_the_comparison_flies_the_runs_multicopter_legs(tmp_path, capsys):
    """Under ``--kinematics multicopter`` every online flight of the comparison takes the
    run's model's legs from a stop to a stop (the ferry decides at every node), and says so:
    the fixed cycle's AD is that of a flight on those legs, and above the constant model's
    (a quad accelerates, turns and caps its speed)."""
    from mavferry.dtn.online import stop_to_stop_legs
    from mavferry.pipeline.simulate import grid_hours
    from mavferry.planners.online import fixed_controller, oracle_cycle
    from mavferry.timing.flight import scenario_flight

    out = tmp_path / "run"
    code, stdout, err = cli(
        ["run", "network1-onoff", "--kinematics", "multicopter", "--episodes", "5", "--laps",
         "3", "--out", str(out), "--adaptive-duration-h", "0.5", "--adaptive-episodes", "2",
         "--json"], capsys,
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(stdout)
    ad = doc["adaptive"]
    assert (
        ad["kinematics"] == "multicopter"
        and "multicopter legs from a stop to a stop" in (ad["flights_note"])
    )
    sc = resolve_scenario("network1-onoff")
    legs = stop_to_stop_legs(sc, scenario_flight(sc, "multicopter"))
    assert (legs > np.asarray(sc.leg_time_s))[~np.eye(sc.n, dtype=bool)].all()
    horizon = 3600.0 * grid_hours(sc, 0.5)
    oracle = oracle_cycle(sc, legs)  # planned on the legs flown
    assert ad["oracle_route"] == list(oracle.nodes)
    fixed = run(OnlineSim(sc, horizon_s=horizon, seed=0, leg_time_s=legs),
                fixed_controller(sc, oracle))  # fmt: skip
    const = run(OnlineSim(sc, horizon_s=horizon, seed=0), fixed_controller(sc, oracle_cycle(sc)))
    assert ad["fixed_ad_s"] == pytest.approx(fixed.ad_s, rel=1e-12)
    assert ad["fixed_ad_s"] > const.ad_s
    assert "multicopter legs from a stop to a stop" in (out / "report.md").read_text()


def test_the_flights_note_says_what_the_comparison_flies():
    from mavferry.pipeline.adaptive_report import FLIGHTS_NOTE, flights_note

    assert flights_note("constant") == FLIGHTS_NOTE
    assert "still air" in flights_note("constant", windy=True)
    assert "multicopter legs from a stop to a stop" in flights_note("multicopter", windy=True)
