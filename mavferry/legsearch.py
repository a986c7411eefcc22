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

import math
from collections.abc import Sequence

from mavferry.agents.baselines import search_cycles
from mavferry.kinematics import Kinematics, VehicleProfile
from mavferry.legs import cycle_times
from mavferry.route import Route
from mavferry.scenario import Scenario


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
    ad = cycle_times(scenario, kinematics, profile).ad
    cands = [r.validate(scenario) for r in starts] or [list(range(n))]
    cands += [c[::-1] for c in cands]
    best_val, best = search_cycles(
        ad, n, cands, max_len=max_len or 2 * n + 2, exhaustive_limit=exhaustive_limit,
        restarts=restarts, seed=seed,
    )  # fmt: skip
    assert math.isfinite(best_val)
    return Route.from_indices(scenario, best).canonical()


__all__ = ["best_cycle_under"]
