"""``mavferry bench sorties``: how long planning sorties takes (issue 16: under 10 s)."""

from __future__ import annotations

from typing import Annotated

import typer

from mavferry.cli.common import bench_app, emitted, out_console, table
from mavferry.cli.options import JsonOpt


@bench_app.command("sorties")
def bench_sorties(
    battery_mah: Annotated[
        float, typer.Option("--battery-mah", min=100, max=1e6, help="The pack (mAh at 12.6 V).")
    ] = 10000.0,
    laps: Annotated[int, typer.Option("--laps", min=1, max=1000, help="Laps planned.")] = 20,
    as_json: JsonOpt = False,
) -> None:
    """Wall time of plan_sorties (multicopter, the SITL quad) on network1-4's best cycles,
    with the long-run AD with and without the swaps."""
    from mavferry.pipeline.benches import bench_sorties as sorties_job

    res = sorties_job(battery_mah, laps)
    if emitted(res, as_json):
        return
    out_console(as_json).print(
        table(
            f"plan_sorties: {laps} laps, {battery_mah:g} mAh, multicopter, 120 s swaps",
            ["scenario", "route", "plan s", "sorties", "AD s swaps", "AD s no landing", "split"],
            [[r.scenario, r.route, r.plan_s, r.sorties, r.ad_with_swaps_s, r.ad_without_swaps_s,
              r.split or r.error] for r in res.results],
        )
    )  # fmt: skip
