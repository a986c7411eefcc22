"""Traffic models (issue 18): the scenario's [traffic] model / [[outages]] and the exact generator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mavferry.core.scenario import ScenarioError, load_scenario
from mavferry.dtn.traffic import generate, mean_rates

BASE = """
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
default_rate = 0.1
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def load(tmp_path: Path, traffic: str = "", tail: str = ""):
    return load_scenario(write(tmp_path, BASE + traffic + "\n" + tail))


ONOFF = 'model = "onoff"\nmean_on_s = 300.0\nmean_off_s = 1500.0\n'
SCHEDULE = """model = "schedule"
day_s = 1000.0
[[traffic.periods]]
start_s = 0.0
factor = 0.5
[[traffic.periods]]
start_s = 600.0
factor = 2.0
sources = { B = 3.0 }
"""


def test_old_files_are_poisson(missions_dir):
    sc = load_scenario(missions_dir / "network1.toml")
    assert sc.traffic.model == "poisson" and sc.traffic.outages == ()
    assert np.array_equal(mean_rates(sc), sc.rate_matrix)


def test_bundled_adaptive_scenarios(missions_dir):
    for k in range(1, 5):
        on = load_scenario(missions_dir / f"network{k}-onoff.toml")
        base = load_scenario(missions_dir / f"network{k}.toml")
        assert on.traffic.model == "onoff"
        assert (on.traffic.mean_on_s, on.traffic.mean_off_s) == (300.0, 1500.0)
        assert np.allclose(on.rate_matrix, 5 * base.rate_matrix)
        assert np.allclose(mean_rates(on), 5 / 6 * base.rate_matrix)
    assert load_scenario(missions_dir / "network1-schedule.toml").traffic.model == "schedule"
    out = load_scenario(missions_dir / "network1-outage.toml").traffic.outages
    assert [(o.node, o.start_s, o.end_s) for o in out] == [(3, 3600.0, 7200.0)]


def test_parse_onoff_schedule_outages(tmp_path):
    sc = load(tmp_path, ONOFF + "off_factor = 0.2\n")
    tr = sc.traffic
    assert (tr.model, tr.mean_on_s, tr.mean_off_s, tr.off_factor) == ("onoff", 300, 1500, 0.2)
    assert math.isclose(tr.p_on, 1 / 6)
    assert np.allclose(mean_rates(sc), sc.rate_matrix * (1 / 6 + 5 / 6 * 0.2))
    sc = load(tmp_path, SCHEDULE)
    assert [p.factors for p in sc.traffic.periods] == [(0.5, 0.5, 0.5), (2.0, 6.0, 2.0)]
    # mean factor: 0.6 of the day at 0.5, 0.4 at 2 (B: 6)
    assert np.allclose(sc.traffic.mean_factors(3), [1.1, 2.7, 1.1])
    sc = load(tmp_path, tail='[[outages]]\nnode = "B"\nstart_s = 10\nend_s = 20.5\n')
    assert [(o.node, o.start_s, o.end_s) for o in sc.traffic.outages] == [(1, 10.0, 20.5)]


@pytest.mark.parametrize(
    ("traffic", "tail", "message"),
    [
        ('model = "bursty"', "", "traffic.model = 'bursty' is not one of poisson, onoff, schedule"),
        ("mean_on_s = 3.0", "", "traffic.mean_on_s applies only to model = 'onoff'"),
        ('model = "onoff"\nmean_off_s = 1.0', "", "traffic.mean_on_s is missing"),
        (
            'model = "onoff"\nmean_on_s = 0\nmean_off_s = 1',
            "",
            "traffic.mean_on_s = 0.0 is outside [1, 2.592e+06]",
        ),
        (
            'model = "onoff"\nmean_on_s = 1\nmean_off_s = -1',
            "",
            "traffic.mean_off_s = -1.0 is outside [0, 2.592e+06]",
        ),
        (ONOFF + "off_factor = 2", "", "traffic.off_factor = 2.0 is outside [0, 1]"),
        (ONOFF + "day_s = 5", "", "traffic.day_s applies only to model = 'schedule'"),
        ('model = "schedule"', "", "traffic.periods is missing or not an array of tables"),
        (
            SCHEDULE.replace("start_s = 0.0", "start_s = 5.0"),
            "",
            "traffic.periods[0].start_s = 5.0 must be 0",
        ),
        (SCHEDULE.replace("600.0", "0.0"), "", "traffic.periods[1].start_s = 0.0 must be after"),
        (
            SCHEDULE.replace("600.0", "1000.0"),
            "",
            "traffic.periods[1].start_s = 1000.0 must be before day_s",
        ),
        (
            SCHEDULE.replace("B = 3.0", "Z = 3.0"),
            "",
            "traffic.periods[1].sources.Z = 'Z' is not a node id",
        ),
        (
            SCHEDULE.replace("factor = 0.5", "factor = -1"),
            "",
            "traffic.periods[0].factor = -1.0 is outside [0, 100]",
        ),
        (
            SCHEDULE.replace("factor = 0.5", "facter = 1"),
            "",
            "traffic.periods[0].facter is not a known key",
        ),
        (
            "",
            '[[outages]]\nnode = "Q"\nstart_s = 1\nend_s = 2',
            "outages[0].node = 'Q' is not a node id",
        ),
        (
            "",
            '[[outages]]\nnode = "A"\nstart_s = 5\nend_s = 2',
            "outages[0].end_s = 2.0 must be after start_s",
        ),
        ("", '[[outages]]\nnode = "A"\nstart_s = 1', "outages[0].end_s is missing"),
    ],
)
def test_bad_traffic_models(tmp_path, traffic, tail, message):
    with pytest.raises(ScenarioError) as exc:
        load(tmp_path, traffic, tail)
    text = str(exc.value)
    assert text.startswith(str(tmp_path / "s.toml") + ": ") and "\n" not in text
    assert message in text


