"""``mavferry bench ...``: benchmarks that print what they measure.

Other modules add their own ``bench`` subcommands by decorating with
``bench_app.command(...)``; this one holds the environment's.
"""

from __future__ import annotations

from typing import Annotated

import typer

from mavferry.cli.common import bench_app, emitted, out_console, table
from mavferry.cli.options import JsonOpt


@bench_app.command("env")
def bench_env(
    steps: Annotated[int, typer.Option(help="Random-policy steps per scenario.", min=100)] = 10_000,
    as_json: JsonOpt = False,
) -> None:
    """Steps per second of FerryEnv under a random valid policy (network1-4, 20 and 50 nodes)."""
    from mavferry.pipeline.benches import bench_env as env_job

    res = env_job(steps)
    if emitted(res, as_json):
        return
    out_console(as_json).print(
        table(
            "FerryEnv throughput (random valid actions)",
            ["scenario", "nodes", "steps", "steps/s"],
            [[r.scenario, r.nodes, r.steps, f"{r.steps_per_s:,.0f}"] for r in res.results],
        )
    )
