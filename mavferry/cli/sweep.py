"""``mavferry sweep``: many scenarios × algorithms × settings × seeds, locally or on Ray."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from mavferry.cli.common import app, emitted, err_console, out_console, say, table
from mavferry.cli.options import ALL_ALGOS, AlgosOpt, EngineChoice, JsonOpt
from mavferry.core.scenario import resolve_scenario

if TYPE_CHECKING:
    from mavferry.sweep.job import SweepResult


ScenariosArg = Annotated[
    list[str],
    typer.Argument(
        help="Scenario TOML files (or bundled names such as network1).", show_default=False
    ),
]
SeedsOpt = Annotated[str, typer.Option("--seeds", help="Seeds: 0-9, or 0,2,5-7.")]
SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Sweep a config field: KEY=V1,V2 (repeatable; keys are the algorithm's config fields).",
        show_default=False,
    ),
]
EngineOpt = Annotated[
    EngineChoice,
    typer.Option("--engine", help="local (a process pool on this machine) or ray."),
]
AddressOpt = Annotated[
    str | None,
    typer.Option(
        "--address",
        help="Ray cluster to join (auto, or ray://HOST:PORT); default: a local Ray instance.",
        show_default=False,
    ),
]
WorkersOpt = Annotated[
    int | None,
    typer.Option(
        "--workers",
        help="Tasks in flight (default: CPU count; for Ray: the cluster's CPUs).",
        min=1,
        show_default=False,
    ),
]
SweepOutOpt = Annotated[
    Path, typer.Option("--out", help="Results folder; re-running with it resumes.")
]
ReuseWorkersOpt = Annotated[
    bool,
    typer.Option(
        "--reuse-workers",
        help="Run several tasks per worker process: faster for tiny tasks, but a task's "
        "peak memory then includes what earlier tasks of its worker loaded.",
    ),
]
PlotOpt = Annotated[bool, typer.Option(help="Write ad_by_setting.png.")]


@app.command()
def sweep(
    scenarios: ScenariosArg,
    algos: AlgosOpt = ALL_ALGOS,
    seeds: SeedsOpt = "0-4",
    set_: SetOpt = None,
    engine: EngineOpt = EngineChoice.local,
    address: AddressOpt = None,
    workers: WorkersOpt = None,
    out: SweepOutOpt = Path("runs/sweep"),
    reuse_workers: ReuseWorkersOpt = False,
    plot: PlotOpt = True,
    as_json: JsonOpt = False,
) -> None:
    """Train every scenario × algorithm × --set combination × seed, score each route with the
    AD referee against TSP and the best-cycle search, and summarise over seeds."""
    from mavferry.sweep.job import SweepOptions
    from mavferry.sweep.job import sweep as sweep_job

    opts = SweepOptions(
        tuple(a.strip() for a in algos.split(",") if a.strip()),
        seeds,
        tuple(set_ or []),
        engine.value,
        address,
        workers,
        reuse_workers,
        plot,
        tuple(sys.argv[1:]),
    )
    try:
        res = sweep_job([resolve_scenario(s) for s in scenarios], out, opts)
    except KeyboardInterrupt:
        err_console.print(
            f"interrupted: finished tasks are saved in {out}; run the same command to resume",
            markup=False,
        )
        raise
    if not emitted(res, as_json):
        _print_sweep(res)
    if res.failures:
        _print_failures(res)
        raise typer.Exit(1)


def _print_failures(res: SweepResult) -> None:
    """One line per failed task on stderr."""
    err_console.print(f"{len(res.failures)} task(s) failed:", markup=False)
    say(
        err_console,
        *(
            f"  {f['scenario']} {f['algo']} {f['setting']} seed {f['seed']}: {f['error']}"
            for f in res.failures
        ),
    )


def _print_sweep(res: SweepResult) -> None:
    """The summary table over seeds, the best settings, where the results are."""
    from mavferry.sweep.summary import TABLE_COLUMNS, best_lines, table_rows

    r, con = res.report, out_console(False)
    con.print(
        table(
            f"sweep: {r.total} tasks ({r.ran} run, {r.skipped} resumed, "
            f"{len(r.failures)} failed) in {r.wall_s:.1f} s; mean ± std over seeds",
            TABLE_COLUMNS,
            table_rows(res.summary),
        )
    )
    for line in best_lines(res.summary):
        con.print(line, markup=False, highlight=False)
    png = res.plot
    con.print(f"results: {res.results}" + (f"; plot: {png}" if png else ""), markup=False)
