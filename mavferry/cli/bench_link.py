"""``mavferry bench sitl`` and ``mavferry bench link``: the stub and the link, measured
(:mod:`mavferry.link.bench`)."""

from __future__ import annotations

from typing import Annotated

import typer

from mavferry.cli.common import bench_app, emitted, out_console, table
from mavferry.cli.options import JsonOpt, deprecated, either
from mavferry.link.bench import bench_link as link_job
from mavferry.link.bench import bench_sitl as sitl_job
from mavferry.link.bench import parse_lossy


@bench_app.command("sitl")
def bench_sitl(
    duration_h: Annotated[
        float | None,
        typer.Option("--duration-h", help="Mission length (h; default 1).", min=0.01),
    ] = None,
    old_hours: Annotated[float | None, deprecated("--hours", "--duration-h", min=0.01)] = None,
    speed_m_s: Annotated[
        float, typer.Option("--speed-m-s", help="Ground speed of the ring mission.", min=0.1)
    ] = 12.0,
    as_json: JsonOpt = False,
) -> None:
    """Fly a ring mission of about --duration-h at --speedup 0: wall time and leg timing errors."""
    res = sitl_job(either(duration_h, old_hours, "--duration-h", "--hours", 1.0), speed_m_s)
    if emitted(res, as_json):
        return
    con = out_console(False)
    rows = [
        [f"{e.a}->{e.b}", e.distance_m, e.expected_s, e.flown_s, e.error_pct]
        for e in res.legs[: res.n_wp]
    ]
    con.print(
        table("first lap: leg timing", ["leg", "dist m", "d/v+hold s", "flown s", "err %"], rows)
    )
    figures = [[k, v] for k, v in res.to_json().items()]
    con.print(table("bench sitl", ["figure", "value"], figures))


@bench_app.command("link")
def bench_link(
    items: Annotated[
        int, typer.Option("--items", help="Items of the mission uploaded each run.", min=8)
    ] = 110,
    trials: Annotated[int, typer.Option("--trials", help="Runs on the clean link.", min=1)] = 5,
    lossy_trials: Annotated[
        str,
        typer.Option(
            "--lossy",
            help="LOSS%:RUNS,... lossy links to measure (the stub's --loss-pct, each way, "
            "seeded by the run number).",
        ),
    ] = "20:20,40:10",
    as_json: JsonOpt = False,
) -> None:
    """Upload + verify an --items mission to a stub over loopback, clean and lossy."""
    res = link_job(items, trials, parse_lossy(lossy_trials))
    if emitted(res, as_json):
        return
    con = out_console(False)
    rows = []
    for link in res.links:
        j = link.to_json()
        rows.append([link.label, link.runs, j["ok"], j["median_s"], j["max_s"], j["mean_retries"]])
    con.print(
        table(
            f"bench link: upload + verify of {res.items} items (sitl-stub --speedup 1)",
            ["link", "runs", "completed", "median s", "max s", "client retransmissions"],
            rows,
        )
    )
    for link in res.links:
        for why in link.failures:
            con.print(f"{link.label}: failed: {why}", markup=False)
