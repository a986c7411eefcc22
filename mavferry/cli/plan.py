"""Planning commands: ``mavferry evaluate`` and ``mavferry baselines``."""

from __future__ import annotations

from typing import Annotated, Any

import typer

from mavferry.cli.common import app, emit_json, err_console, out_console, table
from mavferry.cli.fleet import fleet_baselines, fleet_evaluate, fleet_size
from mavferry.cli.options import (  # noqa: F401  (KinematicsChoice/Opt, with_vehicle: re-exported)
    DEFAULT_KINEMATICS,
    JsonOpt,
    KinematicsChoice,
    KinematicsOpt,
    ScenarioArg,
    SimLapsOpt,
    VehicleOpt,
    kinematics_of,
    scenario_of,
    with_vehicle,
)
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics, VehicleProfile
from mavferry.planners.compare import route_row
from mavferry.timing.legs import lower_bound_under

SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the event simulation.", min=0)]
UavsOpt = Annotated[
    int | None,
    typer.Option("--uavs", help="Ferries in the fleet (default: the scenario's [fleet] uavs, 1)."),
]


def print_routes(
    scenario: Scenario,
    rows: list[dict[str, Any]],
    *,
    as_json: bool,
    kinematics: Kinematics = "constant",
    profile: VehicleProfile | None = None,
) -> None:
    """Print route rows as a table (stdout) or one JSON object."""
    lb = lower_bound_under(scenario, kinematics, profile)
    if as_json:
        emit_json(
            {
                "scenario": scenario.name,
                "kinematics": kinematics,
                "lower_bound_s": lb,
                "routes": rows,
            }
        )
        return
    con = out_console(as_json)
    model = "" if kinematics == "constant" else f", {kinematics} kinematics"
    con.print(
        table(
            f"{scenario.name}: average delay (lower bound {lb:.2f} s{model})",
            ["planner", "route", "AD s", "sim AD s (±95%)", "delivered", "AD/LB", "lap s"],
            [
                [
                    r["name"],
                    ",".join(r["route"]),
                    r["ad_s"],
                    f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}",
                    f"{100 * r['delivery_ratio']:.1f}%",
                    r["vs_lower_bound"],
                    r["lap_s"],
                ]
                for r in rows
            ],
        )
    )


@app.command()
def evaluate(
    scenario: ScenarioArg,
    route: Annotated[
        str, typer.Option("--route", help="Comma-separated node ids, e.g. A,B,C,D,C,B.")
    ],
    seed: SeedOpt = 0,
    sim_laps: SimLapsOpt = 400,
    kinematics: KinematicsOpt = DEFAULT_KINEMATICS,
    vehicle: VehicleOpt = None,
    uavs: UavsOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Analytic and simulated average delay of one route (with --uavs K: K ferries on it at
    even offsets, or K routes separated by ';')."""
    sc = scenario_of(scenario, vehicle)
    if uavs is None and ";" in route:
        uavs = route.count(";") + 1
    if (k := fleet_size(sc, uavs, kinematics_of(kinematics))) is not None:
        return fleet_evaluate(sc, k, route, seed=seed, laps=sim_laps, as_json=as_json)
    r = Route.parse(route)
    r.validate(sc)
    kin = kinematics_of(kinematics)
    row = route_row(sc, "route", r, seed=seed, laps=sim_laps, kinematics=kin)
    print_routes(sc, [row], as_json=as_json, kinematics=kin)


@app.command()
def baselines(
    scenario: ScenarioArg,
    seed: SeedOpt = 0,
    sim_laps: SimLapsOpt = 400,
    kinematics: KinematicsOpt = DEFAULT_KINEMATICS,
    vehicle: VehicleOpt = None,
    uavs: UavsOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Every non-learning planner's route with its analytic and simulated AD
    (with --uavs K: every fleet strategy for K ferries, mavferry.planners.fleet).

    The planners search on the constant model; under ``--kinematics multicopter``
    their routes are evaluated on it, and a ``best-cycle-mc`` row adds the
    local-search optimum of the multicopter AD (mavferry.timing.search).
    """
    from mavferry.planners.baselines import BASELINES

    sc = scenario_of(scenario, vehicle)
    if (fleet_k := fleet_size(sc, uavs, kinematics_of(kinematics))) is not None:
        return fleet_baselines(sc, fleet_k, seed=seed, laps=sim_laps, as_json=as_json)
    kin = kinematics_of(kinematics)
    routes = {}
    for k, (name, plan) in enumerate(BASELINES.items(), start=1):
        with err_console.status(f"baselines: {name} ({k}/{len(BASELINES)}) on {sc.n} nodes"):
            routes[name] = plan(sc)
    if kin == "multicopter":
        from mavferry.timing.search import best_cycle_under

        routes["best-cycle-mc"] = best_cycle_under(sc, kin, starts=list(routes.values()))
    rows = [
        route_row(sc, name, r, seed=seed, laps=sim_laps, kinematics=kin)
        for name, r in routes.items()
    ]
    print_routes(sc, rows, as_json=as_json, kinematics=kin)
