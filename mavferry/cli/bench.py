"""``mavferry bench ...``: benchmarks that print what they measure.

Other modules add their own ``bench`` subcommands by decorating with
``bench_app.command(...)``; this one holds the environment's.
"""

from __future__ import annotations

import time
from typing import Annotated

import numpy as np
import typer

from mavferry.cli.common import bench_app, emit_json, out_console, table
from mavferry.core.io import bundled_scenario
from mavferry.core.scenario import Scenario, load_scenario, random_scenario


def bench_scenarios(random_sizes: tuple[int, ...]) -> list[Scenario]:
    """network1-4 (bundled) and random scenarios of the given sizes (seed 0)."""
    out = [load_scenario(bundled_scenario(f"network{k}")) for k in range(1, 5)]
    out.extend(random_scenario(n, seed=0) for n in random_sizes)
    return out


@bench_app.command("env")
def bench_env(
    steps: Annotated[int, typer.Option(help="Random-policy steps per scenario.", min=100)] = 10_000,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON object on stdout.")
    ] = False,
) -> None:
    """Steps per second of FerryEnv under a random valid policy (network1-4, 20 and 50 nodes)."""
    from mavferry.dtn.env import FerryEnv

    rows = []
    for sc in bench_scenarios((20, 50)):
        env = FerryEnv(sc, max_steps=steps + 1)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        n = sc.n
        picks = rng.integers(1, n, size=steps)
        t0 = time.perf_counter()
        for k in range(steps):
            env.step((env.pos + int(picks[k])) % n)
        dt = time.perf_counter() - t0
        rows.append({"scenario": sc.name, "nodes": n, "steps": steps, "steps_per_s": steps / dt})
    if as_json:
        emit_json({"bench": "env", "results": rows})
        return
    out_console(as_json).print(
        table(
            "FerryEnv throughput (random valid actions)",
            ["scenario", "nodes", "steps", "steps/s"],
            [[r["scenario"], r["nodes"], r["steps"], f"{r['steps_per_s']:,.0f}"] for r in rows],
        )
    )
