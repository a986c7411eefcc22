"""The best cycle under a timing model: the baselines' search on :class:`CycleTimes` AD.

:func:`mavferry.planners.baselines.best_cycle` minimises the constant-model AD.
Under the multicopter model a leg's time depends on the turns at both of its
ends, so the optimum may move (a reversal costs more than a smooth corner).
:func:`best_cycle_under` runs the same kind of search on the model's AD:
every cycle of length ≤ L where (N-1)^(L-1) stays under ``exhaustive_limit``,
then steepest descent (the baselines' insert / remove / replace / reverse
neighbourhood) from each start and from ``restarts`` seeded kicks of the best.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.timing.flight import FlightModel


def _valid(idx: list[int], n: int) -> bool:
    m = len(idx)
    return m >= 2 and all(idx[k] != idx[(k + 1) % m] for k in range(m)) and len(set(idx)) == n


def _exhaustive(ad: Callable[[list[int]], float], n: int, max_len: int) -> tuple[float, list[int]]:
    """Best cycle among all of length ≤ max_len (rotations fixed: start at node 0)."""
    best: tuple[float, list[int]] = (math.inf, list(range(n)))
    for m in range(n, max_len + 1):
        # each next visit is one of the n-1 nodes other than the previous one
        for steps in itertools.product(range(1, n), repeat=m - 1):
            idx = [0]
            for s in steps:
                idx.append((idx[-1] + s) % n)
            if idx[-1] == 0 or len(set(idx)) < n:
                continue
            val = ad(idx)
            if val < best[0] - 1e-12:
                best = (val, idx)
    return best


def _neighbours(idx: list[int], n: int, max_len: int) -> list[list[int]]:
    m = len(idx)
    out: list[list[int]] = []
    for p in range(m):  # remove / replace the visit at p
        if m > n:
            out.append(idx[:p] + idx[p + 1 :])
        for u in range(n):
            if u != idx[p]:
                out.append([*idx[:p], u, *idx[p + 1 :]])
    if m < max_len:  # insert u before position p
        for p in range(m):
            for u in range(n):
                out.append([*idx[:p], u, *idx[p:]])
    for i in range(m - 1):  # reverse a segment
        for j in range(i + 2, m + 1):
            out.append(idx[:i] + idx[i:j][::-1] + idx[j:])
    return [c for c in out if _valid(c, n)]


def descend(
    ad: Callable[[list[int]], float], idx: list[int], n: int, max_len: int
) -> tuple[float, list[int]]:
    """Steepest descent on ``ad`` from the cycle ``idx`` (insert / remove / replace a
    visit, reverse a segment; at most ``max_len`` visits)."""
    cur, cur_val = list(idx), ad(idx)
    while True:
        cands = _neighbours(cur, n, max_len)
        if not cands:
            return cur_val, cur
        vals = [ad(c) for c in cands]
        k = int(np.argmin(vals))
        if not vals[k] < cur_val - 1e-9:  # also ends on NaN costs (never an improvement)
            return cur_val, cur
        cur, cur_val = cands[k], vals[k]


def search_cycles(
    ad: Callable[[list[int]], float],
    n: int,
    starts: list[list[int]],
    *,
    max_len: int,
    exhaustive_limit: int,
    restarts: int,
    seed: int,
    time_budget_s: float | None = None,
) -> tuple[float, list[int]]:
    """The search behind :func:`best_cycle`, for any cycle cost ``ad`` (lower is better).

    Every cycle of length ≤ L is enumerated where (N-1)^L stays under
    ``exhaustive_limit``; steepest descent then runs from that best and from each
    start, and from ``restarts`` seeded random kicks (inserts, removals, swaps) of
    the incumbent, fewer if ``time_budget_s`` runs out. Deterministic for a seed
    when there is no time budget.
    """
    t_end = math.inf if time_budget_s is None else time.monotonic() + time_budget_s
    starts = [s for s in starts if len(s) <= max_len] or [list(range(n))]
    best_val, best = min((ad(s), s) for s in starts)
    ex_len = n
    while ex_len + 1 <= max_len and (n - 1) ** ex_len <= exhaustive_limit:
        ex_len += 1
    if ex_len > n or (n - 1) ** (n - 1) <= exhaustive_limit:
        val, idx = _exhaustive(ad, n, ex_len)
        if val < best_val:
            best_val, best = val, idx
    for start in starts:
        val, idx = descend(ad, start, n, max_len)
        if val < best_val:
            best_val, best = val, idx
    best_val, best = descend(ad, best, n, max_len)
    rng = np.random.default_rng(seed)
    for _ in range(restarts):
        if time.monotonic() > t_end:
            break
        cand = list(best)
        for _ in range(max(2, len(cand) // 3)):  # kick: random inserts/removals/swaps
            op = int(rng.integers(3))
            p = int(rng.integers(len(cand)))
            if op == 0 and len(cand) < max_len:
                cand.insert(p, int(rng.integers(n)))
            elif op == 1 and len(cand) > n:
                cand.pop(p)
            else:
                q = int(rng.integers(len(cand)))
                cand[p], cand[q] = cand[q], cand[p]
        if not _valid(cand, n):
            continue
        val, idx = descend(ad, cand, n, max_len)
        if val < best_val - 1e-9:
            best_val, best = val, idx
    return best_val, best


def best_cycle_under(
    scenario: Scenario,
    flight: FlightModel,
    *,
    starts: Sequence[Route] = (),
    max_len: int | None = None,
    exhaustive_limit: int = 20_000,
    restarts: int = 8,
    seed: int = 0,
) -> Route:
    """The lowest-AD cycle found under ``flight`` (module docstring); deterministic."""
    n = scenario.n
    ad = flight.cycles(scenario).ad
    cands = [r.validate(scenario) for r in starts] or [list(range(n))]
    cands += [c[::-1] for c in cands]
    best_val, best = search_cycles(
        ad, n, cands, max_len=max_len or 2 * n + 2, exhaustive_limit=exhaustive_limit,
        restarts=restarts, seed=seed,
    )  # fmt: skip
    assert math.isfinite(best_val)
    return Route.from_indices(scenario, best).canonical()


__all__ = ["best_cycle_under", "descend", "search_cycles"]
