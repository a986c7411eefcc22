"""Scenario loading: the bundled networks and every kind of bad input."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mavferry.core.scenario import ScenarioError, load_scenario, random_scenario

GOOD = """
name = "t"
[uav]
speed_m_s = 10.0
altitude_m = 30.0
[[nodes]]
id = "A"
lat = 10.0
lon = 20.0
[[nodes]]
id = "B"
lat = 10.01
lon = 20.0
[[nodes]]
id = "C"
lat = 10.0
lon = 20.01
[traffic]
default_rate = 0.05
[[traffic.flows]]
from = "C"
to = "*"
rate = 0.2
[[traffic.flows]]
from = "*"
to = "A"
rate = 0.0
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_bundled_networks(missions_dir):
    expect = {1: (4, "CD"), 2: (4, "AB"), 3: (6, ""), 4: (6, "")}
    for k, (n, high) in expect.items():
        sc = load_scenario(missions_dir / f"network{k}.toml")
        assert sc.n == n and sc.uav.speed_m_s == 20.0 and sc.uav.altitude_m == 40.0
        assert (sc.home_lat_deg, sc.home_lon_deg) == (sc.nodes[0].lat_deg, sc.nodes[0].lon_deg)
        for i, node in enumerate(sc.nodes):
            out = {sc.rates[i][j] for j in range(n) if j != i}
            assert len(out) == 1
            assert sc.rates[i][i] == 0.0
            if node.id in high:
                assert out == {0.15}
    n3 = load_scenario(missions_dir / "network3.toml")
    assert n3.rates[0][1] == 0.01 and n3.rates[1][0] == 0.05
    n4 = load_scenario(missions_dir / "network4.toml")
    assert n4.rates[1][0] == 0.01 and n4.rates[0][1] == 0.05


def test_flows_and_defaults(tmp_path):
    sc = load_scenario(write(tmp_path, GOOD))
    assert sc.uav.hover_s == 0.0
    assert sc.rates == ((0.0, 0.05, 0.05), (0.0, 0.0, 0.05), (0.0, 0.2, 0.0))
    assert sc.home_lat_deg == 10.0
    assert sc.leg_time_s[0, 1] == pytest.approx(sc.distance_m[0, 1] / 10.0)
    assert sc.distance_m[0, 1] == pytest.approx(1105.9, abs=1.0)  # 0.01° of latitude at 10° N


def test_matrix_form(tmp_path):
    text = GOOD.split("[traffic]")[0] + "[traffic]\nrates = [[0, 1, 2], [3, 0, 4], [5, 6, 0]]\n"
    sc = load_scenario(write(tmp_path, text))
    assert sc.rates[2] == (5.0, 6.0, 0.0) and sc.total_rate == 21.0


BAD = [
    (
        'lat = 10.0\nlon = 20.0\n[[nodes]]\nid = "B"',
        'lat = 123.0\nlon = 20.0\n[[nodes]]\nid = "B"',
        "nodes[0].lat = 123.0 is outside [-90, 90]",
    ),
    ("speed_m_s = 10.0", "speed_m_s = 0.0", "uav.speed_m_s = 0.0 must be > 0"),
    ("altitude_m = 30.0", "altitude_m = -1", "uav.altitude_m = -1.0 must be > 0"),
    ("altitude_m = 30.0", "altitude_m = 30.0\nspeed = 3", "uav.speed is not a known key"),
    ('id = "B"', 'id = "A"', "nodes[1].id = 'A' duplicates nodes[0].id"),
    ("default_rate = 0.05", "default_rate = -0.05", "traffic.default_rate = -0.05 is negative"),
    ("default_rate = 0.05", "default_rate = nan", "traffic.default_rate = nan is not finite"),
    ("default_rate = 0.05", "default_rate = inf", "traffic.default_rate = inf is not finite"),
    ('from = "C"', 'from = "Q"', "traffic.flows[0].from = 'Q' is not a node id"),
    ('name = "t"', "", "name is missing"),
    ('name = "t"', 'name = "t"\ncolour = 1', "colour is not a known key"),
    ("[uav]", "[uav]\nhover_s = -2", "uav.hover_s = -2.0 must be >= 0"),
]


@pytest.mark.parametrize(("old", "new", "msg"), BAD)
def test_bad_fields(tmp_path, old, new, msg):
    assert old in GOOD
    p = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert str(exc.value) == f"{p}: {msg}" or str(exc.value).startswith(f"{p}: {msg}")


def test_bad_matrices(tmp_path):
    head = GOOD.split("[traffic]")[0] + "[traffic]\n"
    cases = {
        "rates = [[0, 1], [1, 0]]": "traffic.rates must be a 3x3 matrix",
        "rates = [[0, 1, 1], [1, 0], [1, 1, 0]]": "traffic.rates[1] must have 3 entries",
        "rates = [[1, 1, 1], [1, 0, 1], [1, 1, 0]]": "traffic.rates[0][0] = 1.0 must be 0",
        "rates = [[0, 1, 1], [1, 0, -1], [1, 1, 0]]": "traffic.rates[1][2] = -1.0 is negative",
        'rates = [[0, 1, 1], [1, 0, "x"], [1, 1, 0]]': "traffic.rates[1][2] = 'x' is not a number",
        "rates = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]": "traffic every rate is zero",
    }
    for body, msg in cases.items():
        p = write(tmp_path, head + body + "\n")
        with pytest.raises(ScenarioError, match=r"^" + str(p).replace(".", r"\.") + ": ") as exc:
            load_scenario(p)
        assert msg in str(exc.value), (body, str(exc.value))


def test_too_few_nodes_missing_file_invalid_toml(tmp_path):
    one = (
        GOOD.split("[[nodes]]")[0]
        + '[[nodes]]\nid = "A"\nlat = 1.0\nlon = 2.0\n[traffic]\ndefault_rate = 1\n'
    )
    with pytest.raises(ScenarioError, match="nodes has 1 node"):
        load_scenario(write(tmp_path, one))
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_scenario(write(tmp_path, "name = \n"))


def test_random_scenario_is_valid_and_seeded():
    a, b = random_scenario(12, seed=3), random_scenario(12, seed=3)
    assert a == b and a.n == 12 and a.ids[-1] == "L"
    assert random_scenario(30, seed=0).ids[26] == "AA"
    assert all(math.isfinite(x) for x in a.leg_time_s.ravel())


def test_colocated_nodes_are_rejected(tmp_path):
    text = GOOD.replace('id = "C"\nlat = 10.0\nlon = 20.01', 'id = "C"\nlat = 10.0\nlon = 20.0')
    p = write(tmp_path, text)
    with pytest.raises(
        ScenarioError, match=r"nodes\[2\] \('C'\) is 0.00 m from nodes\[0\] \('A'\)"
    ):
        load_scenario(p)


def test_unreadable_files_are_named_once_for_every_kind(tmp_path):
    from mavferry.core.scenario import load_vehicle
    from mavferry.mission.formats import MissionFileError, read_mission

    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe")
    with pytest.raises(ScenarioError, match=r"is a directory, not a scenario file$"):
        load_scenario(tmp_path)
    with pytest.raises(ScenarioError, match=r"no such vehicle file$"):
        load_vehicle(tmp_path / "v.toml")
    with pytest.raises(ScenarioError, match=r"not UTF-8 text \(byte 0\)$"):
        load_scenario(tmp_path / "bin.toml")
    with pytest.raises(MissionFileError, match=r"no such mission file$"):
        read_mission(tmp_path / "m.waypoints")
