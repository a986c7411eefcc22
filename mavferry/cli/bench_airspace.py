"""``mavferry bench airspace``: planning time with no-fly zones against without (issue 24)."""

from __future__ import annotations

from typing import Annotated

import typer

from mavferry.cli.common import bench_app, emitted, out_console, table
from mavferry.cli.options import JsonOpt


@bench_app.command("airspace")
def bench_airspace_cmd(
    nodes: Annotated[int, typer.Option("--nodes", min=2, max=250, help="Nodes per scenario.")] = 50,
    zones: Annotated[int, typer.Option("--zones", min=1, max=100, help="No-fly zones.")] = 20,
    seeds: Annotated[int, typer.Option("--seeds", min=1, max=100, help="Scenarios drawn.")] = 2,
    span_m: Annotated[
        float, typer.Option("--span-m", min=100, max=50_000, help="Side of the square (m).")
    ] = 6000.0,
    margin_m: Annotated[
        float, typer.Option("--margin-m", min=0, max=1000, help="[airspace] margin_m.")
    ] = 30.0,
    kicks: Annotated[
        int | None,
        typer.Option(
            "--kicks",
            min=0,
            help="best_cycle's kicks (default: the planner's).",
            show_default=False,
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Time the same planning (leg matrices, TSP, best cycle) on random scenarios without
    and with random no-fly zones; the issue's target is a ratio of at most 2."""
    from mavferry.pipeline.airspace_bench import bench_airspace

    res = bench_airspace(
        nodes=nodes, zones=zones, seeds=seeds, span_m=span_m, margin_m=margin_m, kicks=kicks
    )
    if emitted(res, as_json):
        return
    out_console(as_json).print(
        table(
            f"planning with {zones} zones at {nodes} nodes ({span_m:g} m square, margin {margin_m:g} m)",
            [
                "seed",
                "bent legs",
                "geometry s",
                "plan s plain",
                "plan s zones",
                "ratio",
                "AD s plain",
                "AD s zones",
            ],
            [
                [
                    r.seed,
                    f"{100 * r.bent_legs:.0f} %",
                    r.geometry_s,
                    r.plan_plain_s,
                    r.plan_zones_s,
                    f"{r.ratio:.2f}",
                    r.ad_plain_s,
                    r.ad_zones_s,
                ]
                for r in res.results
            ],
        )
    )
