"""Planning commands: ``mavferry evaluate`` and ``mavferry baselines``."""

from __future__ import annotations

from typing import Annotated, Any

import typer

from mavferry.cli.common import app, emitted, err_console, out_console, say, status, table
from mavferry.cli.fleet import fleet_size, print_fleet
from mavferry.cli.options import (
    DEFAULT_KINEMATICS,
    JsonOpt,
    KinematicsOpt,
    ScenarioArg,
    SimLapsOpt,
    UavsOpt,
    VehicleOpt,
    WindOpt,
    flight_of,
    kinematics_of,
    scenario_of,
)
from mavferry.core.route import Route
from mavferry.pipeline.routes import RouteTable, baseline_routes, evaluate_route
from mavferry.timing.wind import wind_note

SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the event simulation.", min=0)]


def print_routes(res: RouteTable, *, as_json: bool) -> None:
    """Print route rows as a table (stdout) or one JSON object; a note when a row was
    simulated over fewer than ``sim_laps`` laps (the message budget)."""
    scenario, rows, flight = res.scenario, list(res.rows), res.flight
    say(err_console, res.note, wind_note(flight.wind, flight.kinematics))
    if emitted(res, as_json):
        return
    lb, kinematics = res.lower_bound_s, flight.kinematics
    con = out_console(as_json)
    model = "" if kinematics == "constant" else f", {kinematics} kinematics"
    model += "" if flight.wind.calm else f", wind {flight.wind.words}"
    pack = any(r["energy"]["usable_wh"] is not None for r in rows)
    battery = ["laps/pack", "endurance min", "AD+swaps s"] if pack else []
    con.print(
        table(
            f"{scenario.name}: average delay (direct-flight lower bound LB {lb:.2f} s{model})",
            [
                *["planner", "route", "AD s", "sim AD s (±95%)", "delivered", "AD/LB", "lap s"],
                *["lap Wh", *battery],
            ],
            [
                [
                    r["name"],
                    ",".join(r["route"]),
                    r["ad_s"],
                    f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}",
                    f"{100 * r['delivery_ratio']:.1f}%",
                    r["vs_lower_bound"],
                    r["lap_s"],
                    *_energy_cells(r["energy"], pack),
                ]
                for r in rows
            ],
        )
    )
    if pack:
        e = rows[0]["energy"]
        con.print(
            f"energy: multicopter timing of the [vehicle] power model; pack "
            f"{e['capacity_wh']:.1f} Wh, {e['usable_wh']:.1f} Wh usable; AD+swaps = long-run "
            f"AD flown in sorties, swap_s (or the charge at charge_w) on the ground",
            markup=False,
            highlight=False,
        )
        flyable = [r for r in rows if r["energy"]["ad_with_swaps_s"] is not None]
        if len(rows) > 1 and flyable:
            best = min(flyable, key=lambda r: r["energy"]["ad_with_swaps_s"])
            plain = min(rows, key=lambda r: r["ad_s"])
            con.print(
                f"least AD with the swaps: {best['name']} {','.join(best['route'])} "
                f"({best['energy']['ad_with_swaps_s']:.2f} s, split {best['energy']['sortie_split']})"
                f"; without landing the least is {plain['name']} ({plain['ad_s']:.2f} s)",
                markup=False,
                highlight=False,
            )


def _energy_cells(energy: dict[str, Any], pack: bool) -> list[Any]:
    cells: list[Any] = [energy["lap_wh"]]
    if pack:
        endurance = energy["endurance_s"]
        cells += [
            energy["laps_per_battery"],
            None if endurance is None else endurance / 60.0,
            energy["ad_with_swaps_s"],
        ]
    return cells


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
    wind: WindOpt = None,
) -> None:
    """Analytic and simulated average delay of one route (with --uavs K: K ferries on it at
    even offsets, or K routes separated by ';')."""
    sc = scenario_of(scenario, vehicle, wind)
    if uavs is None and ";" in route:
        uavs = route.count(";") + 1
    if (k := fleet_size(sc, uavs)) is not None:
        from mavferry.pipeline.fleet import fleet_of_routes

        res = fleet_of_routes(sc, k, route, seed=seed, laps=sim_laps,
                              flight=flight_of(sc, kinematics_of(kinematics)))  # fmt: skip
        return print_fleet(res, as_json=as_json)
    model = flight_of(sc, kinematics_of(kinematics))
    print_routes(evaluate_route(sc, Route.parse(route), model, seed=seed, laps=sim_laps),
                 as_json=as_json)  # fmt: skip


@app.command()
def baselines(
    scenario: ScenarioArg,
    seed: SeedOpt = 0,
    sim_laps: SimLapsOpt = 400,
    kinematics: KinematicsOpt = DEFAULT_KINEMATICS,
    vehicle: VehicleOpt = None,
    uavs: UavsOpt = None,
    as_json: JsonOpt = False,
    wind: WindOpt = None,
) -> None:
    """Every non-learning planner's route with its analytic and simulated AD
    (with --uavs K: every fleet strategy for K ferries, mavferry.planners.fleet).

    The planners search on the constant model; under ``--kinematics multicopter``
    their routes are evaluated on it, and a ``best-cycle-mc`` row adds the
    local-search optimum of the multicopter AD (mavferry.timing.search).
    """
    sc = scenario_of(scenario, vehicle, wind)
    if (fleet_k := fleet_size(sc, uavs)) is not None:
        from mavferry.pipeline.fleet import fleet_strategies

        res = fleet_strategies(sc, fleet_k, seed=seed, laps=sim_laps,
                               flight=flight_of(sc, kinematics_of(kinematics)))  # fmt: skip
        return print_fleet(res, as_json=as_json)
    model = flight_of(sc, kinematics_of(kinematics))
    print_routes(baseline_routes(sc, model, seed=seed, laps=sim_laps, spinner=status),
                 as_json=as_json)  # fmt: skip
