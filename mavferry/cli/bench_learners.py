"""``mavferry bench learners``: td0 and dqn against TSP, best-cycle and the seed's tables
(the job, its targets and the seed's figures: :mod:`mavferry.learners.bench`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

import typer

from mavferry.cli.common import bench_app, emitted, out_console, table
from mavferry.cli.options import ALL_ALGOS, AlgosOpt, JsonOpt, scenarios_arg

if TYPE_CHECKING:
    from mavferry.learners.bench import LearnersBench


@bench_app.command("learners")
def bench_learners(
    scenarios: Annotated[
        list[str] | None,
        scenarios_arg(
            "Scenarios besides the --random families: bundled names "
            "(default network1 ... network4; --no-networks: none)."
        ),
    ] = None,
    algos: AlgosOpt = ALL_ALGOS,
    seed: Annotated[int, typer.Option(help="Training seed.", min=0)] = 0,
    episodes: Annotated[
        int | None, typer.Option(help="Override the algos' default episodes.")
    ] = None,
    random_sizes: Annotated[
        str, typer.Option("--random", help="Node counts of the issue-12 scale scenarios.")
    ] = "20",
    kinds: Annotated[
        str, typer.Option("--kinds", help="Scale scenario kinds: hot,uniform,cluster.")
    ] = "hot",
    scenario_seeds: Annotated[
        str, typer.Option("--scenario-seeds", help="Seeds of the scale scenarios, e.g. 0,1,2.")
    ] = "0",
    networks: Annotated[
        bool,
        typer.Option(
            "--no-networks", help="Only the --random families (no SCENARIOS, no network1-4)."
        ),
    ] = False,
    timeout_s: Annotated[float, typer.Option(help="Limit per training run (s).")] = 900.0,
    as_json: JsonOpt = False,
) -> None:
    """Route AD vs TSP and best-cycle, train time and peak RSS of each learner (fresh processes)."""
    from mavferry.learners import bench

    specs = bench.learner_specs(
        scenarios, no_networks=networks, sizes=random_sizes, kinds=kinds, seeds=scenario_seeds
    )
    con = out_console(True)
    res = bench.bench_learners(
        specs,
        bench.algo_list(algos, bench.TIME_TARGET_S),
        seed=seed,
        episodes=episodes,
        timeout_s=timeout_s,
        say=lambda line: con.print(line, highlight=False),
    )
    if emitted(res, as_json):
        return
    _print_learners(res)


def _print_learners(res: LearnersBench) -> None:
    """The table: AD against TSP and the best known, the training's cost, the verdict."""
    out_console(False).print(
        table(
            f"Learners (seed {res.seed}): route AD vs TSP and best-cycle, training cost "
            "(seed time ratio = seed's Table II time / ours; ref.[2] = Table IV / ours; "
            "/best = ÷ the best known, min of best-cycle and TSP)",
            [
                "scenario",
                "algo",
                "AD s",
                "/TSP",
                "/best",
                "route from",
                "visits",
                "train s",
                "RSS MB",
                "seed MB",
                "seed t/ours",
                "ref2 t/ours",
                "targets",
            ],
            [
                [
                    r["scenario"],
                    r["algo"],
                    r["ad_s"],
                    f"{r['vs_tsp']:.3f}",
                    f"{r['vs_best']:.3f}",
                    r["extraction"],
                    f"{len(r['route'])}",
                    r["train_s"],
                    f"{r['peak_rss_mb']:.0f}",
                    r["seed_mb"],
                    None if r["seed_time_ratio"] is None else f"{r['seed_time_ratio']:,.0f}x",
                    None if r["ref2_time_ratio"] is None else f"{r['ref2_time_ratio']:,.0f}x",
                    r["verdict"],
                ]
                for r in res.results
            ],
        )
    )
