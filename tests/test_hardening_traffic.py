"""Traffic models and small loader cases of issue 25 (items 2, 5, 10).

Zero long-run traffic (every schedule factor 0; on/off sojourns 1e-300 / 1e300)
used to load and divide by zero in ``simulate``; 1e308 sojourns, factors and days
loaded against the documented ranges; a node id with ``;`` loaded but could not be
used in a fleet's routes; a file starting with a byte-order mark was "invalid TOML".
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from mavferry.cli import main
from mavferry.core import limits
from mavferry.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
ONOFF = (ROOT / "missions" / "network1-onoff.toml").read_text()
SCHEDULE = (ROOT / "missions" / "network1-schedule.toml").read_text()
BASE = (ROOT / "missions" / "network1.toml").read_text()


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert err.count("\n") == 1 and err.startswith("mavferry: error: "), err
    return err


def test_a_schedule_whose_factors_are_all_zero_is_refused_at_load(tmp_path, capsys):
    text = re.sub(r"factor = [0-9.]+\n", "factor = 0.0\n", SCHEDULE)
    path = write(tmp_path, text)
    for cmd in (["simulate", str(path)], ["evaluate", str(path), "--route", "A,B,C,D"]):
        err = one_line_exit_2(cmd, capsys)
        assert f"{path}: traffic " in err and "no messages in the long run" in err


def test_a_schedule_silent_only_where_the_rates_are_is_refused(tmp_path):
    # every source but A is silent all day, and A sends nothing: zero in the long run
    text = re.sub(r"factor = [0-9.]+\n", "factor = 0.0\n", SCHEDULE)
    text = text.replace("sources = { A = 3.0, D = 0.3 }", "sources = { A = 3.0 }")
    text = text.replace("default_rate = 0.05  # base", "default_rate = 0.0")
    with pytest.raises(Exception, match="no messages in the long run"):
        load_scenario(write(tmp_path, text))


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("mean_on_s = 300.0", "mean_on_s = 1e-300", "traffic.mean_on_s"),
        ("mean_on_s = 300.0", "mean_on_s = 1e308", "traffic.mean_on_s"),
        ("mean_off_s = 1500.0", "mean_off_s = 1e300", "traffic.mean_off_s"),
        ("mean_off_s = 1500.0", "mean_off_s = 1e308", "traffic.mean_off_s"),
    ],
)
def test_onoff_sojourns_outside_the_range_are_refused(tmp_path, capsys, old, new, field):
    path = write(tmp_path, ONOFF.replace(old, new, 1))
    err = one_line_exit_2(["simulate", str(path)], capsys)
    assert f"{path}: {field} " in err


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("day_s = 86400.0", "day_s = 1e308", "traffic.day_s"),
        ("day_s = 86400.0", "day_s = 1e-3", "traffic.day_s"),
        ("factor = 0.2", "factor = 1e308", "traffic.periods[0].factor"),
        ("sources = { C = 3.0 }", "sources = { C = 1e308 }", "traffic.periods[1].sources.C"),
    ],
)
def test_schedule_values_outside_the_range_are_refused(tmp_path, capsys, old, new, field):
    assert old in SCHEDULE
    path = write(tmp_path, SCHEDULE.replace(old, new, 1))
    err = one_line_exit_2(["simulate", str(path)], capsys)
    assert f"{path}: {field} " in err


def test_the_bounds_are_the_documented_ones():
    doc = (ROOT / "docs" / "scenarios.md").read_text()
    assert limits.MIN_SOJOURN_S == 1.0 and limits.MAX_TRAFFIC_S == 30 * 86_400.0
    assert "`mean_on_s` 1 s … 30 days" in doc and "`day_s` 60 s … 30 days" in doc
    assert "`factor` 0 … 100" in doc


@pytest.mark.parametrize("node_id", ["A;B", ";"])
def test_a_node_id_with_a_semicolon_is_refused(tmp_path, capsys, node_id):
    path = write(tmp_path, BASE.replace('id = "A"', f'id = "{node_id}"', 1))
    err = one_line_exit_2(["evaluate", str(path), "--route", "B,C"], capsys)
    assert f"{path}: nodes[0].id " in err and "';'" in err


def test_a_file_with_a_byte_order_mark_loads_as_without(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    sc = load_scenario(path)
    assert sc.ids == load_scenario(ROOT / "missions" / "network1.toml").ids
