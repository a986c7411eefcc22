"""The AD referee: analytic AD, event simulation, replay and the lower bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavferry.core.route import Route, RouteError
from mavferry.core.scenario import random_scenario
from mavferry.dtn.metrics import (
    analytic_ad,
    analytic_ad_idx,
    lower_bound_s,
    replay,
    route_timeline,
    simulate_ad,
    t975,
)


def test_reference_values(network1):
    assert analytic_ad(network1, Route.parse("A,B,C,D,C,B")) == pytest.approx(96.2, abs=0.05)
    assert analytic_ad(network1, Route.parse("A,B,C,D")) == pytest.approx(128.7, abs=0.05)


def test_two_node_shuttle_closed_form():
    # Shuttle A,B with leg T: a message waits T on average (gap 2T, half of it) and rides T.
    sc = random_scenario(2, seed=1)
    leg = sc.leg_time_s[0, 1]
    assert analytic_ad(sc, Route.parse("A,B")) == pytest.approx(2 * leg)


@pytest.mark.parametrize("route", ["A,B,C,D,C,B", "A,B,C,D", "A,D,B,C,B", "A,C,B,D,B,C,D"])
def test_simulation_agrees_with_analytic(network1, route):
    r = Route.parse(route)
    sim = simulate_ad(network1, r, laps=300, seed=5)
    ad = analytic_ad(network1, r)
    assert abs(sim.ad_s - ad) < 2.5 * sim.ci95_s, (sim, ad)
    assert 0 < sim.ci95_s < 0.02 * ad
    assert 0.98 < sim.delivery_ratio < 1.0


def test_simulation_is_seeded(network1):
    r = Route.parse("A,B,C,D")
    assert simulate_ad(network1, r, seed=1) == simulate_ad(network1, r, seed=1)
    assert simulate_ad(network1, r, seed=1) != simulate_ad(network1, r, seed=2)


def test_rotation_invariant_direction_matters(network1):
    r = Route.parse("A,B,D,C,B")
    ads = {round(analytic_ad(network1, r.rotated(k)), 9) for k in range(len(r))}
    assert len(ads) == 1
    assert analytic_ad(network1, Route.parse("A,B,C,D")) != pytest.approx(
        analytic_ad(network1, Route.parse("A,D,C,B"))
    )


def test_lower_bound(network1):
    lam = network1.rate_matrix
    expect = (lam * network1.distance_m / 20.0).sum() / lam.sum()
    assert lower_bound_s(network1) == pytest.approx(expect)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(3, 7), st.integers(0, 10_000), st.lists(st.integers(0, 6), min_size=0, max_size=8)
)
def test_analytic_ad_properties(n, seed, extra):
    sc = random_scenario(n, seed=seed)
    idx = list(range(n)) + [e % n for e in extra]
    idx = [v for k, v in enumerate(idx) if k == 0 or v != idx[k - 1]]
    if idx[0] == idx[-1]:
        idx.pop()
    ad = analytic_ad_idx(sc.leg_time_s, sc.rate_matrix, idx)
    assert lower_bound_s(sc) <= ad + 1e-9
    lap = sum(sc.leg_time_s[idx[k], idx[(k + 1) % len(idx)]] for k in range(len(idx)))
    assert ad <= 2 * lap + 1e-9  # wait < one lap, ride < one lap


def test_unvisited_node_is_infinite_and_route_errors(network1):
    assert math.isinf(analytic_ad_idx(network1.leg_time_s, network1.rate_matrix, [0, 1, 2]))
    with pytest.raises(RouteError, match="never visits D"):
        analytic_ad(network1, Route.parse("A,B,C"))
    with pytest.raises(RouteError, match="unknown node 'Z'"):
        analytic_ad(network1, Route.parse("A,B,C,Z"))
    with pytest.raises(RouteError, match="twice in a row"):
        Route.parse("A,B,C,A")


def test_replay_counts_undelivered(network1):
    idx = Route.parse("A,B,C,D").validate(network1)
    nodes, times = route_timeline(network1, idx, laps=5)
    rng = np.random.default_rng(0)
    res = replay(nodes, times, network1.rate_matrix, start_s=0.0, end_s=times[-1], rng=rng)
    assert 0.5 < res.delivery_ratio < 1.0  # the last lap's messages are still aboard or waiting
    assert res.delivered < res.generated
    # a timeline that never visits D delivers nothing to D and nothing from D
    keep = [k for k, v in enumerate(nodes) if v != 3]
    res2 = replay(
        [nodes[k] for k in keep],
        [times[k] for k in keep],
        network1.rate_matrix,
        start_s=0.0,
        end_s=times[-1],
        rng=np.random.default_rng(0),
    )
    assert res2.delivery_ratio < res.delivery_ratio


def test_t_quantiles():
    assert t975(29) == pytest.approx(2.045, abs=1e-3)
    assert t975(100) == pytest.approx(1.984, abs=2e-3)
    assert t975(5) == pytest.approx(2.571, abs=1e-3)
