"""Baselines: exact TSP, greedy, and the best-cycle search (the bar for the learners)."""

from __future__ import annotations

import itertools

import pytest

from mavferry.core.io import bundled_scenario
from mavferry.core.route import Route
from mavferry.core.scenario import load_scenario, random_scenario
from mavferry.dtn.metrics import analytic_ad
from mavferry.planners.baselines import best_cycle, greedy, round_robin, tsp


def tour_len(sc, idx):
    return sum(sc.leg_time_s[idx[k], idx[(k + 1) % len(idx)]] for k in range(len(idx)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tsp_is_exact_on_small_instances(seed):
    sc = random_scenario(7, seed=seed)
    best = min(tour_len(sc, [0, *p]) for p in itertools.permutations(range(1, 7)))
    route = tsp(sc)
    assert sorted(route.nodes) == sorted(sc.ids)
    assert tour_len(sc, route.validate(sc)) == pytest.approx(best)
    # the direction with the lower AD is returned
    assert analytic_ad(sc, route) <= analytic_ad(sc, route.reversed()) + 1e-9


def test_tsp_heuristic_beyond_held_karp():
    sc = random_scenario(16, seed=4)
    route = tsp(sc)
    assert sorted(route.nodes) == sorted(sc.ids)
    assert tour_len(sc, route.validate(sc)) < tour_len(sc, round_robin(sc).validate(sc))


def brute_force_best_ad(sc, max_len, ad=None):
    """The lowest analytic AD (or ``ad(indices)``) over every cycle of at most ``max_len``
    visits that starts at the first node, visits every node and never repeats one twice in
    a row."""
    best = float("inf")
    for m in range(sc.n, max_len + 1):
        for tail in itertools.product(range(sc.n), repeat=m - 1):
            idx = [0, *tail]
            if len(set(idx)) < sc.n or any(idx[k] == idx[(k + 1) % m] for k in range(m)):
                continue
            cost = analytic_ad(sc, Route.from_indices(sc, idx)) if ad is None else ad(idx)
            best = min(best, cost)
    return best


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "max_len"),
    [("network1", None), ("network3", 8)],  # 4 nodes: the default 2N+2 = 10; 6 nodes: 8
)
def test_best_cycle_is_the_brute_force_optimum(name, max_len):
    """The bar for the learners is the true optimum, checked against an enumeration that
    does not share the search's code (it used to be compared with the baselines it starts
    from, which it cannot lose to). With ``exhaustive_limit=0`` the local search alone must
    find it too; on network3 the search enumerates only up to 7 visits, so length 8 is
    the local search's work either way."""
    sc = load_scenario(bundled_scenario(name))
    want = brute_force_best_ad(sc, max_len or 2 * sc.n + 2)
    assert analytic_ad(sc, best_cycle(sc, max_len=max_len)) == pytest.approx(want, rel=1e-12)
    local_only = best_cycle(sc, max_len=max_len, exhaustive_limit=0)
    assert analytic_ad(sc, local_only) == pytest.approx(want, rel=1e-12)
    if name == "network1":
        assert want == pytest.approx(96.2, abs=0.05)
        assert analytic_ad(sc, tsp(sc)) == pytest.approx(121.2, abs=0.1)


def test_best_cycle_exhaustive_is_optimal_for_short_cycles(network1):
    # brute force over every cycle of length <= 7 starting at A
    best = float("inf")
    for m in range(4, 8):
        for tail in itertools.product(range(4), repeat=m - 1):
            idx = [0, *tail]
            if any(idx[k] == idx[(k + 1) % m] for k in range(m)) or len(set(idx)) < 4:
                continue
            best = min(best, analytic_ad(network1, type(tsp(network1)).from_indices(network1, idx)))
    assert analytic_ad(network1, best_cycle(network1, max_len=7)) == pytest.approx(best)


def test_best_cycle_on_other_legs_is_their_brute_force_optimum(network1):
    """``leg_time_s`` (the legs a multicopter flies from a stop to a stop, in ``run``'s online
    comparison): the search optimises on those legs, not the scenario's d/v + hover, and its
    cache does not mix the two. Here the d/v optimum's busiest leg is made five times longer."""
    import numpy as np

    from mavferry.timing.cycles import analytic_ad_idx

    plain = best_cycle(network1, max_len=7)
    idx = plain.validate(network1)
    legs = np.array(network1.leg_time_s)
    i, j = max(zip(idx, idx[1:] + idx[:1], strict=True), key=lambda e: legs[e])
    legs[i, j] = legs[j, i] = 5 * legs[i, j]
    rates = network1.rate_matrix
    best = brute_force_best_ad(network1, 7, lambda cyc: analytic_ad_idx(legs, rates, cyc))
    found = best_cycle(network1, max_len=7, leg_time_s=legs)
    assert analytic_ad_idx(legs, rates, found.validate(network1)) == pytest.approx(best)
    assert analytic_ad_idx(legs, rates, idx) > best * 1.01  # the d/v optimum is not it
    assert best_cycle(network1, max_len=7) == plain  # the cache keeps the two apart


def test_greedy_and_determinism(network1):
    g = greedy(network1)
    assert set(g.nodes) == set(network1.ids)
    assert greedy(network1) == g
    sc = random_scenario(9, seed=2)
    assert best_cycle(sc, seed=1, time_budget_s=5) == best_cycle(sc, seed=1, time_budget_s=5)
