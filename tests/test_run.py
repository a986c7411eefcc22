"""mavferry run: the whole pipeline end to end on network1 with a small training budget."""

from __future__ import annotations

import json

import matplotlib.image
import psutil
import pytest
from pymavlink import mavwp

from mavferry.cli import main
from mavferry.core.route import Route

pytestmark = [pytest.mark.sitl, pytest.mark.slow]


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_run_end_to_end(tmp_path, capsys):
    """--battery default plans sorties on the SITL quad's pack (network1 declares none)."""
    out = tmp_path / "run"
    code, stdout, err = run(
        ["run", "network1", "--episodes", "40", "--battery", "default", "--out", str(out),
         "--json"], capsys,
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["verdict"] == "PASS"
    assert "--battery default: the SITL quad's 5000 mAh at 12.6 V less 20 % reserve" in err
    assert "power model EXTRAPOLATED" in err  # flown at 20 m/s
    assert doc["battery_source"] == "default" and doc["power_model_extrapolated"] is True
    energy, so = doc["energy"], doc["sorties"]
    assert energy["battery_mah"] == 5000 and energy["usable_wh"] == pytest.approx(50.4)
    assert energy["power_model"]["flown_speed_m_s"] == 20.0
    assert so["battery_source"] == "default" and so["count"] == len(so["flights"]) == 20
    val = doc["validation"]
    assert val["analytic_ad_s"] == pytest.approx(so["ad_with_swaps_s"])  # the AD has the swaps
    assert so["ad_with_swaps_s"] > 2 * so["ad_without_swaps_s"]
    assert abs(val["flown_ad_s"] / val["planned_ad_s"] - 1) <= 0.02
    # the mission flies the learned cycle, perhaps from another start: a rotation of it
    # (same direction), not just any order of the same nodes
    learned, flown = Route(tuple(doc["train"]["route"])), Route(tuple(val["route"]))
    assert flown.canonical() == learned.canonical(), (learned, flown)
    assert tuple(doc["mission"]["route_flown"]) == flown.nodes
    for name in ("td0.npz", "route.json", "metrics.json", "learning_curve.png",
                 "mission-s01.waypoints", "mission-s01.plan", "route.geojson", "route.kml",
                 "route_map.png", "ad_vs_baselines.png", "report.md", "report.json"):  # fmt: skip
        assert (out / name).is_file(), name
    assert not (out / "mission.waypoints").exists()  # no single mission the pack cannot fly
    # 20 sorties of one lap each: the same mission, one file flown 20 times (issue 27)
    assert sorted(p.name for p in out.glob("mission-s*")) == [
        "mission-s01.plan", "mission-s01.waypoints"
    ]  # fmt: skip
    assert doc["operator"]["load"] == [
        {"file": "mission-s01.waypoints", "times": 20, "sorties": [1, 20]}
    ]  # fmt: skip
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(out / "mission-s01.waypoints")) >= 9  # home, take-off, speed, 6, RTL
    plan = json.loads((out / "mission-s01.plan").read_text())
    assert plan["fileType"] == "Plan" and plan["mission"]["firmwareType"] == 3
    assert all(it["type"] == "SimpleItem" for it in plan["mission"]["items"])
    for png in ("learning_curve.png", "route_map.png", "ad_vs_baselines.png"):
        img = matplotlib.image.imread(out / png)
        assert img.shape[0] > 100 and img.shape[1] > 100
    geo = json.loads((out / "route.geojson").read_text())
    assert geo["type"] == "FeatureCollection"
    md = (out / "report.md").read_text()
    assert "## Validation in SITL" in md and "## Energy and sorties" in md
    assert "`battery_source: default`" in md and "`power_model_extrapolated: true`" in md
    assert json.loads((out / "report.json").read_text())["verdict"] == "PASS"
    assert not [
        p for p in psutil.Process().children(recursive=True) if "sitl_stub" in " ".join(p.cmdline())
    ]

    # a second run into the same folder refuses to overwrite ...
    code, _, err = run(["run", "network1", "--episodes", "5", "--out", str(out)], capsys)
    assert code == 2 and "already exists (an earlier complete run" in err and "--force" in err


def test_run_battery_none_flies_one_mission_energy_ignored(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    stale = out / "mission-s03.waypoints"  # an earlier plan's sortie file (not a run file)
    stale.write_text("QGC WPL 110\n")
    argv = ["run", "network1", "--episodes", "40", "--out", str(out), "--battery", "none"]
    code, stdout, err = run([*argv, "--json"], capsys)
    assert code == 0, err
    assert stale.exists() and "mission-s03.waypoints" in err and "--force removes it" in err
    doc = json.loads(stdout)
    assert doc["verdict"] == "PASS" and doc["sorties"] is None
    assert doc["battery_source"] == "none" and doc["energy"]["energy"] == "ignored"
    assert "energy ignored" in err
    assert doc["validation"]["analytic_ad_s"] == pytest.approx(96.20, abs=0.01)  # no swaps
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(out / "mission.waypoints")) == doc["mission"]["items"]
    assert not (out / "mission-s01.waypoints").exists()
    assert "**Energy ignored**" in (out / "report.md").read_text()
    code, stdout, err = run([*argv, "--force"], capsys)  # the table says so too
    assert code == 0 and "energy ignored" in stdout and "battery_source" in stdout
    assert not stale.exists() and "removed mission-s03.waypoints" in stdout + err


