"""``mavferry bench fleet``: every fleet strategy for K = 1, 2, 3 ferries, side by side."""

from __future__ import annotations

import time
from typing import Annotated, Any

import typer

from mavferry.cli.common import bench_app, emit_json, err_console, out_console, table
from mavferry.cli.options import SimLapsOpt
from mavferry.core.io import bundled_scenario
from mavferry.core.scenario import load_scenario, random_scenario, villages_scenario
from mavferry.planners.compare import sim_laps_note


@bench_app.command("fleet")
def bench_fleet(
    uavs: Annotated[str, typer.Option("--uavs", help="Fleet sizes, comma-separated.")] = "1,2,3",
    sim_laps: SimLapsOpt = 100,
    only: Annotated[
        str | None,
        typer.Option("--only", help="Comma-separated scenario names to run (default: all four)."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
) -> None:
    """Every fleet strategy on network3, network4, a random 20-node scenario and a
    local-traffic scenario (3 villages of 4 nodes): AD, simulated AD, ratio to the
    K-ferry lower bound and to the single-ferry best, planning time."""
    from mavferry.planners.fleet import compare_fleet

    try:
        ks = [int(x) for x in uavs.split(",")]
    except ValueError:
        raise typer.BadParameter(f"{uavs!r} is not a comma-separated list of integers") from None
    makers = {
        "network3": lambda: load_scenario(bundled_scenario("network3")),
        "network4": lambda: load_scenario(bundled_scenario("network4")),
        "random20": lambda: random_scenario(20, seed=0),
        "villages": villages_scenario,
    }
    names = list(makers) if only is None else [x.strip() for x in only.split(",")]
    unknown = [x for x in names if x not in makers]
    if unknown:
        raise typer.BadParameter(
            f"--only: unknown {', '.join(unknown)} (one of {', '.join(makers)})"
        )
    scenarios = [makers[x]() for x in names]
    rows: list[dict[str, Any]] = []
    for sc in scenarios:
        for k in ks:
            t0 = time.perf_counter()
            for row in compare_fleet(sc, k, laps=sim_laps):
                rows.append({"scenario": sc.name, "nodes": sc.n, **row})
            rows.append(
                {"scenario": sc.name, "nodes": sc.n, "uavs": k, "strategy": "(all)",
                 "plan_s": time.perf_counter() - t0}
            )  # fmt: skip
    note = sim_laps_note([r | {"name": f"{r['scenario']} K={r['uavs']} {r['strategy']}"}
                          for r in rows if "sim_laps" in r], sim_laps)  # fmt: skip
    if note is not None:
        err_console.print(note, markup=False, highlight=False, soft_wrap=True)
    if as_json:
        emit_json({"bench": "fleet", "results": rows})
        return
    columns = ["scenario", "K", "strategy", "AD s", "sim AD s (±95%)", "AD/LB_K", "AD/best_1",
               "plan s", "routes"]  # fmt: skip
    out_console(as_json).print(
        table(
            "Fleet strategies (AD s; ratios to the K-ferry lower bound and the 1-ferry best)",
            columns,
            [_table_row(r) for r in rows],
        )
    )


def _table_row(r: dict[str, Any]) -> list[Any]:
    head = [r["scenario"], r["uavs"], r["strategy"]]
    if r["strategy"] == "(all)":
        return [*head, "", "", "", "", f"{r['plan_s']:.1f}", "total"]
    return [
        *head,
        f"{r['ad_s']:.2f}",
        f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}",
        f"{r['vs_lower_bound']:.2f}",
        f"{r['vs_single_best']:.3f}",
        f"{r['plan_s']:.1f}",
        " | ".join(",".join(x) for x in r["routes"]),
    ]
