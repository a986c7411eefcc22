"""The scalable best-cycle search (issue 12): exact fast AD deltas, tours, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from mavferry.core.scenario import random_scenario
from mavferry.planners.baselines import best_cycle, tsp
from mavferry.timing import adsearch
from mavferry.timing.cycles import analytic_ad_idx


def _random_cycle(rng: np.random.Generator, n: int) -> list[int]:
    while True:
        c = [int(x) for x in rng.permutation(list(range(n)) + list(rng.integers(0, n, n // 2)))]
        if all(c[k] != c[(k + 1) % len(c)] for k in range(len(c))):
            return c


@pytest.mark.parametrize("n", [3, 5, 8])
def test_tables_and_every_insertion_match_the_referee(n: int) -> None:
    sc = random_scenario(n, seed=n)
    legs, rates = np.asarray(sc.leg_time_s), sc.rate_matrix
    rng = np.random.default_rng(n)
    for _ in range(4):
        cyc = _random_cycle(rng, n)
        tab = adsearch.tables(legs, rates, cyc)
        ref = analytic_ad_idx(legs, rates, cyc)
        assert tab.J / (rates.sum() * tab.lap) == pytest.approx(ref, rel=1e-12)
        ins = adsearch.insertion_ads(legs, rates, tab)
        m = len(cyc)
        for c in range(m):
            for u in range(n):
                if u in (cyc[c], cyc[(c + 1) % m]):
                    assert ins[c, u] == np.inf
                else:
                    new = [*cyc[: c + 1], u, *cyc[c + 1 :]]
                    assert ins[c, u] == pytest.approx(analytic_ad_idx(legs, rates, new), rel=1e-9)


def test_cycle_ad_is_inf_for_broken_cycles() -> None:
    sc = random_scenario(4, seed=0)
    legs, rates = np.asarray(sc.leg_time_s), sc.rate_matrix
    assert adsearch.cycle_ad(legs, rates, [0, 1, 2]) == np.inf  # misses node 3
    assert adsearch.cycle_ad(legs, rates, [0, 1, 1, 2, 3]) == np.inf  # repeat
    assert np.isfinite(adsearch.cycle_ad(legs, rates, [0, 1, 2, 3]))


def test_short_tour_is_a_permutation_no_longer_than_nearest_neighbour() -> None:
    sc = random_scenario(30, seed=1)
    legs = np.asarray(sc.leg_time_s)
    tour = adsearch.short_tour(legs)
    assert sorted(tour.tolist()) == list(range(30))
    seq, left = [0], set(range(1, 30))
    while left:
        k = min(left, key=lambda j: legs[seq[-1], j])
        seq.append(k)
        left.remove(k)
    assert adsearch.tour_length(legs, tour) < adsearch.tour_length(legs, seq)


def test_search_is_deterministic_covers_every_node_and_beats_the_tour() -> None:
    sc = random_scenario(16, seed=3)
    legs, rates = np.asarray(sc.leg_time_s), sc.rate_matrix
    t = adsearch.short_tour(legs)
    runs = [adsearch.search(legs, rates, [t], max_len=34, kicks=4, seed=7) for _ in range(2)]
    (v1, c1, st), (v2, c2, _) = runs
    assert v1 == v2 and c1.tolist() == c2.tolist()
    assert set(c1.tolist()) == set(range(16)) and adsearch.valid_cycle(c1) and len(c1) <= 34
    assert v1 == pytest.approx(analytic_ad_idx(legs, rates, c1.tolist()), rel=1e-12)
    assert v1 <= adsearch.cycle_ad(legs, rates, t)
    assert st.descents == 5 and sum(st.moves.values()) > 0


def test_best_cycle_beyond_twelve_nodes_is_at_least_the_tsp_tour() -> None:
    sc = random_scenario(14, seed=2)
    from mavferry.dtn.metrics import analytic_ad

    route = best_cycle(sc, kicks=2)
    assert set(route.nodes) == set(sc.ids)
    assert analytic_ad(sc, route) <= analytic_ad(sc, tsp(sc)) + 1e-9
