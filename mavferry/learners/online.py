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
from mavferry.planners.multibase import multibase_controller
from mavferry.planners.online import PLAIN_ROLLOUT, RolloutController, rollout_controller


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


#: Names of the features of :func:`rollout_features` (in order).
ROLLOUT_FEATURES: tuple[str, ...] = (
    "bias", "is_base", "leg_over_lap", "waiting_share", "aboard_share", "rate_share",
    "age_over_lap", "first_visit_over_lap",
)  # fmt: skip


def rollout_features(
    belief: Belief,
    candidates: np.ndarray,
    times: np.ndarray,
    base: int,
    lap_s: float,
    last_visit_s: np.ndarray,
) -> np.ndarray:
    """(K, F) dimensionless features of each candidate next node k (:data:`ROLLOUT_FEATURES`):
    whether k is the base cycle's next visit, the leg to k and the time since k was last
    visited (in laps), k's share of the believed waiting messages, of the cargo and of the
    believed generation rate, and the plan's first completion time in laps. Chosen to
    describe where the rollout's model (constant believed rates, believed counts) is likely
    wrong: stale beliefs (age), bursts (rate and waiting shares)."""
    w = belief.waiting.sum(axis=1)
    r = belief.rates.sum(axis=1)
    tot_w, tot_a, tot_r = (
        max(float(w.sum()), 1e-9),
        max(float(belief.aboard.sum()), 1e-9),
        max(float(r.sum()), 1e-9),
    )
    k = candidates
    return np.stack([
        np.ones(len(k)), (k == base).astype(float), times[:, 0] / lap_s, w[k] / tot_w,
        belief.aboard[k] / tot_a, r[k] / tot_r, (belief.time_s - last_visit_s[k]) / lap_s,
        times[:, 0] / lap_s,
    ], axis=1)  # fmt: skip


@dataclass(frozen=True)
class RolloutCorrection:
    """A learned, multiplicative correction of the rollout's scores (issue 26).

    The rollout (:class:`mavferry.planners.online.RolloutController`) predicts the cost
    Ĵ(x, k) = E ∫₀^T N dt of each candidate k under its model; the flown cost differs
    (the rates change within the horizon, the believed counts are wrong). This fits
    y = J_flown / Ĵ − 1 ≈ φ(x, k) · w by ridge regression (:func:`fit_correction`) on
    flights of training scenarios, per knowledge mode, and scores Ĵ (1 + φ · w): the
    rollout's value corrected, never replaced; the controller still keeps the base cycle
    unless a candidate wins by its margin."""

    weights: tuple[float, ...]
    samples: int
    r2: float
    """Share of the variance of y explained on the training data."""
    trust: float = 0.005
    """The correction of a score is at most this share of the smallest rollout cost: it can
    tip a close decision, never override a clear one (a first, unclipped version drove the
    ferry between two nodes and left most messages undelivered)."""

    def __call__(self, features: np.ndarray, costs: np.ndarray) -> np.ndarray:
        """The additive corrections Ĵ · φ · w (the bias, equal for every candidate, left
        out), clipped to ± ``trust`` · min Ĵ."""
        w = np.asarray(self.weights).copy()
        w[0] = 0.0
        cap = self.trust * float(np.min(np.abs(costs)))
        return np.clip(costs * (features @ w), -cap, cap)

    def to_json(self) -> dict[str, object]:
        """Weights by feature name."""
        return {"weights": dict(zip(ROLLOUT_FEATURES, self.weights, strict=True)),
                "samples": self.samples, "r2": self.r2, "trust": self.trust}  # fmt: skip


def fit_correction(
    features: np.ndarray, targets: np.ndarray, ridge: float = 1e-2
) -> RolloutCorrection:
    """Ridge least squares w = (ΦᵀΦ + ρ n I)⁻¹ Φᵀ y (the bias column not penalised)."""
    phi = np.asarray(features, dtype=float)
    y = np.asarray(targets, dtype=float)
    n, f = phi.shape
    pen = ridge * n * np.eye(f)
    pen[0, 0] = 0.0
    w = np.linalg.solve(phi.T @ phi + pen, phi.T @ y)
    resid = y - phi @ w
    var = float(y.var())
    r2 = 1.0 - float(resid.var()) / var if var > 0 else 0.0
    return RolloutCorrection(tuple(float(x) for x in w), int(n), r2)


