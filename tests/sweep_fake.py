"""A test-only pseudo-algorithm for the sweep tests: a baseline planner behind the
learners' API (frozen config dataclass + ``train(cfg, scenario)``), which can be told
to raise or to kill its worker at a given seed. Never registered outside tests."""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from typing import Literal

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.planners import baselines


@dataclass(frozen=True)
class FakeConfig:
    episodes: int = 10
    planner: Literal["tsp", "round_robin", "greedy", "partial"] = "tsp"
    """``partial``: a route that misses the last node (infinite AD)."""
    scale: float | None = None
    fail_seed: int = -1
    die_seed: int = -1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError("episodes must be >= 1")


@dataclass
class FakeResult:
    route: Route
    train_s: float
    config: dict


def train(cfg: FakeConfig, scenario: Scenario) -> FakeResult:
    t0 = time.perf_counter()
    if cfg.seed == cfg.fail_seed:
        raise RuntimeError(f"planted failure at seed {cfg.seed}")
    if cfg.seed == cfg.die_seed:
        os._exit(3)
    if cfg.planner == "partial":
        route = Route(scenario.ids[:-1])
    else:
        route = getattr(baselines, cfg.planner)(scenario)
    return FakeResult(route, time.perf_counter() - t0, asdict(cfg))
