"""``mavferry scenarios`` (the bundled scenarios, one line each) and ``mavferry --version``."""

from __future__ import annotations

from typing import Annotated

import typer

from mavferry import __version__
from mavferry.cli.common import app, console, emitted, table
from mavferry.cli.options import JsonOpt


def _version(value: bool) -> None:
    if value:
        typer.echo(f"mavferry {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            help="Print mavferry's version and exit.",
            is_eager=True,
            callback=_version,
        ),
    ] = False,
) -> None:
    """Mission planner for UAV message ferries: learn a route, compile a MAVLink mission,
    prove its delay in SITL."""


@app.command("scenarios")
def scenarios_cmd(as_json: JsonOpt = False) -> None:
    """List the bundled scenarios (every SCENARIO argument takes these names), one line each."""
    from mavferry.core.catalogue import Catalogue, bundled_scenarios

    rows = bundled_scenarios()
    if emitted(Catalogue(tuple(rows)), as_json):
        return
    console.print(
        table(
            "bundled scenarios (missions/*.toml)",
            ["name", "nodes", "m/s", "traffic", "pack mAh", "uavs", "description"],
            [
                [
                    r.name,
                    r.nodes,
                    f"{r.speed_m_s:g}",
                    r.traffic_model + (f" + {r.outages} outage(s)" if r.outages else ""),
                    "-" if r.battery_mah is None else f"{r.battery_mah:g}",
                    r.uavs,
                    r.summary,
                ]
                for r in rows
            ],
        )
    )
