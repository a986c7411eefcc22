"""Planned vs flown timelines compared on the same messages."""

from __future__ import annotations

import pytest

from mavferry.core.route import Route
from mavferry.dtn.metrics import analytic_ad, route_timeline
from mavferry.dtn.timelines import Visit, compare_timelines


def planned(sc, route, laps, stretch=1.0, offset=0.0):
    nodes, times = route_timeline(sc, route.validate(sc), laps)
    return [Visit(n, offset + stretch * t) for n, t in zip(nodes, times, strict=True)]


def test_identical_timelines_agree_exactly(network1):
    r = Route.parse("A,B,C,D,C,B")
    p = planned(network1, r, 60)
    f = planned(network1, r, 60, offset=1234.5)  # another clock: aligned on the first visit
    cmp = compare_timelines(network1, p, f, lap_visits=len(r), seed=3)
    assert cmp.relative_gap == pytest.approx(0.0, abs=1e-12)
    assert cmp.planned.delivery_ratio == 1.0
    assert cmp.planned.ad_s == pytest.approx(analytic_ad(network1, r), rel=0.04)
    assert 0.9 < cmp.flown_flight.delivery_ratio < 1.0


def test_slower_flight_shows_its_gap(network1):
    r = Route.parse("A,B,C,D")
    p = planned(network1, r, 60)
    f = planned(network1, r, 60, stretch=1.05)
    cmp = compare_timelines(network1, p, f, lap_visits=len(r), seed=1)
    assert cmp.relative_gap == pytest.approx(0.05, abs=0.003)


def test_missing_node_in_flight_loses_messages(network1):
    r = Route.parse("A,B,C,D")
    p = planned(network1, r, 30)
    f = [v for v in p if v.node != 3]
    cmp = compare_timelines(network1, p, f, lap_visits=len(r), seed=1)
    assert cmp.flown.delivery_ratio < 0.7 and cmp.planned.delivery_ratio == 1.0