class CorrectedRollout(RolloutController):
    """The rollout controller with a learned correction of its scores (:class:`RolloutCorrection`):
    score = Ĵ (1 + φ · w) (module docstring of :mod:`mavferry.planners.online` for Ĵ), on
    the plain rollout (:data:`mavferry.planners.online.PLAIN_ROLLOUT`, as it was fitted)."""

    def __init__(self, rollout: RolloutController, correction: RolloutCorrection | None,
                 name: str = "rollout-ls") -> None:  # fmt: skip
        super().__init__(rollout.cycle, rollout.legs, horizon_laps=rollout.horizon_laps,
                         margin=rollout.margin_asked, guard_laps=rollout.guard_laps, name=name,
                         mean_rates=rollout.mean_rates, relax_s=rollout.relax_s,
                         variant=PLAIN_ROLLOUT)  # fmt: skip
        self.correction = correction
        self._visit = np.zeros(0)
        self.last_features = np.zeros((0, len(ROLLOUT_FEATURES)))

    def reset(self, sim: OnlineSim) -> None:
        """As the rollout, and forget the visit times."""
        super().reset(sim)
        self._visit = np.zeros(sim.n)

    def features(
        self, belief: Belief, candidates: np.ndarray, times: np.ndarray, base: int
    ) -> np.ndarray:
        """:func:`rollout_features` of the candidates."""
        if self._visit.size != len(belief.down):
            self._visit = np.zeros(len(belief.down))
        self._visit[belief.pos] = belief.time_s
        return rollout_features(belief, candidates, times, base, self.lap_s, self._visit)

    def adjust(self, belief: Belief, candidates: np.ndarray, costs: np.ndarray, times: np.ndarray,
               base: int) -> np.ndarray:  # fmt: skip
        """Ĵ (1 + φ · w); Ĵ alone without a correction."""
        phi = self.features(belief, candidates, times, base)
        self.last_features = phi
        if self.correction is None:
            return costs
        return costs + self.correction(phi, costs)


@dataclass(frozen=True)
class CorrectionConfig:
    """Training of a :class:`RolloutCorrection` (:func:`train_correction`)."""

    hours: float = 3.0
    """Flight per training scenario (h)."""
    epsilon: float = 0.15
    """Share of decisions flown to a random candidate (so that the data sees deviations)."""
    ridge: float = 1e-2
    seed: int = 0


def train_correction(
    scenarios: list[Scenario],
    knowledge: Knowledge,
    cfg: CorrectionConfig,
    make: Any,
) -> RolloutCorrection:
    """Fly the rollout (``make(scenario)`` → :class:`RolloutController`) on each training
    scenario with ``cfg.epsilon`` random deviations, record for every decision the chosen
    candidate's features φ and predicted cost Ĵ, and the flown ∫ N dt over the same horizon
    T from that decision (exact per leg, :attr:`mavferry.dtn.online.StepInfo.accrued` with
    β = 0; the horizon's last leg pro rata), then fit y = flown / Ĵ − 1 on φ
    (:func:`fit_correction`). Decisions whose horizon runs past the flight are dropped."""
    rng = np.random.default_rng([cfg.seed, 2626])
    feats: list[np.ndarray] = []
    ys: list[float] = []
    for k, sc in enumerate(scenarios):
        ctl = CorrectedRollout(make(sc), None)
        sim = OnlineSim(sc, horizon_s=3600.0 * cfg.hours, knowledge=knowledge, drain_s=0.0,
                        seed=cfg.seed + 5000 + k, warmup_s=0.0, beta=0.0)  # fmt: skip
        ctl.reset(sim)
        t_at = [0.0]
        cum = [0.0]
        rec: list[tuple[float, np.ndarray, float]] = []
        while not sim.done:
            b = sim.belief()
            explore = None
            if rng.random() < cfg.epsilon:
                explore = int(rng.integers(0, max(1, int((~b.down).sum()))))
            a = ctl.decide(b, explore=explore)
            assert ctl.last is not None
            _, costs, _, _, best = ctl.last
            rec.append((b.time_s, ctl.last_features[best], float(costs[best])))
            info = sim.step(a)
            t_at.append(sim.t)
            cum.append(cum[-1] + info.accrued)
        t_arr, c_arr = np.asarray(t_at), np.asarray(cum)
        for t0, phi, pred in rec:
            t1 = t0 + ctl.horizon_s
            if t1 > t_arr[-1] or pred <= 0:
                continue
            flown = float(np.interp(t1, t_arr, c_arr) - np.interp(t0, t_arr, c_arr))
            feats.append(phi)
            ys.append(flown / pred - 1.0)
    if not ys:
        raise ValueError("no decision with a full horizon in the training flights (more hours)")
    return fit_correction(np.stack(feats), np.asarray(ys), cfg.ridge)


#: The parameters :func:`search_rollout_policy` chooses among (issue 26).
ESTIMATOR_CHOICES: tuple[str, ...] = ("gamma", "onoff")


