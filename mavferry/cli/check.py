"""``mavferry check MISSION SCENARIO``: validate's checks before flight, without flying."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mavferry.cli.common import app, emitted, out_console, table
from mavferry.cli.options import JsonOpt, NodeRadiusOpt, ScenarioArg, scenario_of
from mavferry.mission.formats import read_mission
from mavferry.pipeline.check import check_file
from mavferry.pipeline.validate import NODE_RADIUS_M


@app.command()
def check(
    mission: Annotated[
        Path,
        typer.Argument(
            help="Mission file (.waypoints, .plan, .geojson, .kml).", show_default=False
        ),
    ],
    scenario: ScenarioArg,
    node_radius_m: NodeRadiusOpt = NODE_RADIUS_M,
    as_json: JsonOpt = False,
) -> None:
    """Check a mission file against a scenario as validate does before it flies: waypoints
    at nodes (or turn points around no-fly zones), speeds and holds, the lap, and no leg
    across a no-fly zone or out of the operating area (one line per crossing, exit 2)."""
    sc = scenario_of(scenario)
    res = check_file(sc, read_mission(mission), where=str(mission), radius_m=node_radius_m)
    if emitted(res, as_json):
        return
    out_console(as_json).print(
        table(
            f"{res.mission} against {res.scenario}",
            ["figure", "value"],
            [
                ["items", res.items],
                ["lap", ",".join(res.route)],
                ["laps", res.laps],
                ["turn points", res.turn_points],
                ["no-fly zones (all clear)", res.zones],
                ["fence items", res.fence_items],
            ],
        )
    )
    out_console(as_json).print("check: OK", style="bold green")
