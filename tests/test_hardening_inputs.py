"""Hostile scenario inputs (issue 15): each ends in one clear line and exit 2, within seconds.

Extreme but finite physical values, parser failures other than TOMLDecodeError,
sizes beyond the supported range, files that are not regular files, node ids that
would break one-line messages, and a fuzz family (fixed seed) over all of them.
"""

from __future__ import annotations

import math
import os
import random
import re
import time
from pathlib import Path

import numpy as np
import pytest

from mavferry.cli import main
from mavferry.core import limits
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import ScenarioError, load_scenario
from mavferry.dtn.metrics import analytic_ad, simulate_ad
from mavferry.planners.baselines import local_search, round_robin
from mavferry.planners.compare import route_row
from mavferry.timing.flight import scenario_flight
from mavferry.timing.search import descend

ROOT = Path(__file__).resolve().parent.parent
BASE = (ROOT / "missions" / "network1.toml").read_text()


def variant(tmp_path: Path, old: str, new: str, name: str = "s.toml") -> Path:
    assert old in BASE, old
    path = tmp_path / name
    path.write_text(BASE.replace(old, new, 1))
    return path


def cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    return int(exc.value.code or 0), err


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("speed_m_s = 20.0", "speed_m_s = 1e-300", "uav.speed_m_s"),
        ("speed_m_s = 20.0", "speed_m_s = 5e-324", "uav.speed_m_s"),
        ("speed_m_s = 20.0", "speed_m_s = 1e6", "uav.speed_m_s"),
        ("hover_s = 0.0", "hover_s = 1e308", "uav.hover_s"),
        ("altitude_m = 40.0", "altitude_m = 1e300", "uav.altitude_m"),
        ("rate = 0.15  # high", "rate = 1e300", "traffic.flows[0].rate"),
        ("default_rate = 0.05", "default_rate = 1e308", "traffic.default_rate"),
        ('id = "A"', 'id = "A\\nB"', "nodes[0].id"),
        ('id = "A"', 'id = "A\\u202e"', "nodes[0].id"),
        ('id = "A"', 'id = "A\\u200b"', "nodes[0].id"),
        ('id = "A"', 'id = "' + "A" * 200 + '"', "nodes[0].id"),
        ('name = "network1"', 'name = "net\\u0007"', "name"),
        ("lat = 41.300900\nlon = -7.745224", "lat = 90.0\nlon = -7.745224", "nodes[1]"),
        ("[home]\nlat = 41.300000", "[home]\nlat = 40.000000", "home"),
        ("altitude_m = 40.0", "altitude_m = " + "9" * 5000, "invalid TOML"),
    ],
)
def test_extreme_values_are_one_line_exit_2(tmp_path, capsys, old, new, field):
    path = variant(tmp_path, old, new)
    t0 = time.monotonic()
    code, err = cli(["baselines", str(path)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("mavferry: error: ") and "Traceback" not in err
    assert f"{path}: {field}" in err
    assert time.monotonic() - t0 < 10


def test_every_matrix_rate_1e308_is_refused(tmp_path, capsys):
    head = BASE.split("[traffic]")[0]
    rows = ", ".join(
        "[" + ", ".join("0" if i == j else "1e308" for j in range(4)) + "]" for i in range(4)
    )
    path = tmp_path / "m.toml"
    path.write_text(head + f"[traffic]\nrates = [{rows}]\n")
    code, err = cli(["baselines", str(path)], capsys)
    assert code == 2 and "traffic.rates[0][1] = 1e+308 msg/s is more than 100" in err


def test_descend_ends_on_nan_costs():
    """The search guard: a cost that is NaN everywhere (or from some neighbour on) ends
    the descent instead of looping forever (the old `>=` test never held for NaN)."""
    calls = []

    def nan_ad(idx: list[int]) -> float:
        calls.append(1)
        return math.nan if len(calls) > 1 else 1.0

    val, idx = descend(nan_ad, [0, 1, 2, 3], 4, 10)
    assert idx == [0, 1, 2, 3] and val == 1.0
    val, _ = descend(lambda idx: math.nan, [0, 1, 2], 3, 8)
    assert math.isnan(val)


def test_local_search_ends_on_overflowing_legs(network1):
    """Finite inputs whose AD overflows to inf/NaN in the arithmetic end too."""
    from dataclasses import replace

    sc = replace(network1, rates=tuple(tuple(1e308 * x for x in r) for r in network1.rates))
    t0 = time.monotonic()
    with np.errstate(all="ignore"):
        local_search(sc, [0, 1, 2, 3], max_len=10)
    assert time.monotonic() - t0 < 10


@pytest.mark.parametrize(
    "text",
    [
        "x = " + "[" * 100_000 + "]" * 100_000 + "\n",
        "x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n",
        "x = " + "9" * 5000 + "\n",
    ],
    ids=["deep-arrays", "deep-tables", "5000-digits"],
)
def test_parser_failures_are_one_line(tmp_path, text):
    path = tmp_path / "p.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=rf"^{path}: invalid TOML: "):
        load_scenario(path)


def test_node_count_is_capped_before_any_pairwise_work(tmp_path, capsys):
    head = BASE.split("[[nodes]]")[0]
    n = 10_000
    nodes = "".join(
        f'[[nodes]]\nid = "N{k}"\nlat = {41 + k * 1e-4:.6f}\nlon = -7.75\n' for k in range(n)
    )
    path = tmp_path / "big.toml"
    path.write_text(head + nodes + "[traffic]\ndefault_rate = 0.05\n")
    t0 = time.monotonic()
    code, err = cli(["baselines", str(path)], capsys)
    assert (
        code == 2
        and f"nodes has 10,000 nodes; mavferry plans for at most {limits.MAX_NODES}" in err
    )
    assert time.monotonic() - t0 < 15


def test_largest_supported_scenario_loads_fast(tmp_path):
    head = BASE.split("[[nodes]]")[0]
    nodes = "".join(
        f'[[nodes]]\nid = "N{k}"\nlat = {41.3 + (k % 7) * 1e-3:.6f}\nlon = {-7.75 + (k // 7) * 1e-3:.6f}\n'
        for k in range(limits.MAX_NODES)
    )
    path = tmp_path / "max.toml"
    path.write_text(head + nodes + "[traffic]\ndefault_rate = 0.001\n")
    t0 = time.monotonic()
    assert load_scenario(path).n == limits.MAX_NODES
    assert time.monotonic() - t0 < 5


def test_heavy_traffic_is_sampled_not_refused(tmp_path):
    """Issue 28: 90 msg/s per flow at the slowest supported speed (~18 M messages per lap)
    loads; the row's AD is exact and its simulation a stated sample within the budget."""
    path = variant(tmp_path, "default_rate = 0.05  # base", "default_rate = 90.0")
    path.write_text(path.read_text().replace("speed_m_s = 20.0", "speed_m_s = 0.1", 1))
    sc = load_scenario(path)
    route = Route(sc.ids)
    row = route_row(sc, "round robin", route, seed=0, laps=10, flight=scenario_flight(sc))
    assert row["ad_s"] == pytest.approx(analytic_ad(sc, route))
    assert row["sim_share"] < 0.02 and row["sim_messages"] <= 1.01 * limits.SIM_MESSAGE_BUDGET
    assert row["sim_ad_s"] == pytest.approx(row["ad_s"], rel=0.05)


def test_simulation_laps_are_bounded(network1):
    with pytest.raises(MavferryError, match="visits supported"):
        simulate_ad(network1, Route(("A", "B", "C", "D")), laps=10**8)


def test_files_that_are_not_regular_are_refused(tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    t0 = time.monotonic()
    with pytest.raises(ScenarioError, match="is not a regular file"):
        load_scenario(fifo)  # must not block waiting for a writer
    with pytest.raises(ScenarioError, match="is not a regular file"):
        load_scenario("/dev/zero")  # must not read until memory runs out
    assert time.monotonic() - t0 < 5


def test_file_size_is_capped(tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text(BASE + "#" * (limits.MAX_SCENARIO_BYTES + 1) + "\n")
    with pytest.raises(ScenarioError, match="a scenario file may have at most 1,048,576"):
        load_scenario(path)


# ---- fuzz family: random hostile values in every numeric field and id (fixed seed) --------

_FIELDS = [
    "speed_m_s = 20.0",
    "altitude_m = 40.0",
    "hover_s = 0.0",
    "lat = 41.300900",
    "lon = -7.745224",
    "default_rate = 0.05",
    "rate = 0.15",
]
_HOSTILE_NUMBERS = [
    "1e-300", "5e-324", "1e308", "-1e308", "1.7976931348623157e308", "-0.0", "0", "nan", "inf",
    "-inf", "1e-9", "4.9e-300", "123456789012345678901234567890", "9" * 4400, "1e400",
    "0x7fffffffffffffff", "true", '"20"', "[1, 2]", "{a = 1}", "2e5", "3600.0001", "100.0001",
]  # fmt: skip
_HOSTILE_IDS = ["A\\n", "A\\r", "\\u202eA", "A\\u200b", "A\\u0000", "\\t", "*", "A,B", " A", ""]


def _fuzz_variants(count: int, seed: int) -> list[str]:
    rng = random.Random(seed)
    out = []
    for _ in range(count):
        text = BASE
        for _ in range(rng.randint(1, 3)):
            if rng.random() < 0.2:
                text = text.replace('id = "B"', f'id = "{rng.choice(_HOSTILE_IDS)}"', 1)
            else:
                field = rng.choice(_FIELDS)
                key = field.split(" = ")[0]
                text = text.replace(field, f"{key} = {rng.choice(_HOSTILE_NUMBERS)}", 1)
        out.append(text)
    return out


def test_fuzz_scenarios_never_escape_as_another_exception(tmp_path):
    """60 seeded mutations: each loads (then the referee runs on it in bounded time) or is a
    ScenarioError of one line naming the file; nothing else escapes."""
    t0 = time.monotonic()
    refused = 0
    for k, text in enumerate(_fuzz_variants(60, seed=15)):
        path = tmp_path / f"f{k}.toml"
        path.write_text(text)
        try:
            sc = load_scenario(path)
        except ScenarioError as exc:
            msg = str(exc)
            assert msg.startswith(f"{path}: ") and "\n" not in msg, msg
            refused += 1
            continue
        rr = round_robin(sc)
        assert math.isfinite(analytic_ad(sc, rr))
        simulate_ad(sc, rr, laps=20)
    assert refused >= 30  # most mutations are hostile
    assert time.monotonic() - t0 < 30


def test_train_folder_route_json_is_read_safely(tmp_path):
    from mavferry.cli.mission import route_from_dir

    os.mkfifo(tmp_path / "route.json")
    with pytest.raises(MavferryError, match="is not a regular file"):
        route_from_dir(tmp_path)
    (tmp_path / "route.json").unlink()
    (tmp_path / "route.json").write_text('{"route": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(MavferryError, match=r"route\.json: invalid JSON: arrays or objects nested"):
        route_from_dir(tmp_path)


@pytest.mark.parametrize(
    ("line", "field"),
    [
        ("accel_m_s2 = 1e-300", "vehicle.accel_m_s2 = 1e-300 is outside [0.01, 100]"),
        ("speed_cap_m_s = 1e9", "vehicle.speed_cap_m_s = 1000000000.0 is outside [0.1, 100]"),
        ("takeoff_delay_s = 1e308", "vehicle.takeoff_delay_s = 1e+308 is more than 600"),
        ("airframe_overhead = -1", "vehicle.airframe_overhead = -1.0 must be >= 0"),
    ],
)
def test_vehicle_profile_is_bounded(tmp_path, line, field):
    path = tmp_path / "v.toml"
    path.write_text(BASE + f"\n[vehicle]\n{line}\n")
    with pytest.raises(ScenarioError, match=rf"^{path}: {re.escape(field)}"):
        load_scenario(path)
