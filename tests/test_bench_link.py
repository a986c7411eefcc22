"""``bench sitl`` and ``bench link``: their JSON (mavferry.link.bench's typed results)."""

from __future__ import annotations

import json

import pytest

from mavferry.cli import main


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out


@pytest.mark.sitl
def test_bench_sitl_json_has_the_legs_and_their_errors(capsys):
    code, out = run(["bench", "sitl", "--duration-h", "0.01", "--json"], capsys)
    doc = json.loads(out)
    assert code in (0, None) and doc["laps"] == 1 and doc["legs"] >= 5
    assert 0 <= doc["mean_abs_leg_error_pct"] <= doc["max_leg_error_pct"] < 5
    assert doc["mission_sim_s"] > 0 and doc["sim_per_wall"] > 1


@pytest.mark.sitl
def test_bench_link_json_has_one_entry_per_link(capsys):
    code, out = run(
        ["bench", "link", "--items", "8", "--trials", "1", "--lossy", "20:1", "--json"], capsys
    )
    doc = json.loads(out)
    assert code in (0, None) and doc["items"] == 8
    assert set(doc) == {"items", "clean", "20 % loss each way"}
    clean = doc["clean"]
    assert (clean["loss_pct"], clean["runs"], clean["ok"], clean["failures"]) == (0.0, 1, 1, [])
    assert clean["median_s"] == clean["max_s"] > 0
    assert doc["20 % loss each way"]["runs"] == 1


def test_bench_link_refuses_a_bad_lossy_list(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "link", "--lossy", "20"])
    assert exc.value.code == 2 and "LOSS%:RUNS" in capsys.readouterr().err
