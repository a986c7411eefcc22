"""``mavferry compile``: exit codes, files written, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mavferry.cli import main
from mavferry.mission.formats import read_mission
from mavferry.mission.interpret import nav_sequence


def run(argv: list[str]) -> int:
    try:
        main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


@pytest.fixture
def scenario(missions_dir):
    return str(missions_dir / "network1.toml")


@pytest.mark.parametrize("ext", ["waypoints", "plan", "geojson", "kml"])
def test_compile_writes_each_format(scenario, tmp_path, capsys, ext):
    out = tmp_path / f"m.{ext}"
    assert run(["compile", scenario, "--route", "A,B,C,D,C,B", "--laps", "3", "-o", str(out)]) == 0
    assert "lap time s" in capsys.readouterr().out
    m = read_mission(out)
    assert len(m) == 11 and nav_sequence(m).count(3) == 3


def test_compile_json_summary(scenario, tmp_path, capsys):
    out = tmp_path / "m.bin"
    argv = ["compile", scenario, "--route", "C,D,C,B,A,B", "-o", str(out), "--format", "plan"]
    assert run([*argv, "--duration-s", "900", "--end", "land", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["format"] == "plan" and s["end"] == "land" and s["laps"] == 7
    assert s["route"] == ["A", "B", "C", "D", "C", "B"]  # rotated: home is at A
    assert s["total_time_s"] <= 900 and abs(s["analytic_ad_s"] - 96.2) < 0.05
    assert json.loads(out.read_text())["fileType"] == "Plan"


def test_compile_from_train_dir(scenario, tmp_path, capsys):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "route.json").write_text(json.dumps({"route": ["A", "B", "C", "D"]}))
    out = tmp_path / "m.waypoints"
    argv = ["compile", scenario, "--from", str(tmp_path / "run"), "-o", str(out), "--laps", "2"]
    assert run(argv) == 0
    assert nav_sequence(read_mission(out)) == [1, 3, 4, 5, 6, 3, 4, 5, 6, 8]


def test_refuses_overwrite_without_force(scenario, tmp_path, capsys):
    out = tmp_path / "m.waypoints"
    out.write_text("keep me")
    argv = ["compile", scenario, "--route", "A,B,C,D", "-o", str(out)]
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "Traceback" not in err
    assert out.read_text() == "keep me"
    assert run([*argv, "--force"]) == 0
    assert out.read_text().startswith("QGC WPL 110")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--route", "A,B,C"], "never visits D"),
        (["--route", "A,B,X,C,D"], "unknown node 'X'"),
        (["--route", "A,B,C,D", "--from", "."], "exactly one of"),
        ([], "exactly one of"),
        (["--route", "A,B,C,D", "--laps", "2", "--duration-s", "900"], "either --laps"),
        (["--route", "A,B,C,D", "--duration-s", "30"], "too short for one lap"),
        (["--from", "/nonexistent"], "route.json: no such file"),
    ],
)
def test_bad_input_exits_2(scenario, tmp_path, capsys, extra, message):
    out = tmp_path / "m.waypoints"
    assert run(["compile", scenario, "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_bad_extension_and_scenario(scenario, tmp_path, capsys):
    assert run(["compile", scenario, "--route", "A,B,C,D", "-o", str(tmp_path / "m.doc")]) == 2
    assert "cannot tell the format" in capsys.readouterr().err
    missing = str(tmp_path / "none.toml")
    assert run(["compile", missing, "--route", "A,B", "-o", str(tmp_path / "m.plan")]) == 2
    assert "no such scenario file" in capsys.readouterr().err


def test_bad_route_json(scenario, tmp_path, capsys):
    (tmp_path / "route.json").write_text('{"route": "A,B"}')
    argv = ["compile", scenario, "--from", str(tmp_path), "-o", str(tmp_path / "m.plan")]
    assert run(argv) == 2
    assert "route must be a list of node ids" in capsys.readouterr().err
    assert (
        run(
            [
                "compile",
                scenario,
                "--route",
                "A,B,C,D",
                "--laps",
                "0",
                "-o",
                str(tmp_path / "x.plan"),
            ]
        )
        == 2
    )


def test_acceptance_radius_and_fractional_hover_note(missions_dir, tmp_path, capsys):
    text = (missions_dir / "network1.toml").read_text().replace("hover_s = 0.0", "hover_s = 2.5")
    sc = tmp_path / "hover.toml"
    sc.write_text(text)
    out = tmp_path / "m.waypoints"
    argv = [
        "compile",
        str(sc),
        "--route",
        "A,B,C,D",
        "-o",
        str(out),
        "--acceptance-radius-m",
        "7.5",
    ]
    assert run(argv) == 0
    assert "whole seconds" in capsys.readouterr().err
    m = read_mission(out)
    wps = m.items[3:7]
    assert all(it.param1 == 2.5 and it.param2 == 7.5 for it in wps)


# ---- batteries (issue 16) ----


@pytest.fixture
def quad5(tmp_path):
    f = tmp_path / "quad5.toml"
    f.write_text("[vehicle]\nbattery_mah = 5000\n")
    return str(f)


def test_compile_refuses_what_the_pack_cannot_fly(scenario, quad5, tmp_path, capsys):
    out = tmp_path / "m.waypoints"
    argv = ["compile", scenario, "--route", "A,B,C,D,C,B", "--laps", "5", "-o", str(out)]
    assert run([*argv, "--vehicle", quad5]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and not out.exists()
    assert "needs 145.0 Wh" in err[0] and "50.4 Wh usable" in err[0] and "--sorties" in err[0]
    # one lap fits: written, with its energy
    assert run([*argv[:-4], "--laps", "1", "-o", str(out), "--vehicle", quad5, "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["energy_wh"] == pytest.approx(35.26, abs=0.01)
    assert s["usable_wh"] == pytest.approx(50.4)
    assert s["reserve_pct_left"] == pytest.approx(44.04, abs=0.01)


def test_compile_without_a_pack_reports_energy_and_limits_nothing(scenario, tmp_path, capsys):
    out = tmp_path / "m.waypoints"
    argv = ["compile", scenario, "--route", "A,B,C,D,C,B", "--laps", "20", "-o", str(out)]
    assert run([*argv, "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["usable_wh"] is None and s["energy_wh"] > 500


def test_compile_sorties_writes_chained_missions(scenario, quad5, tmp_path, capsys):
    out = tmp_path / "m.waypoints"
    argv = ["compile", scenario, "--route", "A,B,C,D,C,B", "--laps", "3", "-o", str(out)]
    argv += ["--vehicle", quad5, "--sorties", "--kinematics", "multicopter", "--json"]
    assert run(argv) == 0
    s = json.loads(capsys.readouterr().out)
    files = [r["file"] for r in s["sorties"]]
    # one file per distinct sortie, named in order of first flight; identical sorties fly
    # the same file again (issue 27), and ``order`` says how many times, in order
    distinct = list(dict.fromkeys(files))
    assert distinct == [str(tmp_path / f"m-s0{k}.waypoints") for k in range(1, len(distinct) + 1)]
    assert s["files"] == distinct and len(files) == 3 and len(distinct) < len(files)
    assert sorted(p.name for p in tmp_path.glob("m-s*")) == [Path(f).name for f in distinct]
    texts = [Path(f).read_text() for f in distinct]
    assert len(set(texts)) == len(texts)  # no two files the same
    order = [o["file"] for o in s["order"] for _ in range(o["times"])]
    assert order == files and s["order"][0]["sorties"][0] == 1
    assert not out.exists() and sum(r["visits"] for r in s["sorties"]) == 18
    assert s["energy_wh"] == pytest.approx(sum(r["energy_wh"] for r in s["sorties"]))
    assert all(r["energy_wh"] <= 50.4 and r["reserve_pct_left"] >= 20 for r in s["sorties"])
    assert s["ad_with_swaps_s"] > s["ad_without_swaps_s"]
    assert s["split"][0]["ad_s"] == min(c["ad_s"] for c in s["split"])
    flown: list[str] = []
    for f in files:
        m = read_mission(f)
        seqs = nav_sequence(m)
        assert m.items[seqs[0]].command == 22 and m.items[seqs[-1]].command == 20  # take-off, RTL
        wps = [m.items[q] for q in seqs[1:-1]]
        flown += [min("ABCD", key=lambda n, w=w: _dist(scenario, n, w)) for w in wps]
    assert flown == list("ABCDCB") * 3  # each sortie starts where the last one stopped
    # the files exist now: a second run refuses without --force
    assert run(argv) == 2
    assert "already exists" in capsys.readouterr().err
    assert run([*argv, "--force"]) == 0
    # a sortie file of an earlier, longer plan under the same name would read as part of
    # this one: refused without --force, removed with it (and said so)
    capsys.readouterr()
    for f in distinct:
        Path(f).unlink()
    stale = tmp_path / "m-s09.waypoints"
    stale.write_text("QGC WPL 110\n")
    assert run(argv) == 2
    assert "m-s09.waypoints: a sortie file of an earlier plan" in capsys.readouterr().err
    assert stale.exists()
    assert run([*argv, "--force"]) == 0
    cap = capsys.readouterr()
    assert not stale.exists() and json.loads(cap.out)["removed"] == [str(stale)]
    assert "note: removed" in cap.err


def _dist(scenario_path, node_id, item):
    from mavferry.core import geo
    from mavferry.core.scenario import load_scenario

    sc = load_scenario(scenario_path)
    n = sc.nodes[sc.index(node_id)]
    return geo.distance_m(n.lat_deg, n.lon_deg, item.lat_deg, item.lon_deg)


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ([], "declares no battery_mah"),
        (["--duration-s", "900"], "--sorties: give --laps"),
    ],
)
def test_compile_sorties_bad_requests(scenario, tmp_path, capsys, extra, needle):
    out = tmp_path / "m.waypoints"
    argv = ["compile", scenario, "--route", "A,B,C,D", "-o", str(out), "--sorties", *extra]
    assert run(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_laps_with_duration_is_refused_in_the_flags_words(scenario, tmp_path, capsys):
    """Also with --uavs (the check ran after the fleet branch and spoke of ``duration_s``)."""
    out = tmp_path / "m.waypoints"
    for extra in ([], ["--uavs", "2"]):
        argv = ["compile", scenario, "--route", "A,B,C,D", "-o", str(out), *extra]
        assert run([*argv, "--laps", "3", "--duration-s", "100"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == ["mavferry: error: give either --laps or --duration-s, not both"]
    assert not list(tmp_path.iterdir())
