"""``mavferry bench learners``: td0 and dqn against TSP, best-cycle and the seed's tables.

Each training run is a fresh subprocess (:mod:`mavferry.learners.benchrun`), so
the peak RSS reported is that run's own. Targets (issue 3): AD ≤ TSP and within
2 % of best-cycle on network1-4; td0 < 30 s, dqn < 120 s per network; RSS <
150 MB td0 / 600 MB dqn. Issue 12, at 20 nodes and more (``--random``: the
scenarios of :func:`mavferry.learners.benchrun.issue_scenario`): the learned route
visits every node, AD ≤ 1.03 × the best known (the better of best-cycle and TSP),
train < 60 s up to 50 nodes and < 180 s at 80; RSS < 1 GB.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from typing import Annotated, Any

import typer

from mavferry.cli.common import bench_app, emit_json, out_console, table
from mavferry.cli.options import scenarios_arg
from mavferry.core.errors import MavferryError
from mavferry.learners import registry

#: The seed's Table II (its TD(0): time s, memory MB), Table IV (its ref. [2]: time s)
#: and Table V (its DQN: memory MB, upper bounds), by network.
SEED_RL_S = {"network1": 25200, "network2": 23400, "network3": 40520, "network4": 493900}
SEED_RL_MB = {"network1": 277, "network2": 289, "network3": 328, "network4": 376}
SEED_REF2_S = {"network1": 822, "network2": 1451, "network3": 1445, "network4": 2012}
SEED_DQN_MB = {"network1": 456, "network2": 395, "network3": 541, "network4": 575}

#: The seed's figure for the same kind of learner (its TD(0), its DQN), where it has one.
SEED_MB_OF = {"td0": SEED_RL_MB, "dqn": SEED_DQN_MB}
#: Targets by learner (issue 3), from the learner registry.
TIME_TARGET_S = {name: lr.time_target_s for name, lr in registry.LEARNERS.items()}
RSS_TARGET_MB = {name: lr.rss_target_mb for name, lr in registry.LEARNERS.items()}


def run_worker(algo: str, spec: str, seed: int, episodes: int | None, timeout_s: float) -> Any:
    """One training run in a fresh interpreter; its JSON summary."""
    cmd = [sys.executable, "-m", "mavferry.learners.benchrun", algo, spec, str(seed)]
    cmd.append("-" if episodes is None else str(episodes))
    env = dict(os.environ)
    try:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout_s, env=env, check=False
        )
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout_s:.0f} s"}
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return {"error": f"exit {proc.returncode}: {tail}"}
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    if row.get("ad_s", 0.0) is None:  # a route that misses a node: infinite AD (JSON null)
        row["ad_s"] = math.inf
    return row


def verdict(row: dict[str, Any]) -> str:
    """``ok`` or the list of missed targets."""
    miss = []
    seed_net = row["scenario"] in SEED_RL_S
    if seed_net:
        if row["vs_tsp"] > 1.0 + 1e-9:
            miss.append("AD>TSP")
        if row["vs_best"] > 1.02:
            miss.append(">2% best")
        if row["train_s"] > TIME_TARGET_S[row["algo"]]:
            miss.append("time")
    if row["nodes"] >= 20:
        if not row.get("covers", True):
            miss.append("misses nodes")
        if row["vs_best"] > 1.03:
            miss.append(">3% best")
        if row["train_s"] > (60.0 if row["nodes"] <= 50 else 180.0):
            miss.append("time")
        if row["peak_rss_mb"] > 1000.0:
            miss.append("RSS")
    elif row["peak_rss_mb"] > RSS_TARGET_MB[row["algo"]]:
        miss.append("RSS")
    return "ok" if not miss else "MISS " + ",".join(miss)


@bench_app.command("learners")
def bench_learners(
    scenarios: Annotated[
        list[str] | None,
        scenarios_arg(
            "Scenarios besides the --random families: bundled names "
            "(default network1 ... network4; --no-networks: none)."
        ),
    ] = None,
    algos: Annotated[
        str,
        typer.Option(
            "--algos", help=f"Comma-separated learners (of {', '.join(registry.names())})."
        ),
    ] = ",".join(registry.names()),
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
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON object on stdout.")
    ] = False,
) -> None:
    """Route AD vs TSP and best-cycle, train time and peak RSS of each learner (fresh processes)."""
    from mavferry.dtn.metrics import analytic_ad
    from mavferry.learners.benchrun import KINDS, scenario_of
    from mavferry.planners.baselines import best_cycle, tsp

    algo_list = [a.strip() for a in algos.split(",") if a.strip()]
    if not algo_list or any(a not in TIME_TARGET_S for a in algo_list):
        raise MavferryError(
            f"--algos {algos!r}: comma-separated learners of {', '.join(registry.names())}"
        )
    try:
        sizes = [int(s) for s in random_sizes.split(",") if s.strip()]
        sc_seeds = [int(s) for s in scenario_seeds.split(",") if s.strip()]
    except ValueError:
        raise MavferryError(
            f"--random {random_sizes!r} / --scenario-seeds {scenario_seeds!r}: comma-separated "
            "integers"
        ) from None
    kind_list = [k.strip() for k in kinds.split(",") if k.strip()]
    if any(k not in KINDS for k in kind_list):
        raise MavferryError(f"--kinds {kinds!r}: comma-separated {', '.join(KINDS)}")
    if networks and scenarios:
        raise MavferryError("bench learners: SCENARIOS or --no-networks, not both")
    specs = [] if networks else list(scenarios or [f"network{k}" for k in range(1, 5)])
    specs += [f"{k}:{n}:{s}" for n in sizes for k in kind_list for s in sc_seeds]
    rows: list[dict[str, Any]] = []
    con = out_console(True)
    for spec in specs:
        sc = scenario_of(spec)
        ad_tsp = analytic_ad(sc, tsp(sc))
        t_search = time.perf_counter()
        ad_best = min(analytic_ad(sc, best_cycle(sc)), ad_tsp)  # best known
        search_s = time.perf_counter() - t_search
        for algo in algo_list:
            con.print(f"bench learners: {algo} on {sc.name} ...", highlight=False)
            res = run_worker(algo, spec, seed, episodes, timeout_s)
            if "error" in res:
                raise MavferryError(f"{algo} on {sc.name}: {res['error']}", exit_code=1)
            row = {
                **res,
                "tsp_ad_s": ad_tsp,
                "best_cycle_ad_s": ad_best,
                "search_s": search_s,
                "vs_tsp": res["ad_s"] / ad_tsp,
                "vs_best": res["ad_s"] / ad_best,
                "seed_time_ratio": (
                    SEED_RL_S[sc.name] / res["train_s"] if sc.name in SEED_RL_S else None
                ),
                "ref2_time_ratio": (
                    SEED_REF2_S[sc.name] / res["train_s"] if sc.name in SEED_REF2_S else None
                ),
                "seed_mb": SEED_MB_OF.get(algo, {}).get(sc.name),
            }
            row["verdict"] = verdict(row)
            rows.append(row)
    if as_json:
        emit_json({"bench": "learners", "seed": seed, "results": rows})
        return
    out_console(False).print(
        table(
            f"Learners (seed {seed}): route AD vs TSP and best-cycle, training cost "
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
                for r in rows
            ],
        )
    )