@dataclass(frozen=True)
class RolloutParams:
    """A point of the rollout's policy class (:class:`mavferry.planners.online.RolloutController`):
    the cost to delivery past the horizon (``complete_laps`` laps of drain; 0: the truncated
    ∫₀^T N dt), the lookahead (1 or 2 steps) and the belief's estimator (``gamma`` or
    ``onoff``, :class:`mavferry.dtn.online.Knowledge`; ignored under ``full``)."""

    complete_laps: float = 0.0
    lookahead: int = 1
    estimator: str = "gamma"
    margin: float | None = None
    """The deviation margin; None: the mode's default
    (:data:`mavferry.planners.online.ROLLOUT_MARGINS`)."""
    expand: int = 4
    """Two steps: how many of the cheapest first moves get a second step."""
    skip: bool = False
    """A second base, the cycle skipping the nodes believed idle
    (:class:`mavferry.planners.multibase.MultiBaseRollout`)."""
    guard_laps: float = 1.5
    """The starvation guard (:class:`mavferry.planners.online.RolloutController`)."""

    def __post_init__(self) -> None:
        if self.expand < 1:
            raise ValueError(f"bad rollout parameters {self}")
        if self.estimator not in ESTIMATOR_CHOICES or self.lookahead not in (1, 2):
            raise ValueError(f"bad rollout parameters {self}")
        if not (self.complete_laps >= 0 and self.guard_laps >= 1) or (
            self.margin is not None and not self.margin >= 0
        ):
            raise ValueError(f"bad rollout parameters {self}")

    @property
    def label(self) -> str:
        """Short name, e.g. ``c1.5-L2-onoff`` (``-m0.005`` when the margin is set, ``-e8``
        when two steps expand other than 4 first moves, ``-skip`` with the skipping base,
        ``-g4`` with a guard other than 1.5 laps)."""
        m = "" if self.margin is None else f"-m{self.margin:g}"
        e = f"-e{self.expand}" if self.lookahead == 2 and self.expand != 4 else ""
        g = "" if self.guard_laps == 1.5 else f"-g{self.guard_laps:g}"
        return f"c{self.complete_laps:g}-L{self.lookahead}-{self.estimator}{m}{e}{'-skip' * self.skip}{g}"

    def controller_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`mavferry.planners.online.rollout_controller`."""
        return {
            "complete_laps": self.complete_laps,
            "lookahead": self.lookahead,
            "estimator": self.estimator,
            "margin": self.margin,
            "expand": self.expand,
            "guard_laps": self.guard_laps,
        }

    def controller(self, scenario: Scenario, route: Any = None, **kw: Any) -> RolloutController:
        """The rollout of these parameters on ``scenario`` (``kw``: more constructor fields)."""
        build = multibase_controller if self.skip else rollout_controller
        return build(scenario, route, **self.controller_kwargs(), **kw)


#: The grid searched by default: the plain rollout first (the guard's reference); the
#: margin either the mode's default or 0.005 (between the defaults 0.002 and 0.01).
ROLLOUT_GRID: tuple[RolloutParams, ...] = tuple(
    RolloutParams(c, la, e, m)
    for m in (None, 0.005)
    for e in ESTIMATOR_CHOICES
    for c in (0.0, 1.5)
    for la in (1, 2)
)


@dataclass(frozen=True)
class PolicySearch:
    """What :func:`search_rollout_policy` learned for one knowledge mode."""

    params: RolloutParams
    """The parameters flown: the training's best if the guard accepted it, else the plain rollout."""
    best: RolloutParams
    train_median: dict[str, float]
    """Median ratio to the fixed cycle on the training networks, per grid point (label)."""
    validation: dict[str, float]
    """Median ratio on the validation networks: ``plain`` and ``best``."""
    accepted: bool

    def to_json(self) -> dict[str, object]:
        """Every field (parameters by label)."""
        return {"params": self.params.label, "best": self.best.label,
                "train_median": self.train_median, "validation": self.validation,
                "accepted": self.accepted}  # fmt: skip


def search_rollout_policy(
    grid: tuple[RolloutParams, ...],
    train_ratios: Any,
    validate_ratios: Any,
) -> PolicySearch:
    """Direct policy search over ``grid`` (its first point is the plain rollout): the point
    with the lowest median of ``train_ratios(params)`` (ratios to the fixed cycle on the
    training networks), kept only if its median on the validation networks
    (``validate_ratios``, networks the search never saw) is below the plain rollout's — the
    guard: a learned choice that does not beat the rollout where it was not fitted is not
    used. Ties go to the earlier grid point (the simpler one)."""
    if not grid:
        raise ValueError("an empty grid")
    med = {p.label: float(np.median(train_ratios(p))) for p in grid}
    best = min(grid, key=lambda p: med[p.label])
    plain = float(np.median(validate_ratios(grid[0])))
    val = plain if best == grid[0] else float(np.median(validate_ratios(best)))
    accepted = best != grid[0] and val < plain
    return PolicySearch(
        params=best if accepted else grid[0], best=best, train_median=med,
        validation={"plain": plain, "best": val}, accepted=accepted,
    )  # fmt: skip


__all__ = [
    "ESTIMATOR_CHOICES",
    "ROLLOUT_FEATURES",
    "ROLLOUT_GRID",
    "CorrectedRollout",
    "CorrectionConfig",
    "OnlineTD0Config",
    "PolicyController",
    "PolicySearch",
    "RolloutCorrection",
    "RolloutParams",
    "fit_correction",
    "rollout_features",
    "search_rollout_policy",
    "train_correction",
    "train_online",
]