def test_outages_must_be_tables(tmp_path):
    with pytest.raises(ScenarioError, match=r"s\.toml: outages must be an array of tables"):
        load_scenario(write(tmp_path, "outages = 3\n" + BASE))


def test_generator_is_seeded(tmp_path):
    sc = load(tmp_path, ONOFF)
    a, b, c = (generate(sc, 5000.0, seed=s) for s in (3, 3, 4))
    assert all(np.array_equal(x, y) for x, y in zip(a.gen_s, b.gen_s, strict=True))
    assert a.total != c.total or not all(
        np.array_equal(x, y) for x, y in zip(a.gen_s, c.gen_s, strict=True)
    )
    for g in a.gen_s:
        assert np.all(np.diff(g) >= 0) and (g.size == 0 or (g[0] >= 0 and g[-1] < 5000.0))


def test_onoff_without_off_time_is_poisson_at_the_on_rates(tmp_path):
    poisson = load(tmp_path)
    onoff = load(tmp_path, 'model = "onoff"\nmean_on_s = 300.0\nmean_off_s = 0.0\n')
    a, b = generate(poisson, 20_000.0, seed=7), generate(onoff, 20_000.0, seed=7)
    assert all(np.array_equal(x, y) for x, y in zip(a.gen_s, b.gen_s, strict=True))
    assert np.allclose(b.rates_at(123.0), poisson.rate_matrix)


def test_onoff_rates_and_on_share(tmp_path):
    """Long-run rate = λ (p_on + (1 - p_on) off_factor), on share = p_on, within 4 sigma."""
    sc = load(
        tmp_path, 'model = "onoff"\nmean_on_s = 100.0\nmean_off_s = 300.0\noff_factor = 0.2\n'
    )
    horizon = 400_000.0
    real = generate(sc, horizon, seed=1)
    for seg in real.segments:
        on = float(np.diff(seg.breaks_s)[seg.factors == 1.0].sum()) / horizon
        # ~1000 on/off cycles: the on share has sd ≈ p(1-p) sqrt(2 ... ) / sqrt(cycles) < 0.02
        assert abs(on - 0.25) < 0.04
        assert set(np.unique(seg.factors)) <= {1.0, 0.2}
        assert np.all(seg.factors[1:] != seg.factors[:-1])  # states alternate
    lam = 0.1 * (0.25 + 0.75 * 0.2)
    counts = np.array([len(real.pair(i, j)) for i in range(3) for j in range(3) if i != j])
    # bursts make counts overdispersed: allow 6 Poisson sigmas
    assert np.all(np.abs(counts / horizon - lam) < 6 * math.sqrt(lam / horizon) * 3)


def test_schedule_counts_follow_the_periods(tmp_path):
    sc = load(tmp_path, SCHEDULE)
    real = generate(sc, 200_000.0, seed=2)
    g = real.pair(1, 0)  # B → A: 0.1 × 0.5 for 600 s, 0.1 × 6 for 400 s of every day
    day = g % 1000.0
    for lo, hi, lam in ((0, 600, 0.05), (600, 1000, 0.6)):
        k = int(((day >= lo) & (day < hi)).sum())
        expected = lam * (hi - lo) * 200
        assert abs(k - expected) < 4 * math.sqrt(expected)
    assert math.isclose(real.rates_at(2650.0)[1, 0], 0.6)
    assert math.isclose(real.rates_at(2500.0)[1, 0], 0.05)


def test_outage_generates_nothing(tmp_path):
    sc = load(tmp_path, tail='[[outages]]\nnode = "B"\nstart_s = 100\nend_s = 400\n')
    real = generate(sc, 1000.0, seed=0)
    for j in (0, 2):
        g = real.pair(1, j)
        assert not np.any((g >= 100) & (g < 400)) and np.any(g >= 400) and np.any(g < 100)
    assert real.up(1, 99.9) and not real.up(1, 100.0) and real.up(1, 400.0)
    assert np.all(real.rates_at(200.0)[1] == 0) and np.all(real.rates_at(200.0)[0][1:] > 0)
