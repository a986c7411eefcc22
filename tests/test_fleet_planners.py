"""Fleet planners: K = 1 is the single-ferry best, even offsets, clustering, the
local-traffic case where partitioned routes win, and the lower bound holding."""

from __future__ import annotations

import numpy as np
import pytest

from mavferry.core.route import Route
from mavferry.core.scenario import load_scenario, random_scenario, villages_scenario
from mavferry.dtn.fleet import FleetError, fleet_ad, fleet_lower_bound_s
from mavferry.dtn.metrics import analytic_ad
from mavferry.planners.baselines import best_cycle
from mavferry.planners.fleet import (
    FLEET_STRATEGIES,
    check_fleet_size,
    compare_fleet,
    k_medoids,
    partition,
    shared_route,
)


def test_k1_strategies_are_single_ferry(network1):
    best = best_cycle(network1)
    for name in ("shared", "partition"):
        plan = FLEET_STRATEGIES[name](network1, 1, best=best)
        assert plan.routes == (best,)
        assert fleet_ad(network1, plan).ad_s == pytest.approx(
            analytic_ad(network1, best), rel=1e-12
        )


def test_shared_even_offsets(network1):
    plan = shared_route(network1, 3, Route.parse("A,B,C,D,C,B"))
    lap = plan.routes[0].lap_time_s(network1)
    assert len(set(plan.routes)) == 1
    assert plan.offsets_s == pytest.approx((0.0, lap / 3, 2 * lap / 3))


def test_k_medoids_finds_the_villages():
    sc = villages_scenario(3, 4)
    groups = k_medoids(np.asarray(sc.leg_time_s), 3)
    assert [{sc.ids[v][0] for v in g} for g in groups] == [{"A"}, {"B"}, {"C"}]
    assert sorted(len(g) for g in groups) == [4, 4, 4]


def test_partition_wins_on_local_traffic():
    # Three villages 2.6 km apart with little traffic between them: dedicated
    # ferries with exchange nodes beat three ferries on the one best route.
    sc = villages_scenario(3, 3)
    part = partition(sc, 3)
    shared = shared_route(sc, 3)
    assert {v for r in part.routes for v in r.nodes} == set(sc.ids)
    ad_part, ad_shared = fleet_ad(sc, part).ad_s, fleet_ad(sc, shared).ad_s
    assert ad_part < ad_shared
    assert ad_part > fleet_lower_bound_s(sc, 3)


def test_compare_rows_respect_lower_bound_and_agree_with_simulation():
    sc = random_scenario(6, seed=2)
    rows = compare_fleet(sc, 2, laps=100)
    assert [r["strategy"].split()[0] for r in rows] == [
        "shared",
        "shared-tsp",
        "shared-K",
        "partition",
    ]
    for r in rows:
        assert r["ad_s"] >= r["lower_bound_s"]
        assert abs(r["sim_ad_s"] - r["ad_s"]) < 2.5 * r["sim_ci95_s"] + r["spread_s"], r
        assert len(r["routes"]) == len(r["offsets_s"]) == 2


@pytest.mark.parametrize("k", [0, -1, 5])
def test_fleet_size_errors(network1, k):
    with pytest.raises(FleetError, match="--uavs"):
        check_fleet_size(network1, k)


def test_shared_search_improves_on_the_one_ferry_cycle(missions_dir):
    # Descent from the one-ferry best: on network4 with 3 ferries the fleet optimum is
    # another cycle (the wait shrinks, hand-overs make revisits pay).
    sc = load_scenario(missions_dir / "network4.toml")
    best = Route.parse("A,F,E,D,F,B,C,B")  # best_cycle(network4), docs/referee.md
    base = fleet_ad(sc, shared_route(sc, 3, best)).ad_s
    found = FLEET_STRATEGIES["shared-K"](sc, 3, best=best)
    assert fleet_ad(sc, found).ad_s < 0.95 * base
    assert found.routes[0] != best
