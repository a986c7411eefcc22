"""The analytic steady-state AD of a cycle from its leg durations (the referee's closed form).

It lives here, below :mod:`mavferry.dtn`, because the cycle times of every timing
model (:mod:`mavferry.timing.legs`) and the searches on them need it;
:mod:`mavferry.dtn.metrics` re-exports it as part of the referee.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def analytic_ad_idx(leg_time_s: np.ndarray, rates: np.ndarray, idx: Sequence[int]) -> float:
    """Analytic AD for a cycle given as node indices (no validation; the hot path of searches),
    with leg k's duration ``leg_time_s[idx[k], idx[k+1]]`` (see :func:`analytic_ad_cycle`)."""
    arr = np.asarray(idx, dtype=np.intp)
    return analytic_ad_cycle(leg_time_s[arr, np.roll(arr, -1)], rates, idx)


def analytic_ad_cycle(leg_durations_s: np.ndarray, rates: np.ndarray, idx: Sequence[int]) -> float:
    """Analytic AD of the cycle ``idx`` whose leg k (visit k → visit k+1) lasts
    ``leg_durations_s[k]``: durations that may depend on the nodes around each leg
    (the multicopter model, :mod:`mavferry.timing.legs`).

    With visit k of node i completing at T_k and g_k the time since the previous
    visit of i, messages i→j picked up at visit k were generated uniformly over
    that gap: they waited g_k/2 on average and then ride r_kj, the time to the next
    visit of j. Weighting each gap by its share of the lap L::

        D_ij = Σ_{k: v_k = i} (g_k / L) (g_k / 2 + r_kj),   AD = Σ λ_ij D_ij / Σ λ_ij

    Returns inf when some node with outgoing or incoming traffic is never visited.
    """
    m = len(idx)
    n = rates.shape[0]
    arr = np.asarray(idx, dtype=np.intp)
    legs = np.asarray(leg_durations_s, dtype=float)
    lap = float(legs.sum())
    times = np.concatenate(([0.0], np.cumsum(legs)[:-1]))  # completion time of visit k
    present = np.zeros(n, dtype=bool)
    present[arr] = True
    if not present.all():
        used = (rates.sum(axis=0) + rates.sum(axis=1)) > 0
        if (used & ~present).any():
            return math.inf
    # Walk two laps backwards to get, for each visit k, the next completion of each node.
    nxt = np.full(n, np.inf)
    for p in range(2 * m - 1, m - 1, -1):  # second lap seeds the "next" times
        nxt[arr[p - m]] = times[p - m] + lap
    ride = np.empty((m, n))
    for k in range(m - 1, -1, -1):
        ride[k] = nxt - times[k]
        nxt[arr[k]] = times[k]
    # gap of visit k = time since the previous visit of the same node (cyclic)
    gap = np.empty(m)
    last: dict[int, float] = {}
    for p in range(2 * m):
        node = int(arr[p % m])
        t = times[p % m] + (lap if p >= m else 0.0)
        if p >= m:
            gap[p - m] = t - last[node]
        last[node] = t
    lam = rates[arr]  # (m, n): rates out of the node visited at k
    contrib = lam * (gap[:, None] / lap) * (gap[:, None] / 2.0 + ride)
    total = rates.sum()
    return float(contrib.sum() / total)


__all__ = ["analytic_ad_cycle", "analytic_ad_idx"]
