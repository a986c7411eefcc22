"""``mavferry bench adaptive``: oracle fixed cycle, replan and td0 online, under each knowledge
mode, on the issue-18 scenarios (the table in docs/adaptive.md)."""

from __future__ import annotations

from typing import Annotated

import typer

from mavferry.cli.common import bench_app, emit_json, err_console, out_console, table
from mavferry.cli.options import deprecated, either
from mavferry.core.scenario import resolve_scenario
from mavferry.pipeline.simulate import BENCH_SCENARIOS, ONLINE_EPISODES, bench_adaptive, regime_rows


@bench_app.command("adaptive")
def bench_adaptive_cmd(
    scenarios: Annotated[
        list[str] | None,
        typer.Argument(help="Scenario files or bundled names (default: the issue-18 set)."),
    ] = None,
    duration_h: Annotated[
        float | None,
        typer.Option("--duration-h", help="Simulated flight per run (h; default 10).", min=0.01),
    ] = None,
    old_hours: Annotated[float | None, deprecated("--hours", "--duration-h", min=0.01)] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of traffic and training.", min=0)] = 0,
    online_episodes: Annotated[
        int,
        typer.Option("--online-episodes", help="td0: online TD(0) flights after training.", min=0),
    ] = ONLINE_EPISODES,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
) -> None:
    """AD of fixed / replan / td0 under full, observed and beacons knowledge."""
    hours = either(duration_h, old_hours, "--duration-h", "--hours", 10.0)
    scs = [resolve_scenario(s) for s in (scenarios or list(BENCH_SCENARIOS))]
    rows = bench_adaptive(
        scs, hours=hours, seed=seed, online_episodes=online_episodes,
        progress=lambda what: err_console.print(f"  {what}", style="dim"),
    )  # fmt: skip
    regimes = regime_rows(scs)
    if as_json:
        emit_json(
            {"bench": "adaptive", "hours": hours, "seed": seed, "results": rows, "regimes": regimes}
        )
        return
    cells = [[r["scenario"], r["knowledge"], r["controller"], f"{r['ad_s']:.2f} ± {r['ad_ci95_s']:.2f}",
              f"{100 * r['vs_fixed']:+.1f}%", f"{100 * r['delivery_ratio']:.1f}%", r["lost"],
              f"{r['decide_ms_mean']:.2f} / {r['decide_ms_max']:.1f}",
              "-" if r["train_s"] is None else f"{r['train_s']:.1f}"] for r in rows]  # fmt: skip
    columns = ["scenario", "knowledge", "controller", "AD s (±95%)", "vs fixed", "delivered",
               "lost", "decide ms mean/max", "train s"]  # fmt: skip
    out_console(as_json).print(
        table(
            f"Online controllers ({hours:g} h per run, a schedule scenario at least one of its "
            f"days; seed {seed})",
            columns,
            cells,
        )
    )
    if regimes:
        out_console(as_json).print(
            table(
                "What knowing the on/off state can buy a cyclic ferry (fluid limit, no switching cost)",
                ["scenario", "oracle cycle AD s", "per-regime best cycles AD s", "gain"],
                [
                    [r["scenario"], r["fixed_ad_s"], r["regime_ad_s"], f"{100 * r['gain']:.1f}%"]
                    for r in regimes
                ],
            )
        )
