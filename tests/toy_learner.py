"""A test-only learner, written the way CONTRIBUTING.md says a learner is added: this one
module plus one line in ``LEARNERS`` (tests/test_registry.py adds that line at interpreter
start). It "learns" nothing: its greedy policy flies round robin. Never registered outside
tests."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mavferry.core.io import dumps_json
from mavferry.core.scenario import Scenario
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.model import FerryModel
from mavferry.learners.common import (
    LearningCurve,
    Progress,
    TrainResult,
    check_scenario_meta,
    model_from_meta,
    scenario_meta,
)
from mavferry.planners.extract import extract_route


@dataclass(frozen=True)
class ToyConfig:
    episodes: int = 2
    """Episodes of the round-robin policy (for a learning curve)."""
    max_steps: int = 50
    """Steps per episode."""
    beta: float = 0.01
    """Discount rate of the reward (eq. 6)."""
    seed: int = 0
    """Seed of the environment."""


class ToyAgent:
    def __init__(self, model: FerryModel) -> None:
        self.model = model

    def policy(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> int:
        return (pos + 1) % self.model.n

    def save(self, out_dir: Path) -> Path:
        path = Path(out_dir) / "toy.json"
        meta = {
            "algo": "toy",
            **scenario_meta(self.model.scenario),
            "beta": self.model.beta,
            "kinematics": self.model.kinematics,
            "wait_s": self.model.wait_s,
        }
        path.write_text(dumps_json(meta))
        return path

    @classmethod
    def load(cls, path: Path, scenario: Scenario) -> ToyAgent:
        meta = json.loads(Path(path).read_text())
        check_scenario_meta(meta, Path(path), "toy", scenario)
        return cls(model_from_meta(meta, scenario))


def train(
    cfg: ToyConfig, env_or_scenario: FerryEnv | Scenario, *, progress: Progress | None = None
) -> TrainResult:
    env = (
        env_or_scenario
        if isinstance(env_or_scenario, FerryEnv)
        else FerryEnv(env_or_scenario, beta=cfg.beta, max_steps=cfg.max_steps)
    )
    agent = ToyAgent(env.model)
    curve = LearningCurve()
    t0 = time.perf_counter()
    env.reset(seed=cfg.seed)
    for ep in range(cfg.episodes):
        env.reset()
        ret, delays = 0.0, []
        for _ in range(cfg.max_steps):
            _, r, _, truncated, info = env.step(agent.policy(env.waiting, env.aboard, env.pos))
            ret += r
            delays.append((info["delivered"], info["delay_sum_s"]))
            if truncated:
                break
        curve.add(ret, delays, 0.0)
        if progress is not None:
            progress(ep + 1, cfg.episodes, 0.0, ret)
    return TrainResult(
        algo="toy",
        scenario=env.model.scenario,
        agent=agent,
        config=asdict(cfg),
        curve=curve,
        train_s=time.perf_counter() - t0,
        extraction=extract_route(env.model.scenario, env.model, agent.policy),
        steps=cfg.episodes * cfg.max_steps,
    )
