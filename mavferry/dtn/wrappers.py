"""Wrappers that give off-the-shelf RL what mavferry's own learners use (issue 12, item 4).

``FerryEnv``'s raw eq. 6 rewards run from about −2,000 per action on network1 to
about −10⁷ at 20 nodes, and its masked "wait" action is always allowed (a
learner without action masks can take it for ever). Our learners scale rewards
by 1 / (F · mean_leg²) and never take the masked action; these wrappers offer
the same to any Gymnasium learner:

- :class:`ScaledReward`: reward × ``scale`` (default 1 / (F · mean_leg²), the
  learners' ``reward_scale``); ``info["raw_reward"]`` keeps eq. 6's value.
- :class:`NoWait`: ``Discrete(N − 1)`` relative actions, action a = "fly to the
  (a+1)-th node after the current one in scenario order", so staying is not an
  action at all; ``action_masks()`` is all True (for MaskablePPO).

The observation is already scaled by :class:`mavferry.dtn.model.FerryModel`.
The same is offered as options of the env itself (``FerryEnv(...,
reward_scale="auto", wait_action=False, obs_clip=...)``, so that
``gym.make("mavferry/Ferry-v0", ...)`` alone is enough); what MaskablePPO and
SB3's DQN learn with them is measured in docs/learners.md ("Off-the-shelf RL:
SB3", ``mavferry bench sb3``).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mavferry.dtn.env import FerryEnv


def _ferry(env: gym.Env[Any, Any]) -> FerryEnv:
    base = env.unwrapped
    if not isinstance(base, FerryEnv):
        raise TypeError(f"{type(base).__name__} is not a FerryEnv")
    return base


class ScaledReward(gym.RewardWrapper[np.ndarray, np.int64]):
    """Multiply eq. 6's reward by ``scale`` (default 1 / (F · mean_leg²))."""

    def __init__(self, env: gym.Env[np.ndarray, np.int64], scale: float | None = None) -> None:
        super().__init__(env)
        ferry = _ferry(env)
        if ferry.reward_scale != 1.0 or ferry.reward_rate:
            raise ValueError(
                "the env already scales its reward (reward_scale / reward_rate): "
                "ScaledReward would scale it twice"
            )
        model = ferry.model
        self.scale = scale or 1.0 / (model.scenario.total_rate * model.mean_leg_s**2)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step, scale the reward, keep the raw one in ``info["raw_reward"]``."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        info.setdefault("raw_reward", reward)
        return obs, self.reward(float(reward)), terminated, truncated, info

    def reward(self, reward: SupportsFloat) -> float:
        """``reward · scale``."""
        return float(reward) * self.scale


class NoWait(gym.ActionWrapper[np.ndarray, np.int64, np.int64]):
    """Relative actions without the wait: a ∈ [0, N−1) flies to node (pos + 1 + a) mod N."""

    def __init__(self, env: gym.Env[np.ndarray, np.int64]) -> None:
        super().__init__(env)
        ferry = _ferry(env)
        if not ferry.wait_action:
            raise ValueError("the env was built with wait_action=False: it has no wait to remove")
        self.action_space = spaces.Discrete(ferry.scenario.n - 1)

    def action(self, action: Any) -> np.int64:
        """The node index the relative ``action`` names."""
        a = int(action)
        ferry = _ferry(self.env)
        if not 0 <= a < ferry.scenario.n - 1:
            raise ValueError(f"action {a} is outside Discrete({ferry.scenario.n - 1})")
        return np.int64((ferry.pos + 1 + a) % ferry.scenario.n)

    def action_masks(self) -> np.ndarray:
        """Every relative action is valid."""
        return np.ones(_ferry(self.env).scenario.n - 1, dtype=bool)


__all__ = ["NoWait", "ScaledReward"]
