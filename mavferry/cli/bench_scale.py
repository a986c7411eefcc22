"""``mavferry bench scale``: every command on generated layouts of 50 to 200 nodes (issue 28)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mavferry.cli.common import bench_app, emitted, err_console, out_console, table
from mavferry.cli.options import JsonOpt
from mavferry.core.errors import MavferryError

DEFAULT_LAYOUTS = "square:50,square:100,square:200,valley:100,clusters:120"


@bench_app.command("scale")
def bench_scale(
    out: Annotated[
        Path, typer.Option("--out", help="Folder for the scenarios, logs and outputs (created).")
    ],
    layouts: Annotated[
        str,
        typer.Option(
            "--layouts", help="FAMILY:N items (square, valley, clusters), comma-separated."
        ),
    ] = DEFAULT_LAYOUTS,
    commands: Annotated[
        str, typer.Option("--commands", help="Comma-separated subset of the commands run.")
    ] = "baselines,train,evaluate,compile,run",
    timeout_s: Annotated[
        float, typer.Option("--timeout-s", min=1.0, help="Per-command wall-clock limit.")
    ] = 1800.0,
    run_laps: Annotated[int, typer.Option("--run-laps", min=3, help="run's --laps.")] = 3,
    sim_laps: Annotated[int, typer.Option("--sim-laps", min=10, help="Simulation laps.")] = 400,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Layout and training seed.")] = 0,
    sweep: Annotated[
        str,
        typer.Option(
            "--sweep",
            help="One family's sizes, FAMILY:N,N,... (e.g. square:50,100,200); replaces --layouts.",
        ),
    ] = "",
    as_json: JsonOpt = False,
) -> None:
    """Wall time and peak memory of baselines, train --algo td0, evaluate (multicopter),
    compile --sorties and run on generated layouts (mavferry.learners.scale_layouts), each
    command a child process as a user runs it, with the growth exponents per command
    (wall, CPU less the interpreter's start-up, peak RSS; --sweep for one family's sizes)."""
    from mavferry.pipeline.scale_bench import COMMANDS, bench_scale, parse_layouts, parse_sweep

    chosen = [c.strip() for c in commands.split(",") if c.strip()]
    bad = [c for c in chosen if c not in COMMANDS]
    if bad or not chosen:
        raise MavferryError(f"--commands {commands!r}: choose from {', '.join(COMMANDS)}")
    items = parse_sweep(sweep) if sweep else parse_layouts(layouts)
    res = bench_scale(
        items, out, seed=seed, commands=chosen, timeout_s=timeout_s, run_laps=run_laps,
        sim_laps=sim_laps, progress=lambda s: err_console.print(s, markup=False),
    )  # fmt: skip
    if emitted(res, as_json):
        return
    con = out_console(as_json)
    con.print(
        table(
            f"bench scale (load average {res.load_avg[0]:.1f} on {res.cpus} CPUs at the end)",
            ["layout", "command", "exit", "wall s", "CPU s", "peak MB", "result"],
            [
                [
                    r.layout,
                    r.command,
                    "timeout" if r.exit_code is None else r.exit_code,
                    r.wall_s,
                    r.cpu_s,
                    r.peak_rss_mb,
                    r.detail,
                ]
                for r in res.rows
            ],
        )
    )
    if res.startup is not None:
        st = res.startup
        con.print(f"start-up (python -m mavferry --help): {st.wall_s:.1f} s wall, {st.cpu_s:.1f} s "
                  f"CPU, {st.peak_rss_mb:.0f} MB", markup=False, highlight=False)  # fmt: skip
    if res.left_out:
        con.print(
            f"growth: {res.left_out} rows of {out / 'results.jsonl'} measured with other "
            "settings (seed, laps) left out of the fits",
            markup=False,
            highlight=False,
        )
    for fam, metrics in res.growth.items():
        for metric, exps in metrics.items():
            if exps:
                words = ", ".join(f"{c} N^{k:.2f}" for c, k in exps.items())
                con.print(f"growth ({fam}, {metric}): {words}", markup=False, highlight=False)
