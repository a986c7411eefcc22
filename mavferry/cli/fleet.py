"""``--uavs K`` on ``baselines`` and ``evaluate``: fleet plans scored by the fleet referee.

The commands in :mod:`mavferry.cli.plan` call these when K > 1 or ``--uavs`` is given;
without it a scenario's ``[fleet] uavs`` sets K (default 1: the single-ferry output).
"""

from __future__ import annotations

from typing import Any

from mavferry.cli.common import emit_json, out_console, table
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.fleet import FleetPlan, fleet_lower_bound_s
from mavferry.dtn.metrics import analytic_ad
from mavferry.planners.baselines import best_cycle
from mavferry.planners.fleet import (
    FLEET_STRATEGIES,
    check_fleet_size,
    compare_fleet,
    even_offsets,
    fleet_row,
)


def fleet_size(scenario: Scenario, uavs: int | None, kinematics: str) -> int | None:
    """K for a fleet command, or None for the single-ferry path (K = 1 and no ``--uavs``)."""
    k = scenario.uavs if uavs is None else uavs
    if uavs is None and k == 1:
        return None
    check_fleet_size(scenario, k)
    if kinematics != "constant":
        raise MavferryError(
            f"--uavs {k}: fleet plans are scored on the constant model only "
            "(--kinematics multicopter is not supported for fleets yet)"
        )
    return k


def fleet_baselines(scenario: Scenario, k: int, *, seed: int, laps: int, as_json: bool) -> None:
    """Every fleet strategy for K ferries, side by side."""
    rows = compare_fleet(scenario, k, strategies=tuple(FLEET_STRATEGIES), seed=seed, laps=laps)
    print_fleet(scenario, k, rows, as_json=as_json)


def fleet_evaluate(
    scenario: Scenario, k: int, route_text: str, *, seed: int, laps: int, as_json: bool
) -> None:
    """One route shared by K ferries at even offsets, or K routes separated by ';'
    (offsets 0, hand-overs at shared nodes)."""
    routes = [Route.parse(p) for p in route_text.split(";")]
    for r in routes:
        r.indices(scenario)
    if len(routes) == 1:
        routes[0].validate(scenario)
        plan = FleetPlan((routes[0],) * k, even_offsets(routes[0], scenario, k), "shared")
    elif len(routes) == k:
        plan = FleetPlan(tuple(routes), (0.0,) * k, "given")
        plan.indices(scenario)
    else:
        raise MavferryError(f"--route gives {len(routes)} routes for --uavs {k} (one, or {k})")
    single = analytic_ad(scenario, best_cycle(scenario, seed=seed))
    row = fleet_row(scenario, plan, single_best_s=single, seed=seed, laps=laps)
    print_fleet(scenario, k, [row], as_json=as_json)


def print_fleet(scenario: Scenario, k: int, rows: list[dict[str, Any]], *, as_json: bool) -> None:
    """A table, or one JSON object with ``plans`` (each: ``strategy``, ``routes``,
    ``offsets_s``, ``ad_s``, ...)."""
    lb = fleet_lower_bound_s(scenario, k)
    if as_json:
        emit_json({"scenario": scenario.name, "uavs": k, "lower_bound_s": lb, "plans": rows})
        return
    out_console(as_json).print(
        table(
            f"{scenario.name}: {k} ferries, average delay (K-ferry lower bound {lb:.2f} s)",
            ["strategy", "routes", "offsets s", "AD s", "sim AD s (±95%)", "AD/LB_K", "AD/best_1"],
            [
                [
                    r["strategy"],
                    " | ".join(",".join(x) for x in r["routes"]),
                    ",".join(f"{x:.1f}" for x in r["offsets_s"]),
                    f"{r['ad_s']:.2f}",
                    f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}",
                    f"{r['vs_lower_bound']:.2f}",
                    f"{r['vs_single_best']:.3f}",
                ]
                for r in rows
            ],
        )
    )
