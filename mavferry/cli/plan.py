"""Planning commands: ``mavferry evaluate`` and ``mavferry baselines``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from mavferry.cli.common import app, emit_json, out_console, table
from mavferry.dtn.metrics import analytic_ad, lower_bound_s, simulate_ad
from mavferry.route import Route
from mavferry.scenario import Scenario, load_scenario

ScenarioArg = Annotated[Path, typer.Argument(help="Scenario TOML file.", show_default=False)]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the event simulation.")]


def route_row(
    scenario: Scenario, label: str, route: Route, *, seed: int, laps: int
) -> dict[str, Any]:
    """Analytic AD, simulated AD with CI, and lap figures of one route."""
    ad = analytic_ad(scenario, route)
    sim = simulate_ad(scenario, route, laps=laps, seed=seed)
    lb = lower_bound_s(scenario)
    return {
        "name": label,
        "route": list(route.nodes),
        "ad_s": ad,
        "sim_ad_s": sim.ad_s,
        "sim_ci95_s": sim.ci95_s,
        "delivery_ratio": sim.delivery_ratio,
        "vs_lower_bound": ad / lb,
        "lap_m": route.length_m(scenario),
        "lap_s": route.lap_time_s(scenario),
    }


def print_routes(scenario: Scenario, rows: list[dict[str, Any]], *, as_json: bool) -> None:
    """Print route rows as a table (stdout) or one JSON object."""
    lb = lower_bound_s(scenario)
    if as_json:
        emit_json({"scenario": scenario.name, "lower_bound_s": lb, "routes": rows})
        return
    con = out_console(as_json)
    con.print(
        table(
            f"{scenario.name}: average delay (lower bound {lb:.2f} s)",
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
    laps: Annotated[int, typer.Option(help="Laps of the event simulation.", min=10)] = 400,
    as_json: JsonOpt = False,
) -> None:
    """Analytic and simulated average delay of one route."""
    sc = load_scenario(scenario)
    r = Route.parse(route)
    r.validate(sc)
    print_routes(sc, [route_row(sc, "route", r, seed=seed, laps=laps)], as_json=as_json)


@app.command()
def baselines(
    scenario: ScenarioArg,
    seed: SeedOpt = 0,
    laps: Annotated[int, typer.Option(help="Laps of the event simulation.", min=10)] = 400,
    as_json: JsonOpt = False,
) -> None:
    """Every non-learning planner's route with its analytic and simulated AD."""
    from mavferry.agents.baselines import BASELINES

    sc = load_scenario(scenario)
    rows = [route_row(sc, name, plan(sc), seed=seed, laps=laps) for name, plan in BASELINES.items()]
    print_routes(sc, rows, as_json=as_json)
