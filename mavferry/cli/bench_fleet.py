"""``mavferry bench fleet``: every fleet strategy for K = 1, 2, 3 ferries, side by side."""

from __future__ import annotations

import time
from typing import Annotated, Any

import typer

from mavferry.cli.common import bench_app, emit_json, err_console, out_console, table
from mavferry.cli.options import SimLapsOpt, deprecated, either, scenarios_arg
from mavferry.core.errors import MavferryError
from mavferry.core.io import bundled_scenario
from mavferry.core.scenario import load_scenario, random_scenario, villages_scenario
from mavferry.planners.compare import sim_laps_note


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
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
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
    from mavferry.planners.fleet import compare_fleet

    uavs = either(fleet_sizes, old_uavs, "--fleet-sizes", "--uavs", "1,2,3")
    try:
        ks = [int(x) for x in uavs.split(",")]
    except ValueError:
        raise MavferryError(
            f"--fleet-sizes {uavs!r}: not a comma-separated list of integers"
        ) from None
    listed = either(scenarios or None, None if only is None else only.split(","),
                    "SCENARIOS", "--only", None)  # fmt: skip
    makers = {
        "network3": lambda: load_scenario(bundled_scenario("network3")),
        "network4": lambda: load_scenario(bundled_scenario("network4")),
        "random20": lambda: random_scenario(20, seed=0),
        "villages": villages_scenario,
    }
    names = list(makers) if listed is None else [x.strip() for x in listed]
    unknown = [x for x in names if x not in makers]
    if unknown:
        raise MavferryError(
            f"bench fleet: unknown scenario {', '.join(unknown)} (one of {', '.join(makers)})"
        )
    built = [makers[x]() for x in names]
    rows: list[dict[str, Any]] = []
    for sc in built:
        for k in ks:
            t0 = time.perf_counter()
            planned = compare_fleet(sc, k, laps=sim_laps)
            for row in planned:
                rows.append({"scenario": sc.name, "nodes": sc.n, **row})
            total_s = time.perf_counter() - t0
            if learner:  # not in the (all) time: that is the planners' comparison
                from mavferry.learners.fleet_td0 import FleetTD0Config
                from mavferry.pipeline.fleet_learn import learn_beside

                _, row = learn_beside(sc, k, planned, FleetTD0Config(), laps=sim_laps)
                rows.append({"scenario": sc.name, "nodes": sc.n, **row})
            rows.append(
                {"scenario": sc.name, "nodes": sc.n, "uavs": k, "strategy": "(all)",
                 "plan_s": total_s}
            )  # fmt: skip
    note = sim_laps_note([r | {"name": f"{r['scenario']} K={r['uavs']} {r['strategy']}"}
                          for r in rows if "sim_laps" in r], sim_laps)  # fmt: skip
    if note is not None:
        err_console.print(note, markup=False, highlight=False, soft_wrap=True)
    if as_json:
        emit_json({"bench": "fleet", "results": rows})
        return
    columns = ["scenario", "K", "strategy", "AD s", "sim AD s (±95%)", "AD/LB_K", "AD/best_1",
               "AD/best_K", "plan s", "routes"]  # fmt: skip
    # best_K: the best planner strategy for the scenario and K (the learner's row excluded)
    best_k: dict[tuple[str, int], float] = {}
    for r in rows:
        if r["strategy"] != "(all)" and "extraction" not in r:
            key = (r["scenario"], r["uavs"])
            best_k[key] = min(best_k.get(key, float("inf")), r["ad_s"])
    out_console(as_json).print(
        table(
            "Fleet strategies (AD s; ratios to the K-ferry lower bound, the 1-ferry best and "
            "the best planner for K)",
            columns,
            [_table_row(r, best_k) for r in rows],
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
