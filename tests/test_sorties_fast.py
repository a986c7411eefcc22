"""The sorties search's incremental figures (issue 28) against the leg-by-leg timelines.

The reference is the old computation itself: :class:`_Table` with the pieces switched
off compiles and times every candidate sortie item by item.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mavferry.core.route import Route
from mavferry.core.vehicle import VehicleProfile
from mavferry.core.wind import Wind
from mavferry.learners.scale_layouts import scale_scenario
from mavferry.mission.compiler import best_rotation
from mavferry.mission.sorties import (
    EnergyError,
    _search,
    _Table,
    sortie_scenario,
)
from mavferry.timing.flight import scenario_flight


class _LegByLeg(_Table):
    """The reference: every sortie compiled and timed item by item."""

    _pieces = None  # type: ignore[assignment]


CASES = [
    # (nodes, family, seed, pack mAh, hover s, kinematics, wind m/s)
    (8, "square", 1, 30000, 10.0, "multicopter", 0.0),
    (9, "valley", 2, 90000, 0.0, "multicopter", 0.0),  # flown through: corners
    (10, "clusters", 3, 40000, 5.0, "constant", 0.0),
    (7, "square", 4, 25000, 0.0, "multicopter", 6.0),
    (6, "valley", 5, 90000, 10.0, "multicopter", 3.0),
]


@pytest.mark.parametrize(("n", "family", "seed", "mah", "hover_s", "kin", "wind_m_s"), CASES)
def test_fast_figures_equal_the_leg_by_leg_ones(n, family, seed, mah, hover_s, kin, wind_m_s):
    sc = scale_scenario(n, family, seed=seed)
    sc = dataclasses.replace(
        sc,
        uav=dataclasses.replace(sc.uav, hover_s=hover_s),
        vehicle=VehicleProfile(battery_mah=mah),
        wind=Wind(wind_m_s, 250.0),
    )
    sc = sortie_scenario(sc)
    flight = scenario_flight(sc, kin)
    cycle = best_rotation(sc, Route(sc.ids))
    fast = _Table(sc, cycle, flight, 2.0, 5 * n)
    slow = _LegByLeg(sc, cycle, flight, 2.0, 5 * n)
    assert fast._pieces is not None  # the fast path is the one under test
    m = fast.m
    for o in range(m):
        for v in range(1, 3 * m + 2):
            assert fast.energy_wh(o, v) == pytest.approx(slow.energy_wh(o, v), rel=1e-12)
            fe, fd, ft = fast.figures(o, v)
            se, sd, st = slow.figures(o, v)
            assert fe == pytest.approx(se, rel=1e-12)
            assert fd == pytest.approx(sd, rel=1e-12, abs=1e-9)
            assert ft == pytest.approx(st, rel=1e-12)
    assert fast.feasible == slow.feasible
    policy_f, choices_f = _search(fast)
    policy_s, choices_s = _search(slow)
    assert policy_f == policy_s
    assert [(c.label, c.pattern) for c in choices_f] == [(c.label, c.pattern) for c in choices_s]
    for cf, cs in zip(choices_f, choices_s, strict=True):
        assert cf.ad_s == pytest.approx(cs.ad_s, rel=1e-12)


def test_an_unreachable_node_is_refused_before_the_search():
    sc = scale_scenario(8, "valley", seed=2)
    sc = dataclasses.replace(sc, vehicle=VehicleProfile(battery_mah=20000))
    flight = scenario_flight(sc, "multicopter")
    table = _Table(sc, best_rotation(sc, Route(sc.ids)), flight, 2.0, 5 * 8)
    far = [o for o in range(table.m) if table.energy_wh(o, 1) > table.usable_wh]
    assert far  # the layout is wider than the pack's reach
    node = table.cycle.nodes[far[0]]
    with pytest.raises(EnergyError, match=f"a sortie from {node} .* Wh usable"):
        _search(table)
    assert "feasible" not in table.__dict__  # refused before the candidates were formed


def test_rotated_pieces_equal_the_pieces_read_off_the_rotated_cycle():
    sc = dataclasses.replace(
        scale_scenario(9, "square", seed=3), vehicle=VehicleProfile(battery_mah=30000)
    )
    flight = scenario_flight(sc, "multicopter")
    cycle = Route(sc.ids)
    pieces = _Table(sc, cycle, flight, 2.0, 45)._pieces
    again = _Table(sc, cycle.rotated(4), flight, 2.0, 45)._pieces
    assert pieces is not None and again is not None
    for f in dataclasses.fields(pieces):
        np.testing.assert_allclose(
            getattr(pieces.rotated(4), f.name), getattr(again, f.name), rtol=1e-12
        )
