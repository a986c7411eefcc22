"""The K-ferry learner next to the fleet planners: ``train --uavs K`` and ``bench fleet``.

A fleet learner (one of :data:`mavferry.learners.registry.FLEET_LEARNERS`, today the
decentralised td0 of :mod:`mavferry.learners.fleet_td0`) is warm-started from the best
shared plan among the planner rows of :func:`mavferry.planners.fleet.compare_fleet` (its
planning time counted in the learner's ``train_s``) and its plan scored as those rows are
(:func:`learned_row`), so that the comparison is one table.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.fleet import FleetError, FleetPlan, fleet_lower_bound_s
from mavferry.learners import registry
from mavferry.learners.common import Progress
from mavferry.learners.fleet_td0 import SHARED_STRATEGIES, FleetTrainResult
from mavferry.planners.fleet import check_fleet_size, compare_fleet, fleet_row


def learned_row(
    res: FleetTrainResult, *, best_planner: dict[str, Any], single_best_s: float, seed: int,
    laps: int,
) -> dict[str, Any]:  # fmt: skip
    """The learned plan as a row with the keys of ``baselines --uavs K --json``'s plans
    (:func:`mavferry.planners.fleet.fleet_row`: ``strategy``, ``routes``, ``offsets_s``,
    ``ad_s``, the simulated AD, ``lower_bound_s``, ``vs_lower_bound``, ``vs_single_best``,
    ``plan_s``) plus ``vs_best_planner``, ``extraction``, ``warning``, ``train_s`` and the
    warm start (``reference``, ``reference_ad_s``, ``vs_reference``). A plan that misses
    nodes is not simulated (AD inf, ``sim_ad_s`` None)."""
    ex = res.extraction
    lb = fleet_lower_bound_s(res.scenario, res.uavs)
    if ex.how == "misses-nodes":
        row: dict[str, Any] = {
            **res.plan.to_json(), "uavs": res.uavs, "ad_s": math.inf, "sim_ad_s": None,
            "sim_ci95_s": None, "lower_bound_s": lb, "vs_lower_bound": math.inf,
            "vs_single_best": math.inf, "plan_s": res.train_s,
        }  # fmt: skip
    else:
        row = fleet_row(
            res.scenario, res.plan, single_best_s=single_best_s, seed=seed, laps=laps,
            plan_s=res.train_s,
        )  # fmt: skip
    return {
        **row,
        "vs_best_planner": row["ad_s"] / best_planner["ad_s"],
        "best_planner": best_planner["strategy"],
        "extraction": ex.how,
        "settled": list(ex.settled),
        "missing": list(ex.missing),
        "warning": res.warning(),
        "reference": res.reference.to_json(),
        "reference_ad_s": res.reference_ad_s,
        "vs_reference": row["ad_s"] / res.reference_ad_s,
        "weights": list(res.weights),
        "train_s": res.train_s,
    }


def reference_from_rows(rows: Sequence[dict[str, Any]]) -> tuple[FleetPlan, float]:
    """The warm start out of scored planner rows (:func:`mavferry.planners.fleet.compare_fleet`):
    the shared strategy with the lowest AD, and its planning time."""
    shared = [r for r in rows if r["strategy"] in SHARED_STRATEGIES]
    if not shared:
        raise FleetError("no shared strategy among the planner rows to warm-start from")
    row = min(shared, key=lambda r: r["ad_s"])
    plan = FleetPlan(
        tuple(Route(tuple(x)) for x in row["routes"]),
        tuple(float(x) for x in row["offsets_s"]),
        str(row["strategy"]),
    )
    return plan, float(row["plan_s"])


@dataclass(frozen=True)
class FleetComparison:
    """The learned fleet plan next to every planner strategy for the same K."""

    scenario: Scenario
    uavs: int
    seed: int
    result: FleetTrainResult
    learned: dict[str, Any]
    """:func:`learned_row`."""
    planners: list[dict[str, Any]]
    """:func:`mavferry.planners.fleet.compare_fleet`'s rows."""

    @property
    def lower_bound_s(self) -> float:
        """The K-ferry lower bound."""
        return float(self.learned["lower_bound_s"])

    def to_json(self) -> dict[str, Any]:
        """``train --uavs K --json``: the learned plan's keys at the top (``strategy``,
        ``routes``, ``offsets_s``, ``ad_s``, ...) and ``plans`` (learned first, then every
        planner strategy) as ``baselines --uavs K --json`` gives them."""
        res = self.result
        return {
            "scenario": self.scenario.name,
            "algo": res.algo,
            "seed": self.seed,
            "uavs": self.uavs,
            **self.learned,
            "episodes": res.config["episodes"],
            "steps": res.steps,
            "curve": res.curve.as_dict(),
            "plans": [self.learned, *self.planners],
        }


def compare_learned(
    scenario: Scenario,
    k: int,
    cfg: Any,
    *,
    algo: str = "td0",
    laps: int = 200,
    progress: Progress | None = None,
) -> FleetComparison:
    """Every planner strategy for K ferries (:func:`~mavferry.planners.fleet.compare_fleet`),
    then the fleet learner ``algo`` (``cfg``: its config) warm-started from the best shared
    one (its planning time counted in ``train_s``), scored side by side."""
    check_fleet_size(scenario, k)
    rows = compare_fleet(scenario, k, seed=cfg.seed, laps=laps)
    res, row = learn_beside(scenario, k, rows, cfg, algo=algo, laps=laps, progress=progress)
    return FleetComparison(scenario, k, cfg.seed, res, row, rows)


def learn_beside(
    scenario: Scenario,
    k: int,
    rows: Sequence[dict[str, Any]],
    cfg: Any,
    *,
    algo: str = "td0",
    laps: int = 200,
    progress: Progress | None = None,
) -> tuple[FleetTrainResult, dict[str, Any]]:
    """The fleet learner ``algo`` (``cfg``: its config, e.g.
    :class:`~mavferry.learners.fleet_td0.FleetTD0Config`) next to the planner rows of
    :func:`~mavferry.planners.fleet.compare_fleet` for K ferries (``mavferry bench fleet``,
    ``train --uavs K``): warm-started from the best shared row (its planning time counted),
    scored as :func:`learned_row`."""
    ref, ref_s = reference_from_rows(rows)
    train = registry.get_fleet(algo).train
    res = train(cfg, scenario, uavs=k, reference=ref, reference_s=ref_s, progress=progress)
    best = min(rows, key=lambda r: r["ad_s"])
    single = rows[0]["ad_s"] / rows[0]["vs_single_best"]
    return res, learned_row(res, best_planner=best, single_best_s=single, seed=cfg.seed, laps=laps)


__all__ = [
    "FleetComparison",
    "compare_learned",
    "learn_beside",
    "learned_row",
    "reference_from_rows",
]
