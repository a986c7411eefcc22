"""``mavferry bench sorties``: how long planning sorties takes (issue 16: under 10 s)."""

from __future__ import annotations

import dataclasses
import time
from typing import Annotated, Any

import typer

from mavferry.cli.common import bench_app, emit_json, out_console, table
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
    from mavferry.cli.bench import bench_scenarios
    from mavferry.core.vehicle import VehicleProfile
    from mavferry.mission.sorties import EnergyError, plan_sorties
    from mavferry.planners.baselines import best_cycle
    from mavferry.timing.flight import MulticopterFlight

    rows: list[dict[str, Any]] = []
    for sc in bench_scenarios(()):
        sc = dataclasses.replace(sc, vehicle=VehicleProfile(battery_mah=battery_mah))
        route = best_cycle(sc)
        t0 = time.perf_counter()
        try:
            plan = plan_sorties(sc, route, laps=laps, flight=MulticopterFlight(sc.vehicle))
        except EnergyError as exc:
            rows.append({"scenario": sc.name, "route": str(route), "error": str(exc)})
            continue
        dt = time.perf_counter() - t0
        rows.append(
            {
                "scenario": sc.name, "route": str(route), "plan_s": dt,
                "sorties": len(plan.sorties), "ad_with_swaps_s": plan.ad_s,
                "ad_without_swaps_s": plan.ad_without_swaps_s,
                "split": plan.describe(plan.choices[0]), "error": None,
            }
        )  # fmt: skip
    if as_json:
        emit_json({"bench": "sorties", "battery_mah": battery_mah, "laps": laps, "results": rows})
        return
    out_console(as_json).print(
        table(
            f"plan_sorties: {laps} laps, {battery_mah:g} mAh, multicopter, 120 s swaps",
            ["scenario", "route", "plan s", "sorties", "AD s swaps", "AD s no landing", "split"],
            [
                [
                    r["scenario"],
                    r["route"],
                    r.get("plan_s"),
                    r.get("sorties"),
                    r.get("ad_with_swaps_s"),
                    r.get("ad_without_swaps_s"),
                    r.get("split") or r["error"],
                ]
                for r in rows
            ],
        )
    )
