"""Env wrappers for off-the-shelf RL: scaled rewards, no wait action."""

from __future__ import annotations

import numpy as np
import pytest

from mavferry.dtn.env import FerryEnv
from mavferry.dtn.wrappers import NoWait, ScaledReward
from mavferry.learners.benchrun import scenario_of


def test_scaled_reward_is_eq6_times_the_learners_scale() -> None:
    sc = scenario_of("network1")
    raw, scaled = FerryEnv(sc), ScaledReward(FerryEnv(sc))
    raw.reset(seed=3)
    scaled.reset(seed=3)
    model = raw.model
    scale = 1.0 / (sc.total_rate * model.mean_leg_s**2)
    for a in (1, 2, 3, 0, 2):
        _, r, _, _, _ = raw.step(a)
        _, s, _, _, info = scaled.step(a)
        assert info["raw_reward"] == r and s == pytest.approx(r * scale)
    assert scaled.scale == pytest.approx(scale)


def test_no_wait_never_stays_and_covers_every_other_node() -> None:
    env = NoWait(FerryEnv(scenario_of("network2")))
    env.reset(seed=0)
    n = env.unwrapped.scenario.n  # type: ignore[attr-defined]
    assert env.action_space.n == n - 1 and env.action_masks().all()
    for a in range(20):
        pos = env.unwrapped.pos  # type: ignore[attr-defined]
        targets = {int(env.action(k)) for k in range(n - 1)}
        assert targets == set(range(n)) - {pos}
        _, _, _, _, info = env.step(a % (n - 1))
        assert not info["waited"]
    with pytest.raises(ValueError):
        env.action(n - 1)


def test_wrappers_refuse_other_envs() -> None:
    import gymnasium as gym

    with pytest.raises(TypeError):
        ScaledReward(gym.make("CartPole-v1"))
    assert np.isfinite(ScaledReward(FerryEnv(scenario_of("network1"))).scale)


def test_scaled_reward_refuses_an_env_that_already_scales() -> None:
    sc = scenario_of("network1")
    with pytest.raises(ValueError, match="scale it twice"):
        ScaledReward(FerryEnv(sc, reward_scale="auto"))
    with pytest.raises(ValueError, match="scale it twice"):
        ScaledReward(FerryEnv(sc, reward_rate=True))
