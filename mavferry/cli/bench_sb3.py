"""``mavferry bench sb3``: Stable-Baselines3 at default settings on ``mavferry/Ferry-v0``.

Issue 12, item 4: does off-the-shelf RL (sb3-contrib's MaskablePPO, SB3's DQN, default
hyperparameters, the env options of :data:`mavferry.learners.sb3bench.ENV_OPTIONS`)
learn a route that visits every node? Issue 28: ``--reference search`` (and
``--shaping-gamma 0.99``) train on the env's spaces relative to a reference cycle, the
N-independent ones measured at 20 and 50 nodes. Each run is a fresh process
(:func:`mavferry.learners.sb3bench.run_isolated`); the logic lives there.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import typer

from mavferry.cli.common import bench_app, emitted, out_console, table
from mavferry.cli.options import JsonOpt, deprecated, either, scenarios_arg
from mavferry.core.errors import MavferryError


@bench_app.command("sb3")
def bench_sb3(
    scenarios: Annotated[
        list[str] | None,
        scenarios_arg(
            "Scenarios: bundled names or families such as random:20:0, hot:20:0 "
            "(default network1 ... network4)."
        ),
    ] = None,
    algos: Annotated[
        str, typer.Option("--algos", help="Comma-separated: maskable-ppo, dqn.")
    ] = "maskable-ppo,dqn",
    steps: Annotated[int, typer.Option(help="Env steps of training per run.", min=1)] = 200_000,
    networks: Annotated[str | None, deprecated("--networks", "SCENARIOS (positional)")] = None,
    seed: Annotated[int, typer.Option(help="Training seed.", min=0)] = 0,
    timeout_s: Annotated[float, typer.Option(help="Limit per training run (s).")] = 1800.0,
    reference: Annotated[
        str | None,
        typer.Option(
            "--reference",
            help="Train on spaces relative to a reference cycle: search or tour "
            "(the env's reference= option, issue 28). Default: node-indexed spaces.",
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Train, roll out the deterministic policy, extract its cycle, score it (exact AD)."""
    from mavferry.learners import bench
    from mavferry.learners.sb3bench import SB3_ALGOS

    algo_list = bench.algo_list(algos, SB3_ALGOS)
    listed = either(scenarios or None, None if networks is None else networks.split(","),
                    "SCENARIOS", "--networks", [f"network{k}" for k in range(1, 5)])  # fmt: skip
    specs = [s.strip() for s in listed if s.strip()]
    if not specs:
        raise MavferryError(f"bench sb3: {networks!r}: no scenario named")
    con = out_console(True)
    res = bench.bench_sb3(
        specs,
        algo_list,
        steps=steps,
        seed=seed,
        timeout_s=timeout_s,
        reference=reference,
        say=lambda line: con.print(line, highlight=False),
    )
    if not emitted(res, as_json):
        out_console(False).print(
            table(
                f"SB3 at default hyperparameters on mavferry/Ferry-v0 (seed {seed}; /best = ÷ "
                "best_cycle's AD, /TSP = ÷ the TSP tour's, /ref = ÷ the env's reference cycle's; "
                "AD of the extracted cycle, exact)",
                [
                    "network",
                    "algo",
                    "steps",
                    "wall s",
                    "route",
                    "visits all",
                    "AD s",
                    "/best",
                    "/TSP",
                    "/ref",
                    "route from",
                ],
                [_cells(r) for r in res.results],
            )
        )
    if failed := res.failed:
        raise MavferryError(
            f"{len(failed)} run(s) failed: "
            + "; ".join(f"{r['algo']} on {r['scenario']}: {r['error']}" for r in failed),
            exit_code=1,
        )


def _cells(r: dict[str, Any]) -> list[Any]:
    if "error" in r:
        return [r["scenario"], r["algo"], r["steps"], None, f"ERROR {r['error']}", "-", None,
                None, None, "-", "-"]  # fmt: skip
    ad = math.inf if r["ad_s"] is None else r["ad_s"]
    return [
        r["scenario"],
        r["algo"],
        r["steps"],
        r["train_s"],
        r["route"],
        "yes" if r["covers"] else "NO",
        ad,
        "inf" if r["vs_best"] is None else f"{r['vs_best']:.3f}",
        "inf" if r["vs_tsp"] is None else f"{r['vs_tsp']:.3f}",
        _vs_ref(r),
        r["how"],
    ]


def _vs_ref(r: dict[str, Any]) -> str:
    """AD ÷ the env's reference cycle's ("-" on the node-indexed spaces)."""
    if r.get("reference_ad_s") is None:
        return "-"
    return "inf" if r.get("vs_reference") is None else f"{r['vs_reference']:.3f}"
