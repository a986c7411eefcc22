"""Learned state-feedback controllers for the online ferry (:mod:`mavferry.dtn.online`).

:class:`PolicyController` flies a trained agent (td0, dqn: anything with the
:class:`mavferry.learners.common.Agent` interface) as a state-feedback policy: at every
node it asks the agent for the next node on the state the ferry *believes* (believed
buffers, exact cargo, position), never the true one. Nodes believed down are masked
when the agent exposes its action values (``q_values``); otherwise a down choice is
replaced by the agent's best live node on a belief where the down nodes look empty.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavferry.core.scenario import Scenario
from mavferry.dtn.online import Belief, Knowledge, OnlineSim
from mavferry.learners.td0 import TD0Agent


class PolicyController:
    """A trained agent deciding at every node on the believed state (module docstring).

    ``max_gap_s`` is a starvation guard: a live node with cargo aboard for it (or messages
    believed waiting there) that the ferry has not visited for ``max_gap_s`` is visited
    next, the longest-unvisited first. A linear value trained on mean rates can, far out of
    its training states (a burst at one node, silence elsewhere), shuttle between two nodes
    for an hour; the guard bounds that (docs/adaptive.md). None: no guard.
    """

    def __init__(
        self, agent: Any, name: str | None = None, *, max_gap_s: float | None = None
    ) -> None:
        self.agent = agent
        self.name = name or str(getattr(agent, "algo", "policy"))
        self.max_gap_s = max_gap_s
        self._last = np.zeros(0)

    def reset(self, sim: OnlineSim) -> None:
        """Forget the visit times (the flight starts at t = 0)."""
        self._last = np.zeros(sim.n)

    def decide(self, belief: Belief) -> int:
        """argmax of the agent's action values over the nodes believed up (wait if none),
        unless the starvation guard picks a node."""
        pos, down = belief.pos, belief.down
        if self._last.size != len(down):
            self._last = np.zeros(len(down))
        self._last[pos] = belief.time_s
        live = ~down
        live[pos] = False
        if not live.any():
            return pos
        if self.max_gap_s is not None:
            age = belief.time_s - self._last
            due = (
                live
                & (age > self.max_gap_s)
                & ((belief.aboard > 0) | (belief.waiting.sum(axis=1) >= 1.0))
            )
            if due.any():
                return int(np.argmax(np.where(due, age, -np.inf)))
        q_values = getattr(self.agent, "q_values", None)
        if q_values is not None:
            q = np.array(q_values(belief.waiting, belief.aboard, pos, belief.prev), dtype=float)
            q[~live] = -np.inf
            return int(np.argmax(q))
        a = int(self.agent.policy(belief.waiting, belief.aboard, pos, belief.prev))
        if live[a]:
            return a
        return int(np.flatnonzero(live)[0])


@dataclass(frozen=True)
class OnlineTD0Config:
    """Fine-tuning of a TD(0) agent on the online simulator (:func:`train_online`)."""

    episodes: int = 20
    """Flights of ``episode_s`` each, on traffic drawn with seeds ``seed + 1000 + k``."""
    episode_s: float = 3600.0
    alpha: float = 0.05
    """Step size of eq. 13 (‖φ‖²-normalised), halved at 50 % and 75 % of the episodes."""
    epsilon: float = 0.1
    """ε-greedy exploration over the nodes believed up."""
    max_gap_s: float | None = None
    """The starvation guard of the policy flown while training (:class:`PolicyController`)."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.episodes < 0 or not self.episode_s > 0:
            raise ValueError("episodes must be >= 0 and episode_s > 0")
        if not 0 < self.alpha <= 1 or not 0 <= self.epsilon <= 1:
            raise ValueError("need 0 < alpha <= 1 and 0 <= epsilon <= 1")


def train_online(
    agent: TD0Agent, scenario: Scenario, knowledge: Knowledge, cfg: OnlineTD0Config
) -> TD0Agent:
    """TD(0) (seed eq. 8/13) on the traffic model and with the knowledge the policy will fly
    with: the state is the *believed* one, the reward the true eq. 6 cost of each action
    (:attr:`mavferry.dtn.online.StepInfo.accrued`, exact on the message arrivals)::

        δ = −ρ ∫ N e^{-βt} dt + e^{-β t_a} V(b') − V(b),   w ← w + α δ φ(b) / ‖φ(b)‖²

    ``agent`` (e.g. trained by :func:`mavferry.learners.td0.train` on the mean rates) is
    updated in place and returned."""
    rng = np.random.default_rng([cfg.seed, 1818])
    model = agent.model
    ctl = PolicyController(agent, max_gap_s=cfg.max_gap_s)
    for ep in range(cfg.episodes):
        alpha = cfg.alpha * (0.5 if ep >= cfg.episodes // 2 else 1.0)
        alpha *= 0.5 if ep >= (3 * cfg.episodes) // 4 else 1.0
        sim = OnlineSim(scenario, horizon_s=cfg.episode_s, knowledge=knowledge, drain_s=0.0,
                        seed=cfg.seed + 1000 + ep, warmup_s=0.0, beta=model.beta)  # fmt: skip
        b = sim.belief()
        while not sim.done:
            live = np.flatnonzero(~b.down & (np.arange(sim.n) != b.pos))
            explore = live.size > 0 and rng.random() < cfg.epsilon
            a = int(rng.choice(live)) if explore else ctl.decide(b)
            c = agent.counts(b.waiting, b.aboard)
            pos, prev = b.pos, b.prev
            info = sim.step(a)
            b = sim.belief()
            if ctl.max_gap_s is not None:  # the guard's clock sees exploratory moves too
                ctl._last[b.pos] = b.time_s
            v_next = agent.value(agent.counts(b.waiting, b.aboard), b.pos, b.prev)
            target = -info.accrued * agent.reward_scale + model.discount(info.duration_s) * v_next
            agent.update(c, pos, target, alpha, prev)
    return agent


__all__ = ["OnlineTD0Config", "PolicyController", "train_online"]