def test_a_sortie_run_removes_an_earlier_single_mission(tmp_path):
    from types import SimpleNamespace

    from mavferry.pipeline.run import _drop_other_naming

    for name in ("mission.waypoints", "mission.plan", "route.kml"):
        (tmp_path / name).write_text("x")
    said: list[str] = []
    job = SimpleNamespace(out=tmp_path, opts=SimpleNamespace(force=False), log=said.append)
    _drop_other_naming(job, sorties=True)  # type: ignore[arg-type]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["route.kml"]
    assert said == ["note: removed mission.waypoints, mission.plan of an earlier run "
                    "(this run's mission is in other files)"]  # fmt: skip


def test_run_bad_inputs(tmp_path, capsys):
    code, _, err = run(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "no such scenario file" in err
    code, _, err = run(["run", "network1", "--algo", "ppo", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "--algo" in err


def test_run_multicopter_reports_both_models(tmp_path, capsys):
    out = tmp_path / "mc"
    code, stdout, err = run(
        ["run", "network1", "--episodes", "40", "--out", str(out), "--json", "--kinematics", "multicopter"],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["kinematics"] == "multicopter" and doc["verdict"] == "PASS"
    assert "cap" in err  # 20 m/s is above a default quad's 10.05 m/s: warned
    names = [b["name"] for b in doc["both_models"]]
    assert "best-cycle-mc" in names
    for b in doc["both_models"]:
        assert b["multicopter_lap_s"] > 1.9 * b["constant_lap_s"]  # the speed cap halves the speed
    assert "Under both timing models" in (out / "report.md").read_text()


def _ping_pong(monkeypatch):
    """Make the learner's extraction a two-node ping-pong (issue 12's failure mode)."""
    import dataclasses
    import math

    from mavferry.pipeline import train as train_mod  # run learns through train_and_compare
    from mavferry.planners.extract import Extraction

    real = train_mod.run_training

    def broken(*args, **kwargs):
        res = real(*args, **kwargs)
        ex = Extraction(Route(("A", "B")), settled=True, rollout=(0, 1, 0, 1), ad_s=math.inf,
                        covers=False)  # fmt: skip
        return dataclasses.replace(res, extraction=ex)

    monkeypatch.setattr(train_mod, "run_training", broken)


def test_run_refuses_a_route_that_misses_nodes(tmp_path, capsys, monkeypatch):
    _ping_pong(monkeypatch)
    out = tmp_path / "run"
    code, stdout, err = run(["run", "network1", "--episodes", "3", "--out", str(out)], capsys)
    assert code == 1, (stdout, err)
    assert "never visits C, D" in err and "--fallback best-cycle" in err
    assert (out / "route.json").is_file()  # the training outputs are kept
    assert not (out / "mission.waypoints").exists()  # nothing compiled, nothing flown


def test_run_fallback_flies_the_search_route_labelled(tmp_path, capsys, monkeypatch):
    _ping_pong(monkeypatch)
    out = tmp_path / "run"
    code, stdout, err = run(
        ["run", "network1", "--episodes", "3", "--out", str(out), "--fallback", "best-cycle",
         "--laps", "3", "--json"], capsys,
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["train"]["fallback"].startswith("best-cycle (fallback: td0's policy never visits C")
    assert doc["train"]["warning"].startswith("warning: td0's policy never visits C, D")
    flown = [r for r in doc["routes"] if r.get("flown")]
    assert [r["name"] for r in flown] == ["best-cycle"]
    assert (
        Route(tuple(doc["mission"]["route_flown"])).canonical()
        == Route(tuple(flown[0]["route"])).canonical()
    )
    assert doc["verdict"] == "PASS"
    md = (out / "report.md").read_text()
    assert "The learned route was not flown" in md and "best-cycle (flown)" in md
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["fallback"] == doc["train"]["fallback"]
    assert [r["name"] for r in metrics["routes"] if r.get("flown")] == ["best-cycle"]


def test_run_refuses_a_network_the_default_pack_cannot_reach_before_training(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = run(["run", "network4", "--battery", "default", "--out", str(out)], capsys)
    lines = [x for x in err.strip().splitlines() if x.startswith("mavferry: error:")]
    assert code == 2 and len(lines) == 1, err  # one error line (after the cap warning)
    assert "C, D, E out of reach of the pack" in lines[0] and "72.3 Wh" in lines[0]
    assert "the default pack cannot serve this network" in lines[0] and "--battery none" in lines[0]
    assert "--battery default: the SITL quad's 5000 mAh" in stdout
    assert not out.exists()  # nothing trained, nothing written


def test_a_one_mission_run_leaves_a_sortie_name_that_is_no_file(tmp_path):
    from types import SimpleNamespace

    from mavferry.pipeline.run import _drop_other_naming

    (tmp_path / "mission-s02.waypoints").mkdir()  # not a regular file: not the run's to remove
    said: list[str] = []
    job = SimpleNamespace(out=tmp_path, opts=SimpleNamespace(force=True), log=said.append)
    _drop_other_naming(job, sorties=False)  # type: ignore[arg-type]
    assert (tmp_path / "mission-s02.waypoints").is_dir()
    assert len(said) == 1 and "not a regular file" in said[0]
