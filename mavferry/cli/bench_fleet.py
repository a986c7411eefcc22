"""``mavferry bench fleet``: every fleet strategy for K = 1, 2, 3 ferries, side by side."""

from __future__ import annotations

from typing import Annotated, Any

import typer

from mavferry.cli.common import bench_app, emitted, err_console, out_console, say, table
from mavferry.cli.options import JsonOpt, SimLapsOpt, deprecated, either, scenarios_arg
from mavferry.core.errors import MavferryError


@bench_app.command("fleet")
def bench_fleet(
    scenarios: Annotated[
        list[str] | None,
        scenarios_arg(
            "Scenarios to run: network3, network4, random20, villages (default: all four)."
        ),
    ] = None,
    fleet_sizes: Annotated[
        str | None,
        typer.Option("--fleet-sizes", help="Fleet sizes K, comma-separated (default 1,2,3)."),
    ] = None,
    old_uavs: Annotated[str | None, deprecated("--uavs", "--fleet-sizes")] = None,
    sim_laps: SimLapsOpt = 100,
    only: Annotated[str | None, deprecated("--only", "SCENARIOS (positional)")] = None,
    as_json: JsonOpt = False,
    learner: Annotated[
        bool,
        typer.Option(
            "--learner/--no-learner",
            help="Also train td0 for K ferries (a 'td0 (learned, ...)' row with its train time).",
        ),
    ] = True,
) -> None:
    """Every fleet strategy on network3, network4, a random 20-node scenario and a
    local-traffic scenario (3 villages of 4 nodes): AD, simulated AD, ratio to the
    K-ferry lower bound and to the single-ferry best, planning time; and td0 for K ferries
    warm-started from the best shared plan (plan s = its train time, warm start included)."""
    from mavferry.pipeline.benches import FLEET_SCENARIOS
    from mavferry.pipeline.benches import bench_fleet as fleet_job

    uavs = either(fleet_sizes, old_uavs, "--fleet-sizes", "--uavs", "1,2,3")
    try:
        ks = [int(x) for x in uavs.split(",")]
    except ValueError:
        raise MavferryError(
            f"--fleet-sizes {uavs!r}: not a comma-separated list of integers"
        ) from None
    listed = either(scenarios or None, None if only is None else only.split(","),
                    "SCENARIOS", "--only", None)  # fmt: skip
    names = list(FLEET_SCENARIOS) if listed is None else [x.strip() for x in listed]
    res = fleet_job(names, ks, sim_laps, learner=learner)
    say(err_console, res.note())
    if emitted(res, as_json):
        return
    columns = ["scenario", "K", "strategy", "AD s", "sim AD s (±95%)", "AD/LB_K", "AD/best_1",
               "AD/best_K", "plan s", "routes"]  # fmt: skip
    best_k = res.best_k()
    out_console(as_json).print(
        table(
            "Fleet strategies (AD s; ratios to the K-ferry lower bound, the 1-ferry best and "
            "the best planner for K)",
            columns,
            [_table_row(r, best_k) for r in res.results],
        )
    )


def _table_row(r: dict[str, Any], best_k: dict[tuple[str, int], float]) -> list[Any]:
    head = [r["scenario"], r["uavs"], r["strategy"]]
    if r["strategy"] == "(all)":
        return [*head, "", "", "", "", "", f"{r['plan_s']:.1f}", "total"]
    sim = "-" if r["sim_ad_s"] is None else f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}"
    return [
        *head,
        f"{r['ad_s']:.2f}",
        sim,
        f"{r['vs_lower_bound']:.2f}",
        f"{r['vs_single_best']:.3f}",
        f"{r['ad_s'] / best_k[r['scenario'], r['uavs']]:.3f}",
        f"{r['plan_s']:.1f}",
        " | ".join(",".join(x) for x in r["routes"]),
    ]
