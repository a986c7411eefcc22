"""``mavferry run --uavs K``: flags checked, :func:`mavferry.pipeline.run_fleet.run_fleet`
called, its tables printed (docs/fleet.md)."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from mavferry.cli.common import emitted, out_console, table
from mavferry.core.runfolder import claim_run_folder
from mavferry.core.scenario import Scenario
from mavferry.timing.flight import FlightModel

if TYPE_CHECKING:
    from mavferry.pipeline.run import RunOptions


def run_fleet_cmd(
    sc: Scenario, k: int, opts: RunOptions, flight: FlightModel, out: Path | None, *,
    as_json: bool,
) -> None:  # fmt: skip
    """The fleet run; exit 1 on FAIL."""
    from mavferry.pipeline.run_fleet import (
        check_fleet_run,
        fleet_out_dir,
        fleet_run_files,
        run_fleet,
    )

    t0 = time.monotonic()
    check_fleet_run(sc, k, fallback=opts.fallback)
    out = out or fleet_out_dir(sc, opts.algo, opts.seed, k)
    con = out_console(as_json)
    with claim_run_folder(out, fleet_run_files(opts.algo, k), force=opts.force) as claim:
        rep = run_fleet(
            sc, out, k, dataclasses.replace(opts, force=opts.force or claim.incomplete),
            flight=flight, progress=True,
            log=(lambda msg: print(msg, file=sys.stderr)) if as_json else (lambda msg: con.print(msg, markup=False)),
        )  # fmt: skip
    if not emitted(rep, as_json):
        fl = rep.fleet
        con.print(
            table(
                f"{sc.name}: {k} ferries, every strategy (LB_K {fl['lower_bound_s']:.2f} s, "
                f"best₁ {fl['single_best']['ad_s']:.2f} s: {fl['single_best']['planner']})",
                ["strategy", "routes", "phase s", "AD s", "sim AD s (±95%)", "AD/LB_K",
                 "AD/best₁", "chosen"],
                [
                    [
                        r["strategy"], " | ".join(",".join(x) for x in r["routes"]),
                        ",".join(f"{x:.1f}" for x in r["offsets_s"]), f"{r['ad_s']:.2f}",
                        f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}",
                        f"{r['vs_lower_bound']:.2f}", f"{r['vs_single_best']:.3f}",
                        "chosen" if r["chosen"] else "",
                    ]
                    for r in fl["strategies"]
                ],
            )
        )  # fmt: skip
        con.print(f"chosen: {fl['strategy']}, {fl['chosen_because']}", markup=False)
        for note in fl["notes"]:
            con.print(f"note: {note}", markup=False)
        con.print(
            table(
                f"{sc.name}: best strategy by fleet size (planning only)",
                ["K", "strategy", "routes", "AD s", "LB_K s", "AD/LB_K", "AD/best₁", "plan s"],
                [
                    [
                        f"{r['uavs']}{' (flown)' if r['flown'] else ''}", r["strategy"],
                        " | ".join(",".join(x) for x in r["routes"]), f"{r['ad_s']:.2f}",
                        f"{r['lower_bound_s']:.2f}", f"{r['vs_lower_bound']:.2f}",
                        f"{r['vs_single_best']:.3f}", f"{r['plan_s']:.1f}",
                    ]
                    for r in fl["per_k"]
                ],
            )
        )  # fmt: skip
        _print_flights(con, sc, k, fl, rep.doc["plan"])
        fli = fl["flights"]
        con.print(
            f"fleet AD: flown {fli['flown_ad_s']:.2f} ± {fli['flown_ci95_s']:.2f} s, planned "
            f"{fli['planned_ad_s']:.2f} s, gap {100 * fli['gap']:+.2f} % (tolerance "
            f"±{100 * opts.tolerance:g} %)\nverdict: {rep.verdict}",
            markup=False,
            highlight=False,
        )
        con.print(f"report: {rep.report_md}  ({time.monotonic() - t0:.1f} s)")
    if not rep.passed:
        raise typer.Exit(1)


def _print_flights(
    con: Any, sc: Scenario, k: int, fl: dict[str, Any], plan: dict[str, Any]
) -> None:
    """Each vehicle's flights: its missions flown together, or its sorties and swaps."""
    fli = fl["flights"]
    if fli.get("kind") != "sorties":
        con.print(
            table(
                f"{sc.name}: {k} vehicles flown",
                ["vehicle", "sysid", "route", "start s", "visits flown", "lap s planned",
                 "lap s flown", "error"],
                [
                    [
                        v["vehicle"], v["sysid"], ",".join(v["route"]), f"{v['start_s']:.1f}",
                        f"{v['flown_visits']}/{v['planned_visits']}", f"{v['planned_lap_s']:.2f}",
                        f"{v['flown_lap_s']:.2f}", v["error"] or "-",
                    ]
                    for v in fli["vehicles"]
                ],
            )
        )  # fmt: skip
        return
    flown = {v["vehicle"]: v for v in fli["vehicles"]}
    con.print(
        table(
            f"{sc.name}: each vehicle's schedule (one {plan['period_s']:.1f} s period, "
            f"{fli['periods_flown']} flown)",
            ["vehicle", "altitude m", "sortie", "mission", "take-off s", "visits", "touchdown s",
             "on the ground s", "energy Wh", "flown"],
            [
                [
                    v["vehicle"], f"{v['altitude_m']:g}", s["sortie"], s["mission"],
                    f"{v['offset_s'] + s['takeoff_s']:.1f}", ",".join(s["nodes"]),
                    f"{v['offset_s'] + s['takeoff_s'] + s['touchdown_s']:.1f}",
                    f"{s['downtime_s']:.1f}", f"{s['energy_wh']:.1f}",
                    f"{flown[v['vehicle']]['visits_flown']}/{flown[v['vehicle']]['visits_planned']}"
                    if s["sortie"] == 1 else "",
                ]
                for v in plan["vehicles"]
                for s in v["sorties"]
            ],
        )
    )  # fmt: skip
    always = "yes" if plan["airborne_always"] else "no"
    con.print(f"one vehicle always in the air: {always}", markup=False)
