"""The best cycle under a timing model: the baselines' search on :class:`CycleTimes` AD.

:func:`mavferry.agents.baselines.best_cycle` minimises the constant-model AD.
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
from collections.abc import Sequence

import numpy as np

from mavferry.agents.baselines import _neighbours, _valid
from mavferry.kinematics import Kinematics, VehicleProfile
from mavferry.legs import cycle_times
from mavferry.route import Route
from mavferry.scenario import Scenario


def _descend(ad: object, idx: list[int], n: int, max_len: int) -> tuple[float, list[int]]:
    assert callable(ad)
    cur, cur_val = list(idx), float(ad(idx))
    while True:
        cands = _neighbours(cur, n, max_len)
        if not cands:
            return cur_val, cur
        vals = [float(ad(c)) for c in cands]
        k = int(np.argmin(vals))
        if vals[k] >= cur_val - 1e-9:
            return cur_val, cur
        cur, cur_val = cands[k], vals[k]


def best_cycle_under(
    scenario: Scenario,
    kinematics: Kinematics = "multicopter",
    *,
    starts: Sequence[Route] = (),
    profile: VehicleProfile | None = None,
    max_len: int | None = None,
    exhaustive_limit: int = 20_000,
    restarts: int = 8,
    seed: int = 0,
) -> Route:
    """The lowest-AD cycle found under ``kinematics`` (module docstring); deterministic."""
    n = scenario.n
    max_len = max_len or 2 * n + 2
    ad = cycle_times(scenario, kinematics, profile).ad
    cands = [r.validate(scenario) for r in starts] or [list(range(n))]
    cands += [c[::-1] for c in cands]
    best_val, best = min((ad(c), list(c)) for c in cands if len(c) <= max_len)
    length = n
    while length + 1 <= max_len and (n - 1) ** length <= exhaustive_limit:
        length += 1
    for m in range(n, length + 1):
        if (n - 1) ** (m - 1) > exhaustive_limit:
            break
        for steps in itertools.product(range(1, n), repeat=m - 1):
            idx = [0]
            for s in steps:
                idx.append((idx[-1] + s) % n)
            if idx[-1] == 0 or len(set(idx)) < n:
                continue
            val = ad(idx)
            if val < best_val - 1e-12:
                best_val, best = val, idx
    for c in [*cands, best]:
        val, idx = _descend(ad, list(c), n, max_len)
        if val < best_val - 1e-9:
            best_val, best = val, idx
    rng = np.random.default_rng(seed)
    for _ in range(restarts):
        cand = list(best)
        for _ in range(max(2, len(cand) // 3)):
            op, p = int(rng.integers(3)), int(rng.integers(len(cand)))
            if op == 0 and len(cand) < max_len:
                cand.insert(p, int(rng.integers(n)))
            elif op == 1 and len(cand) > n:
                cand.pop(p)
            else:
                q = int(rng.integers(len(cand)))
                cand[p], cand[q] = cand[q], cand[p]
        if not _valid(cand, n):
            continue
        val, idx = _descend(ad, cand, n, max_len)
        if val < best_val - 1e-9:
            best_val, best = val, idx
    assert math.isfinite(best_val)
    return Route.from_indices(scenario, best).canonical()


__all__ = ["best_cycle_under"]
