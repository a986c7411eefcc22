"""The fleet referee: K = 1 is the one-ferry referee, closed forms by hand, the
backward sweep against a forward-routed event simulation, and the K-ferry lower bound."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario, random_scenario, scenario_from_dict
from mavferry.dtn.fleet import (
    FleetError,
    FleetPlan,
    fleet_ad,
    fleet_lower_bound_s,
    simulate_fleet_ad,
)
from mavferry.dtn.metrics import analytic_ad, lower_bound_s


def line3(rate_ac: float = 0.1) -> Scenario:
    """A, B, C on the equator 0.01° apart (equal legs); only A→C traffic."""
    return scenario_from_dict(
        {
            "name": "line",
            "uav": {"speed_m_s": 10.0, "altitude_m": 30.0},
            "nodes": [
                {"id": "A", "lat": 0.0, "lon": 0.0},
                {"id": "B", "lat": 0.0, "lon": 0.01},
                {"id": "C", "lat": 0.0, "lon": 0.02},
            ],
            "traffic": {"default_rate": 0.0, "flows": [{"from": "A", "to": "C", "rate": rate_ac}]},
        }
    )


def shared(sc: Scenario, route: str, k: int) -> FleetPlan:
    r = Route.parse(route)
    lap = r.lap_time_s(sc)
    return FleetPlan((r,) * k, tuple(f * lap / k for f in range(k)))


@pytest.mark.parametrize("route", ["A,B,C,D,C,B", "A,B,C,D", "A,D,B,C,B", "A,C,B,D,B,C,D"])
@pytest.mark.parametrize("offset", [0.0, 41.7])
def test_one_ferry_is_the_single_referee(network1, route, offset):
    r = Route.parse(route)
    got = fleet_ad(network1, FleetPlan((r,), (offset,)))
    assert got.periodic
    assert got.ad_s == pytest.approx(analytic_ad(network1, r), rel=1e-12, abs=0)


def test_one_ferry_random_scenario():
    sc = random_scenario(7, seed=4)
    r = Route.parse("A,C,B,D,E,F,G,E,B")
    assert fleet_ad(sc, FleetPlan((r,), (0.0,))).ad_s == pytest.approx(
        analytic_ad(sc, r), rel=1e-12, abs=0
    )


@pytest.mark.parametrize("k", [2, 3, 4])
def test_shared_tour_waiting_falls_as_one_over_k(network1, k):
    # A tour visits each node once per lap: with even offsets a message waits L/(2K)
    # instead of L/2 and rides exactly as with one ferry (nothing to gain by a hand-over:
    # every later ferry at a node is behind on the same path).
    r = Route.parse("A,B,C,D")
    lap = r.lap_time_s(network1)
    want = analytic_ad(network1, r) - lap / 2 * (1 - 1 / k)
    assert fleet_ad(network1, shared(network1, "A,B,C,D", k)).ad_s == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("phase", [0.0, 1.0, 1.05, 0.95, 1.5])
def test_hand_over_closed_form(phase):
    # Ferry 1 shuttles A,B (at A at 0, at B at τ, lap 2τ), ferry 2 shuttles B,C from B at φ.
    # A→C waits τ on average at A, rides τ to B, waits (φ - τ) mod 2τ for ferry 2, rides τ.
    sc = line3()
    tau = float(sc.leg_time_s[0, 1])
    phi = phase * tau
    plan = FleetPlan((Route.parse("A,B"), Route.parse("B,C")), (0.0, phi))
    got = fleet_ad(sc, plan)
    assert got.periodic
    assert got.ad_s == pytest.approx(3 * tau + (phi - tau) % (2 * tau), rel=1e-9)


def test_simulation_agrees_hand_over():
    sc = line3()
    tau = float(sc.leg_time_s[0, 1])
    plan = FleetPlan((Route.parse("A,B"), Route.parse("B,C")), (0.0, 1.3 * tau))
    sim = simulate_fleet_ad(sc, plan, laps=300, seed=3)
    ad = fleet_ad(sc, plan).ad_s
    assert sim.delivered == sim.messages > 1000
    assert abs(sim.ad_s - ad) < 2.5 * sim.ci95_s, (sim, ad)


@pytest.mark.parametrize(("route", "k"), [("A,B,C,D,C,B", 2), ("A,B,C,D,C,B", 3), ("A,D,B,C,B", 2)])
def test_simulation_agrees_shared(network1, route, k):
    plan = shared(network1, route, k)
    sim = simulate_fleet_ad(network1, plan, laps=200, seed=7)
    ad = fleet_ad(network1, plan).ad_s
    assert abs(sim.ad_s - ad) < 2.5 * sim.ci95_s, (sim, ad)
    assert 0 < sim.ci95_s < 0.02 * ad


def test_simulation_agrees_unequal_laps():
    # Two routes of different laps sharing C: not periodic, the window estimate.
    sc = random_scenario(6, seed=3)
    plan = FleetPlan((Route.parse("A,B,C"), Route.parse("C,D,E,F")), (0.0, 17.0))
    got = fleet_ad(sc, plan)
    assert not got.periodic
    assert got.spread_s < 0.005 * got.ad_s
    sim = simulate_fleet_ad(sc, plan, laps=300, seed=1)
    assert abs(sim.ad_s - got.ad_s) < 2.5 * sim.ci95_s + got.spread_s, (sim, got)


def test_hand_over_never_hurts_shared_route(network1):
    # Earliest arrival is at least as good as riding the pick-up ferry: with K ferries
    # and no hand-over the ride is the one-ferry ride, so AD ≤ wait(K) + ride(1).
    r = Route.parse("A,B,C,D,C,B")
    one = fleet_ad(network1, FleetPlan((r,), (0.0,)))
    two = fleet_ad(network1, shared(network1, str(r), 2))
    assert two.ad_s < one.ad_s
    assert np.nanmax(two.per_pair_s - one.per_pair_s) < 1e-9


def test_simulation_is_seeded(network1):
    plan = shared(network1, "A,B,C,D", 2)
    assert simulate_fleet_ad(network1, plan, laps=50, seed=1) == simulate_fleet_ad(
        network1, plan, laps=50, seed=1
    )
    assert simulate_fleet_ad(network1, plan, laps=50, seed=1) != simulate_fleet_ad(
        network1, plan, laps=50, seed=2
    )


def test_lower_bound_properties(network1):
    lbs = [fleet_lower_bound_s(network1, k) for k in range(1, 6)]
    assert lbs[0] > lower_bound_s(network1)
    assert all(a > b for a, b in itertools.pairwise(lbs))
    wait1 = lbs[0] - lower_bound_s(network1)
    assert lbs[3] - lower_bound_s(network1) == pytest.approx(wait1 / 4)
    with pytest.raises(FleetError):
        fleet_lower_bound_s(network1, 0)


def test_lower_bound_below_random_plans():
    # The bound must hold for every plan: random fleets of random routes and offsets.
    rng = np.random.default_rng(0)
    for trial in range(40):
        n = int(rng.integers(3, 7))
        sc = random_scenario(n, seed=trial)
        k = int(rng.integers(1, 4))
        routes = []
        for f in range(k):
            m = int(rng.integers(2, n + 3))
            seq = [int(rng.integers(n))]
            while len(seq) < m:
                nxt = int(rng.integers(n))
                if nxt != seq[-1]:
                    seq.append(nxt)
            if seq[0] == seq[-1]:
                seq.pop()
            if f == 0:  # ferry 0 covers every node so that the fleet is connected
                seq = list(range(n)) + seq
                seq = [v for p, v in enumerate(seq) if p == 0 or v != seq[p - 1]]
                if seq[0] == seq[-1]:
                    seq.pop()
            if len(seq) < 2:
                seq = [0, 1]
            routes.append(Route.from_indices(sc, seq))
        offsets = tuple(float(x) for x in rng.uniform(0, 300, size=k))
        got = fleet_ad(sc, FleetPlan(tuple(routes), offsets), horizon_laps=60)
        assert got.ad_s >= fleet_lower_bound_s(sc, k) - got.spread_s, (trial, routes, got)


def test_bad_plans(network1):
    with pytest.raises(FleetError, match="no ferry visits D"):
        fleet_ad(network1, FleetPlan((Route.parse("A,B,C"),), (0.0,)))
    with pytest.raises(FleetError, match="2 routes but 1 offsets"):
        FleetPlan((Route.parse("A,B"), Route.parse("C,D")), (0.0,))
    with pytest.raises(FleetError, match="at least one route"):
        FleetPlan((), ())
    with pytest.raises(FleetError, match="not finite"):
        FleetPlan((Route.parse("A,B,C,D"),), (math.nan,))
    # two routes that share no node: traffic between them has no journey
    split = fleet_ad(network1, FleetPlan((Route.parse("A,B"), Route.parse("C,D")), (0.0, 0.0)))
    assert split.ad_s == math.inf
