"""``mavferry sweep``: many scenarios × algorithms × settings × seeds, locally or on Ray."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from mavferry.cli.common import app, emit_json, err_console, out_console, table
from mavferry.cli.options import EngineChoice, JsonOpt
from mavferry.core.scenario import resolve_scenario
from mavferry.learners import registry


@app.command()
def sweep(
    scenarios: Annotated[
        list[str],
        typer.Argument(
            help="Scenario TOML files (or bundled names such as network1).", show_default=False
        ),
    ],
    algos: Annotated[
        str,
        typer.Option(
            "--algos", help=f"Comma-separated learners (of {', '.join(registry.names())})."
        ),
    ] = ",".join(registry.names()),
    seeds: Annotated[str, typer.Option("--seeds", help="Seeds: 0-9, or 0,2,5-7.")] = "0-4",
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Sweep a config field: KEY=V1,V2 (repeatable; keys are the algorithm's config fields).",
            show_default=False,
        ),
    ] = None,
    engine: Annotated[
        EngineChoice,
        typer.Option("--engine", help="local (a process pool on this machine) or ray."),
    ] = EngineChoice.local,
    address: Annotated[
        str | None,
        typer.Option(
            "--address",
            help="Ray cluster to join (auto, or ray://HOST:PORT); default: a local Ray instance.",
            show_default=False,
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            help="Tasks in flight (default: CPU count; for Ray: the cluster's CPUs).",
            min=1,
            show_default=False,
        ),
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", help="Results folder; re-running with it resumes.")
    ] = Path("runs/sweep"),
    reuse_workers: Annotated[
        bool,
        typer.Option(
            "--reuse-workers",
            help="Run several tasks per worker process: faster for tiny tasks, but a task's "
            "peak memory then includes what earlier tasks of its worker loaded.",
        ),
    ] = False,
    plot: Annotated[bool, typer.Option(help="Write ad_by_setting.png.")] = True,
    as_json: JsonOpt = False,
) -> None:
    """Train every scenario × algorithm × --set combination × seed, score each route with the
    AD referee against TSP and the best-cycle search, and summarise over seeds."""
    from mavferry.sweep.engines import make_engine
    from mavferry.sweep.grid import build_tasks, parse_seeds
    from mavferry.sweep.runner import run_sweep
    from mavferry.sweep.store import ResultStore
    from mavferry.sweep.summary import (
        TABLE_COLUMNS,
        best_lines,
        markdown,
        plot_ad_by_setting,
        summarize,
        table_rows,
    )

    algo_list = [a.strip() for a in algos.split(",") if a.strip()]
    seed_list = parse_seeds(seeds)
    loaded = [resolve_scenario(s) for s in scenarios]
    specs = build_tasks(loaded, algo_list, seed_list, set_ or [])
    eng = make_engine(engine.value, workers=workers, address=address, fresh=not reuse_workers)
    store = ResultStore(out)
    store.write_json(
        "sweep.json",
        {
            "argv": sys.argv[1:],
            "engine": engine.value,
            "address": address,
            "workers": workers,
            "reuse_workers": reuse_workers,
            "tasks": [s.describe() for s in specs],
        },
    )
    try:
        report = run_sweep(specs, eng, store, progress=True)
    except KeyboardInterrupt:
        err_console.print(
            f"interrupted: finished tasks are saved in {out}; run the same command to resume",
            markup=False,
        )
        raise
    summary = summarize(report.rows, report.baselines)
    store.write_json("summary.json", summary)
    (out / "summary.md").write_text(markdown(summary), encoding="utf-8")
    png = (
        plot_ad_by_setting(summary, out / "ad_by_setting.png")
        if plot and summary["groups"]
        else None
    )
    failures = [
        {k: f.get(k) for k in ("id", "scenario", "algo", "setting", "params", "seed", "error")}
        for f in report.failures
    ]
    if as_json:
        emit_json(
            {
                "out": str(out),
                "engine": engine.value,
                "tasks": report.total,
                "ran": report.ran,
                "skipped": report.skipped,
                "failed": len(failures),
                "failures": failures,
                "wall_s": report.wall_s,
                "results": str(store.results_path),
                "plot": str(png) if png else None,
                **summary,
            }
        )
    else:
        con = out_console(as_json)
        con.print(
            table(
                f"sweep: {report.total} tasks ({report.ran} run, {report.skipped} resumed, "
                f"{len(failures)} failed) in {report.wall_s:.1f} s; mean ± std over seeds",
                TABLE_COLUMNS,
                table_rows(summary),
            )
        )
        for line in best_lines(summary):
            con.print(line, markup=False, highlight=False)
        con.print(
            f"results: {store.results_path}" + (f"; plot: {png}" if png else ""), markup=False
        )
    if failures:
        err_console.print(f"{len(failures)} task(s) failed:", markup=False)
        for f in failures:
            err_console.print(
                f"  {f['scenario']} {f['algo']} {f['setting']} seed {f['seed']}: {f['error']}",
                markup=False,
                highlight=False,
                soft_wrap=True,
            )
        raise typer.Exit(1)
