"""Non-learning planners, each returning a :class:`Route`; the bar for the learners.

- :func:`round_robin`: the nodes in scenario order.
- :func:`tsp`: the shortest tour (exact Held-Karp up to 12 nodes, nearest neighbour
  + 2-opt beyond), flown in the direction with the lower AD.
- :func:`greedy`: always fly to the node with the most pending traffic (to pick up
  and to deliver) per second of flight, on the expected-count model.
- :func:`best_cycle`: search over cycles with repeated visits, minimising the
  analytic AD. Up to 12 nodes: exhaustive over short cycles when that is cheap,
  then iterated local search (insert / remove / replace a visit, reverse a
  segment), then the fast descent of :mod:`mavferry.timing.adsearch` on top.
  Beyond: that fast search alone from the TSP tour (issue 12: 50-200 nodes).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from mavferry.core.route import Route, best_window, find_period
from mavferry.core.scenario import Scenario
from mavferry.dtn.metrics import analytic_ad_idx
from mavferry.timing import adsearch
from mavferry.timing.search import descend, search_cycles

HELD_KARP_MAX_NODES = 12
#: Up to this size :func:`tsp` also tries nearest neighbour from every node + 2-opt (slow beyond).
HEURISTIC_TOUR_MAX_NODES = 60


def _ad(scenario: Scenario) -> Callable[[list[int]], float]:
    legs, rates = scenario.leg_time_s, scenario.rate_matrix
    return lambda idx: analytic_ad_idx(legs, rates, idx)


def round_robin(scenario: Scenario) -> Route:
    """Visit the nodes in scenario order."""
    return Route(scenario.ids)


def _tour_len(legs: np.ndarray, tour: list[int]) -> float:
    return float(sum(legs[tour[k], tour[(k + 1) % len(tour)]] for k in range(len(tour))))


def _held_karp(legs: np.ndarray) -> list[int]:
    """Exact shortest Hamiltonian cycle through all nodes (O(2^n n^2))."""
    n = legs.shape[0]
    full = 1 << (n - 1)  # subsets of nodes 1..n-1; node 0 is the start
    dp = np.full((full, n), np.inf)
    parent = np.full((full, n), -1, dtype=np.int64)
    for j in range(1, n):
        dp[1 << (j - 1), j] = legs[0, j]
    for mask in range(1, full):
        row = dp[mask]
        if not np.isfinite(row).any():
            continue
        for k in range(1, n):
            bit = 1 << (k - 1)
            if mask & bit:
                continue
            cand = row + legs[:, k]
            j = int(np.argmin(cand))
            if cand[j] < dp[mask | bit, k]:
                dp[mask | bit, k] = cand[j]
                parent[mask | bit, k] = j
    last = full - 1
    j = int(np.argmin(dp[last] + legs[:, 0]))
    tour = []
    mask = last
    while j > 0:
        tour.append(j)
        pj = int(parent[mask, j])
        mask ^= 1 << (j - 1)
        j = pj
    tour.append(0)
    return tour[::-1]


def _two_opt(legs: np.ndarray, tour: list[int]) -> list[int]:
    best = list(tour)
    improved = True
    n = len(best)
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                a, b = best[i - 1], best[i]
                c, d = best[j], best[(j + 1) % n]
                delta = legs[a, c] + legs[b, d] - legs[a, b] - legs[c, d]
                if delta < -1e-9:
                    best[i : j + 1] = reversed(best[i : j + 1])
                    improved = True
    return best


def _heuristic_tour(legs: np.ndarray) -> list[int]:
    n = legs.shape[0]
    best: list[int] | None = None
    for start in range(n):
        tour = [start]
        left = set(range(n)) - {start}
        while left:
            nxt = min(left, key=lambda k: legs[tour[-1], k])
            tour.append(nxt)
            left.remove(nxt)
        tour = _two_opt(legs, tour)
        if best is None or _tour_len(legs, tour) < _tour_len(legs, best):
            best = tour
    assert best is not None
    return best


def tsp(scenario: Scenario) -> Route:
    """Shortest tour (exact up to 12 nodes, else the shorter of
    :func:`mavferry.timing.adsearch.short_tour` (nearest neighbour + 2-opt + Or-opt) and,
    up to 60 nodes, nearest neighbour from every node + 2-opt), in the direction with the
    lower analytic AD. Deterministic, so cached per scenario: ``best_cycle`` starts from it
    and the comparison table lists it (at 200 nodes the tour is ~10 s of CPU, once)."""
    return _tsp_cached(scenario)


@functools.lru_cache(maxsize=8)
def _tsp_cached(scenario: Scenario) -> Route:
    legs = np.asarray(scenario.leg_time_s)
    if scenario.n <= HELD_KARP_MAX_NODES:
        tour = _held_karp(legs)
    else:
        tour = [int(x) for x in adsearch.short_tour(legs)]
        if scenario.n <= HEURISTIC_TOUR_MAX_NODES:  # today's tour too: never a longer one
            old = _heuristic_tour(legs)
            if _tour_len(legs, old) < _tour_len(legs, tour) - 1e-9:
                tour = old
    if scenario.n == 2:
        return Route.from_indices(scenario, tour)
    ad = _ad(scenario)
    rev = tour[::-1]
    return Route.from_indices(scenario, tour if ad(tour) <= ad(rev) else rev).canonical()


def greedy(scenario: Scenario, *, start: int = 0, steps: int | None = None) -> Route:
    """Fly to the node with the most pending traffic per second of flight, forever.

    Pending traffic at k on arrival = expected messages k holds then (for any
    destination) + messages aboard for k. Rolled out on expected counts; the
    repeating cycle at the end of the rollout is the route (or, if it never
    settles, the best cycle cut from it, :func:`mavferry.core.route.best_window`).
    """
    n = scenario.n
    legs, rates = scenario.leg_time_s, scenario.rate_matrix
    out_rate = rates.sum(axis=1)
    waiting = np.zeros(n)  # messages held per source node
    aboard = np.zeros(n)  # messages aboard per destination
    held_for = np.zeros((n, n))  # held[i, j]
    pos = start
    seq = [pos]
    for _ in range(steps or 60 * n):
        t = legs[pos].copy()
        t[pos] = 1.0  # masked below
        score = (waiting + out_rate * t + aboard) / t
        score[pos] = -np.inf
        k = int(np.argmax(score))
        held_for += rates * t[k]
        waiting += out_rate * t[k]
        aboard[k] = 0.0
        aboard += held_for[k]
        aboard[k] = 0.0
        held_for[k] = 0.0
        waiting[k] = 0.0
        pos = k
        seq.append(pos)
    cycle = find_period(seq)
    if cycle is None or len(set(cycle)) < n:
        cycle = best_window(seq[len(seq) // 2 :], n, _ad(scenario)) or list(range(n))
    return Route.from_indices(scenario, cycle).canonical()


def local_search(scenario: Scenario, idx: list[int], *, max_len: int) -> tuple[float, list[int]]:
    """Steepest descent on the analytic AD from the cycle ``idx``."""
    return descend(_ad(scenario), idx, scenario.n, max_len)


def best_cycle(
    scenario: Scenario,
    *,
    max_len: int | None = None,
    exhaustive_limit: int = 60_000,
    restarts: int = 8,
    seed: int = 0,
    time_budget_s: float | None = None,
    kicks: int | None = None,
    leg_time_s: np.ndarray | None = None,
) -> Route:
    """The lowest-AD cycle found (``leg_time_s``: on these (N, N) leg times, e.g. a
    multicopter's from a stop to a stop; default the scenario's, d/v + hover).

    Cycles may revisit nodes (never twice in a row) and are at most ``max_len``
    visits long (default 2N + 2). Up to 12 nodes (network1-4): every cycle of
    length ≤ L is enumerated where the count (N-1)^(L-1) stays under
    ``exhaustive_limit``; the local search then starts from that best, the TSP
    tour, round robin and greedy, plus ``restarts`` random perturbations of the
    incumbent (fewer if ``time_budget_s`` runs out: set it only where speed
    matters more than reproducibility; see :func:`search_cycles`); then the fast
    descent of :mod:`mavferry.timing.adsearch` from that result (it can only
    improve it). Beyond 12 nodes: :func:`mavferry.timing.adsearch.search` from the
    TSP tour both ways with ``kicks`` perturbations (default 32 up to 50 nodes,
    8 up to 100, 4 beyond). Deterministic for a given ``seed``; without a time budget
    the result is cached per (scenario, arguments), so a learner's reference search
    and the comparison table that follows it pay for it once.
    """
    if time_budget_s is None:
        key = None if leg_time_s is None else np.asarray(leg_time_s, dtype=float).tobytes()
        return _best_cycle_cached(scenario, max_len, exhaustive_limit, restarts, seed, kicks, key)
    return _best_cycle(scenario, max_len=max_len, exhaustive_limit=exhaustive_limit,
                       restarts=restarts, seed=seed, time_budget_s=time_budget_s, kicks=kicks,
                       leg_time_s=leg_time_s)  # fmt: skip


@functools.lru_cache(maxsize=8)
def _best_cycle_cached(
    scenario: Scenario,
    max_len: int | None,
    exhaustive_limit: int,
    restarts: int,
    seed: int,
    kicks: int | None,
    legs_key: bytes | None,
) -> Route:
    n = scenario.n
    legs = None if legs_key is None else np.frombuffer(legs_key, dtype=float).reshape(n, n)
    return _best_cycle(scenario, max_len=max_len, exhaustive_limit=exhaustive_limit,
                       restarts=restarts, seed=seed, time_budget_s=None, kicks=kicks,
                       leg_time_s=legs)  # fmt: skip


def _best_cycle(
    scenario: Scenario,
    *,
    max_len: int | None,
    exhaustive_limit: int,
    restarts: int,
    seed: int,
    time_budget_s: float | None,
    kicks: int | None,
    leg_time_s: np.ndarray | None = None,
) -> Route:
    legs = np.asarray(scenario.leg_time_s if leg_time_s is None else leg_time_s, dtype=float)
    rates = scenario.rate_matrix
    n = scenario.n
    if legs.shape != (n, n):
        raise ValueError(f"leg_time_s: shape {legs.shape}, expected ({n}, {n})")
    ad = _ad(scenario) if leg_time_s is None else lambda idx: analytic_ad_idx(legs, rates, idx)
    max_len = max_len or 2 * n + 2
    t = tsp(scenario).validate(scenario)
    if n <= HELD_KARP_MAX_NODES:
        starts = [t] + [r.validate(scenario) for r in (round_robin(scenario), greedy(scenario))]
        _, best = search_cycles(
            ad, n, starts, max_len=max_len, exhaustive_limit=exhaustive_limit,
            restarts=restarts, seed=seed, time_budget_s=time_budget_s,
        )  # fmt: skip
        _, polished = adsearch.descend(legs, rates, best, max_len=max_len)
        if adsearch.cycle_ad(legs, rates, polished) < ad(best) - 1e-9:
            best = [int(x) for x in polished]
    else:
        if kicks is None:
            kicks = 32 if n <= 50 else 8 if n <= 100 else 4
        _, found, _ = adsearch.search(
            legs, rates, [t, t[::-1]], max_len=max_len, kicks=kicks, seed=seed
        )
        best = [int(x) for x in found]
    return Route.from_indices(scenario, best).canonical()


#: Baselines by name, as printed by ``mavferry baselines``.
BASELINES: dict[str, Callable[[Scenario], Route]] = {
    "round-robin": round_robin,
    "tsp": tsp,
    "greedy": greedy,
    "best-cycle": best_cycle,
}
