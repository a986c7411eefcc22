"""``mavferry bench learners`` and ``bench sb3``: the jobs and their typed results.

``bench learners``: each training run is a fresh subprocess
(:mod:`mavferry.learners.benchrun`), so the peak RSS reported is that run's own. Targets
(issue 3): AD ≤ TSP and within 2 % of best-cycle on network1-4; td0 < 30 s, dqn < 120 s per
network; RSS < 150 MB td0 / 600 MB dqn. Issue 12, at 20 nodes and more (the scenarios of
:func:`mavferry.learners.benchrun.issue_scenario`): the learned route visits every node,
AD ≤ 1.03 × the best known (the better of best-cycle and TSP), train < 60 s up to 50 nodes
and < 180 s at 80; RSS < 1 GB. ``bench sb3``: :func:`mavferry.learners.sb3bench.run_isolated`
per scenario × algorithm.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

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
    """One training run in a fresh interpreter; its JSON summary (or its error)."""
    from mavferry.learners.sb3bench import json_worker

    cmd = [sys.executable, "-m", "mavferry.learners.benchrun", algo, spec, str(seed)]
    row = json_worker([*cmd, "-" if episodes is None else str(episodes)], {}, timeout_s)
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


def _ints(text: str) -> list[int]:
    return [int(s) for s in text.split(",") if s.strip()]


def learner_specs(
    scenarios: list[str] | None, *, no_networks: bool, sizes: str, kinds: str, seeds: str
) -> list[str]:
    """The scenario specs of ``bench learners``: SCENARIOS (default network1-4, none with
    ``no_networks``), then ``KIND:N:SEED`` for every ``--random`` size, kind and seed."""
    from mavferry.learners.benchrun import KINDS

    try:
        ns, sc_seeds = _ints(sizes), _ints(seeds)
    except ValueError:
        raise MavferryError(
            f"--random {sizes!r} / --scenario-seeds {seeds!r}: comma-separated integers"
        ) from None
    kind_list = [k.strip() for k in kinds.split(",") if k.strip()]
    if any(k not in KINDS for k in kind_list):
        raise MavferryError(f"--kinds {kinds!r}: comma-separated {', '.join(KINDS)}")
    if no_networks and scenarios:
        raise MavferryError("bench learners: SCENARIOS or --no-networks, not both")
    specs = [] if no_networks else list(scenarios or [f"network{k}" for k in range(1, 5)])
    return specs + [f"{k}:{n}:{s}" for n in ns for k in kind_list for s in sc_seeds]


def algo_list(algos: str, known: Any) -> list[str]:
    """``--algos a,b`` → [a, b]; MavferryError unless every name is in ``known``."""
    out = [a.strip() for a in algos.split(",") if a.strip()]
    if not out or any(a not in known for a in out):
        raise MavferryError(f"--algos {algos!r}: comma-separated learners of {', '.join(known)}")
    return out


@dataclass(frozen=True)
class LearnersBench:
    """``bench learners``: one row per scenario × learner (the worker's summary, the
    baselines' ADs, the ratios to them and to the seed's tables, the verdict)."""

    seed: int
    results: tuple[dict[str, Any], ...]

    def to_json(self) -> dict[str, Any]:
        return {"bench": "learners", **asdict(self)}


def bench_learners(
    specs: list[str],
    algos: list[str],
    *,
    seed: int,
    episodes: int | None,
    timeout_s: float,
    say: Callable[[str], None] = lambda line: None,
) -> LearnersBench:
    """Train each learner on each scenario in a fresh process, score its route against TSP
    and best-cycle; MavferryError (exit 1) when a run fails."""
    from mavferry.dtn.metrics import analytic_ad
    from mavferry.learners.benchrun import scenario_of
    from mavferry.planners.baselines import best_cycle, tsp

    rows: list[dict[str, Any]] = []
    for spec in specs:
        sc = scenario_of(spec)
        ad_tsp = analytic_ad(sc, tsp(sc))
        t_search = time.perf_counter()
        ad_best = min(analytic_ad(sc, best_cycle(sc)), ad_tsp)  # best known
        search_s = time.perf_counter() - t_search
        for algo in algos:
            say(f"bench learners: {algo} on {sc.name} ...")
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
                "seed_time_ratio": SEED_RL_S[sc.name] / res["train_s"]
                if sc.name in SEED_RL_S
                else None,
                "ref2_time_ratio": SEED_REF2_S[sc.name] / res["train_s"]
                if sc.name in SEED_REF2_S
                else None,
                "seed_mb": SEED_MB_OF.get(algo, {}).get(sc.name),
            }
            rows.append(row | {"verdict": verdict(row)})
    return LearnersBench(seed, tuple(rows))


@dataclass(frozen=True)
class Sb3Bench:
    """``bench sb3``: one row per scenario × algorithm (a failed run: its error)."""

    seed: int
    env_options: dict[str, dict[str, Any]]
    """Each algorithm's env options (:data:`mavferry.learners.sb3bench.ENV_OPTIONS` and
    ``--reference``)."""
    results: tuple[dict[str, Any], ...]

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.results if "error" in r]

    def to_json(self) -> dict[str, Any]:
        """``bench sb3 --json``."""
        return {"bench": "sb3", **asdict(self)}


def bench_sb3(
    specs: list[str],
    algos: list[str],
    *,
    steps: int,
    seed: int,
    timeout_s: float,
    reference: str | None,
    say: Callable[[str], None] = lambda line: None,
) -> Sb3Bench:
    """Train SB3 at default settings on every scenario (each a fresh process), roll out the
    deterministic policy, extract its cycle and score it; the specs and ``reference`` are
    checked before the first run."""
    from mavferry.learners.benchrun import scenario_of
    from mavferry.learners.sb3bench import ENV_OPTIONS, check_sb3, run_isolated

    for algo in algos:
        check_sb3(algo)
    if reference not in (None, "search", "tour"):
        raise MavferryError(f"--reference {reference!r}: search or tour")
    extra: dict[str, Any] = {} if reference is None else {"reference": reference}
    for spec in specs:
        try:
            scenario_of(spec)
        except (ValueError, OSError) as exc:
            raise MavferryError(f"bench sb3: {spec!r} is not a scenario ({exc})") from None
    rows: list[dict[str, Any]] = []
    for spec in specs:
        for algo in algos:
            say(f"bench sb3: {algo} on {spec}, {steps} steps ...")
            res = run_isolated(
                algo, spec, steps=steps, seed=seed, timeout_s=timeout_s, env_options=extra
            )
            if "error" in res:
                res = {"scenario": spec, "algo": algo, "steps": steps, "seed": seed, **res}
            rows.append(res)
    opts = {a: {**ENV_OPTIONS[a], **extra} for a in algos}
    return Sb3Bench(seed, opts, tuple(rows))
