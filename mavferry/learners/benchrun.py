"""One training run for ``mavferry bench learners``, meant to run in a fresh subprocess.

``python -m mavferry.learners.benchrun ALGO SCENARIO SEED [EPISODES]`` prints one
JSON line: route, analytic AD, how it was extracted, train wall time, and the
peak RSS of this process (so that each run's peak is its own). SCENARIO is a
bundled name (``network1``) or ``random:N:SEED``.
"""

from __future__ import annotations

import resource
import sys

from mavferry.core.io import dumps_json
from mavferry.core.scenario import Scenario, load_scenario, random_scenario
from mavferry.learners import registry


def scenario_of(spec: str) -> Scenario:
    """``network1`` → bundled scenario; ``random:20:0`` → ``random_scenario(20, seed=0)``."""
    if spec.startswith("random:"):
        _, n, seed = spec.split(":")
        return random_scenario(int(n), seed=int(seed))
    from mavferry.core.io import bundled_scenario

    return load_scenario(bundled_scenario(spec))


def run(algo: str, spec: str, seed: int, episodes: int | None) -> dict[str, object]:
    """Train with the algo's defaults (``episodes`` overrides) and summarise the run."""
    sc = scenario_of(spec)
    kw: dict[str, object] = {"seed": seed}
    if episodes is not None:
        kw["episodes"] = episodes
    learner = registry.get(algo)
    res = learner.train(learner.config_cls(**kw), sc)
    return {
        "scenario": sc.name,
        "nodes": sc.n,
        "algo": algo,
        "seed": seed,
        "episodes": res.config["episodes"],
        "steps": res.steps,
        "route": list(res.route.nodes),
        "ad_s": res.extraction.ad_s,
        "extraction": res.extraction.how,
        "train_s": res.train_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def main(argv: list[str]) -> None:
    """Entry point of the worker process."""
    algo, spec, seed = argv[0], argv[1], int(argv[2])
    episodes = int(argv[3]) if len(argv) > 3 and argv[3] != "-" else None
    out = run(algo, spec, seed, episodes)
    sys.stdout.write(dumps_json(out) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
