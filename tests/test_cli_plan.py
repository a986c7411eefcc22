"""CLI: evaluate, baselines and bench env — outputs, JSON and clean errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mavferry.cli import main


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_evaluate_json(missions_dir, capsys):
    code, out, _ = run(
        ["evaluate", str(missions_dir / "network1.toml"), "--route", "A,B,C,D,C,B", "--json"],
        capsys,
    )
    assert code == 0
    data = json.loads(out)
    assert data["routes"][0]["route"] == ["A", "B", "C", "D", "C", "B"]
    assert data["routes"][0]["ad_s"] == pytest.approx(96.2, abs=0.05)
    assert data["lower_bound_s"] == pytest.approx(33.68, abs=0.01)


@pytest.mark.slow
def test_baselines_table_and_json(missions_dir, capsys):
    code, out, _ = run(["baselines", str(missions_dir / "network1.toml")], capsys)
    assert code == 0
    for name in ("round-robin", "tsp", "greedy", "best-cycle", "A,B,C,D,C,B"):
        assert name in out
    code, out, _ = run(["baselines", str(missions_dir / "network2.toml"), "--json"], capsys)
    data = json.loads(out)
    assert [r["name"] for r in data["routes"]] == ["round-robin", "tsp", "greedy", "best-cycle"]
    assert all(r["ad_s"] >= data["lower_bound_s"] for r in data["routes"])


@pytest.mark.parametrize(
    ("args", "msg"),
    [
        (["--route", "A,B,X"], "unknown node 'X'"),
        (["--route", "A,B,B,C,D"], "visited twice in a row"),
        (["--route", "A,B,C"], "never visits D"),
        (["--route", "A,,B"], "empty node id"),
    ],
)
def test_evaluate_bad_routes(missions_dir, capsys, args, msg):
    code, _, err = run(["evaluate", str(missions_dir / "network1.toml"), *args], capsys)
    assert code == 2 and msg in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_bad_scenario_exit_2(tmp_path, capsys):
    bad = tmp_path / "x.toml"
    bad.write_text(
        "name = 'x'\n[uav]\nspeed_m_s = 1\naltitude_m = 1\n[[nodes]]\nid='A'\nlat=123.0\nlon=0\n[[nodes]]\nid='B'\nlat=1.0\nlon=0\n"
    )
    code, _, err = run(["baselines", str(bad)], capsys)
    assert code == 2 and f"{bad}: nodes[0].lat = 123.0 is outside [-90, 90]" in err
    code, _, err = run(["baselines", str(tmp_path / "missing.toml")], capsys)
    assert code == 2 and "no such scenario file" in err


def test_console_script_subprocess(missions_dir):
    """``python -m mavferry`` in a fresh process: a clean one-line error, no traceback, exit 2."""
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mavferry",
            "evaluate",
            str(missions_dir / "network1.toml"),
            "--route",
            "Q",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "route" in proc.stderr


def test_bench_env_json(capsys):
    code, out, _ = run(["bench", "env", "--steps", "200", "--json"], capsys)
    data = json.loads(out)
    assert code == 0 and len(data["results"]) == 6
    assert all(r["steps_per_s"] > 0 for r in data["results"])
    assert [r["nodes"] for r in data["results"]] == [4, 4, 6, 6, 20, 50]


def test_evaluate_reports_energy_and_the_pack(missions_dir, tmp_path, capsys):
    """Issue 16: energy per lap, laps per battery, endurance, AD with the swaps."""
    quad = tmp_path / "quad.toml"
    quad.write_text("[vehicle]\nbattery_mah = 10000\nswap_s = 120\n")
    argv = ["evaluate", str(missions_dir / "network1.toml"), "--route", "A,B,C,D,C,B"]
    code, out, _ = run([*argv, "--json"], capsys)
    e = json.loads(out)["routes"][0]["energy"]
    assert e["lap_wh"] == pytest.approx(27.42, abs=0.01) and e["laps_per_battery"] is None
    code, out, _ = run(
        [*argv, "--vehicle", str(quad), "--kinematics", "multicopter", "--json"], capsys
    )
    e = json.loads(out)["routes"][0]["energy"]
    assert e["usable_wh"] == pytest.approx(100.8) and e["laps_per_battery"] == 3
    assert e["endurance_s"] == pytest.approx(100.8 * 3600 / e["mean_power_w"])
    assert e["ad_with_swaps_s"] > json.loads(out)["routes"][0]["ad_s"]
    code, out, _ = run([*argv, "--vehicle", str(quad)], capsys)
    assert code == 0 and "laps/pack" in out and "AD+swaps s" in out and "lap Wh" in out


def test_bench_sorties_json(capsys):
    """Every network's row has the plan's figures, or (a pack too small) only its error."""
    code, out, _ = run(["bench", "sorties", "--laps", "2", "--json"], capsys)
    data = json.loads(out)
    assert code == 0 and (data["bench"], data["battery_mah"], data["laps"]) == ("sorties", 1e4, 2)
    rows = data["results"]
    assert [r["scenario"] for r in rows] == [f"network{k}" for k in range(1, 5)]
    keys = ["scenario", "route", "plan_s", "sorties", "ad_with_swaps_s", "ad_without_swaps_s",
            "split", "error"]  # fmt: skip
    for r in rows:
        if r["error"] is None:
            assert list(r) == keys and r["sorties"] >= 1 and r["plan_s"] > 0
            assert r["ad_with_swaps_s"] > r["ad_without_swaps_s"] > 0
        else:
            assert list(r) == ["scenario", "route", "error"]
    assert any(r["error"] is None for r in rows)
