"""One training run for ``mavferry bench learners``, meant to run in a fresh subprocess.

``python -m mavferry.learners.benchrun ALGO SCENARIO SEED [EPISODES]`` prints one
JSON line: route, analytic AD, how it was extracted (``"reference"`` where the policy's
own route was worse than its reference and the result is the reference route; the
policy's AD and the reference's are in the line too), train wall time, and the
peak RSS of this process (so that each run's peak is its own). SCENARIO is a
bundled name (``network1``), ``random:N:SEED`` (:func:`random_scenario`) or
``KIND:N:SEED`` with KIND ``hot``, ``uniform`` or ``cluster`` (:func:`issue_scenario`,
the scale scenarios of issue 12).
"""

from __future__ import annotations

import resource
import sys

import numpy as np

from mavferry.core.io import dumps_json
from mavferry.core.scenario import Scenario, load_scenario, random_scenario
from mavferry.learners import registry
from mavferry.learners.common import CheckedExtraction
from mavferry.learners.scale_layouts import layout_scenario

#: Scenario kinds of :func:`issue_scenario`.
KINDS = ("hot", "uniform", "cluster")


def issue_scenario(n: int, *, seed: int = 0, kind: str = "hot") -> Scenario:
    """Issue 12's scale scenarios: ``n`` nodes in a 6 km × 6 km square at 20 m/s, every
    ordered pair 0.01 msg/s; ``hot``: three random source nodes at 0.05 msg/s to every
    node; ``uniform``: no hot sources; ``cluster``: as ``hot`` with the nodes in two
    Gaussian clusters (σ = 500 m) 5.7 km apart. Seeded by (seed, n, kind)."""
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r} is not one of {', '.join(KINDS)}")
    span = 6000.0
    rng = np.random.default_rng([seed, n, KINDS.index(kind)])
    if kind == "cluster":
        half = n // 2
        centre = np.array([span / 3, span / 3])
        xy = np.vstack(
            [
                rng.normal(0.0, span / 12, size=(half, 2)) - centre,
                rng.normal(0.0, span / 12, size=(n - half, 2)) + centre,
            ]
        )
    else:
        xy = rng.uniform(-span / 2, span / 2, size=(n, 2))
    rates = np.full((n, n), 0.01)
    if kind != "uniform":
        rates[rng.choice(n, size=min(3, n), replace=False), :] = 0.05
    ids = [f"N{k:02d}" if n <= 100 else f"N{k:03d}" for k in range(n)]
    return layout_scenario(
        f"{kind}{n}-s{seed}", xy, rates, ids, source=f"<issue12 {kind} n={n} seed={seed}>"
    )


def scenario_of(spec: str) -> Scenario:
    """``network1`` → bundled scenario; ``random:20:0`` → ``random_scenario(20, seed=0)``;
    ``hot:50:1`` → ``issue_scenario(50, seed=1, kind="hot")``."""
    kind = spec.split(":")[0]
    if kind == "random":
        _, n, seed = spec.split(":")
        return random_scenario(int(n), seed=int(seed))
    if kind in KINDS:
        _, n, seed = spec.split(":")
        return issue_scenario(int(n), seed=int(seed), kind=kind)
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
    ex = res.extraction
    checked = ex if isinstance(ex, CheckedExtraction) else None
    return {
        "scenario": sc.name,
        "nodes": sc.n,
        "algo": algo,
        "seed": seed,
        "episodes": res.config["episodes"],
        "steps": res.steps,
        "route": list(res.route.nodes),
        "ad_s": res.extraction.ad_s,
        "extraction": ex.how,
        "covers": len(set(res.route.nodes)) == sc.n,
        # the acceptance test (learners.common.accept): the policy's own route and the reference
        "policy_ad_s": None if checked is None else checked.policy_ad_s,
        "policy_extraction": None
        if checked is None or checked.policy is None
        else checked.policy.how,
        "reference": None if checked is None else checked.reference,
        "reference_ad_s": None if checked is None else checked.reference_ad_s,
        "features": res.config.get("features"),
        "beta": res.agent.model.beta,
        "train_s": res.train_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def main(argv: list[str]) -> None:
    algo, spec, seed = argv[0], argv[1], int(argv[2])
    episodes = int(argv[3]) if len(argv) > 3 and argv[3] != "-" else None
    out = run(algo, spec, seed, episodes)
    sys.stdout.write(dumps_json(out) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
