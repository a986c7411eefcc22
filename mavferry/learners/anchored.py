"""TD(0) with features anchored on a reference cycle: the seed's learner at 20-80 nodes (issue 12).

The seed's TD(0) (Algorithm 3) is kept as it is — a linear value V(s, w) = w·ψ(s)
(eq. 12), the greedy one-step look-ahead on the model (eq. 7) and the normalised
TD(0) step on the environment's transitions (eq. 8/13), the semi-MDP reward of
eq. 6 — but the features no longer grow as N³ and one weight vector serves every
node. They describe the state *relative to a reference cycle* ρ (the warm start:
:func:`mavferry.planners.baselines.best_cycle` or the TSP tour), at the phase q
of ρ the ferry is in:

    ψ₁(s) = c · Σ_ij waiting_ij g(D_q[i, j])   D_q[i, j]: time from phase q until ρ
                                                delivers a message waiting at i for j
    ψ₂(s) = c · Σ_j aboard_j g(R_q[j])          R_q[j]: time until ρ next reaches j
    ψ₃(s) = Φ_q                                 discounted eq. 6 cost of the messages
                                                not yet generated, flying ρ from q
    ψ₄(s) = 1
    with g(x) = (1 − e^{−βx}) / β and c the reward scale 1 / (F · mean_leg²).

Each message that waits or rides costs −∫₀^{τ} e^{−βt} dt = −g(τ) under eq. 6
until it is delivered, so w = (−1, −1, 1, 0) is *exactly* the value of flying ρ
for ever on the expected-count model: the features can represent V^ρ, and TD(0)
learns the weights from the message-level environment starting there (the warm
start; ``warm=False`` starts from zero). The greedy policy of eq. 7 then asks, at
every step, "which next node k, followed by ρ from k's next phase, costs least?"
— a policy-improvement step over ρ on the model. Its actions are restricted to
the ``candidates`` nearest nodes plus ρ's successors of the current node.

The phase q is read off the state (so the policy stays a function of s): the
visit of the current node in ρ whose times since the last visit of every node
(ρ's ``A`` table) best match the ages the waiting counts imply
(waiting_i / Σ_j λ_ij); a node visited once in ρ has one phase.

β: the features' horizon is the reference lap; with Table I's β = 0.01 1/s and the
~150 s legs of a 6 km network the discount per action is ≈ 0.2 and the
look-ahead's choice is myopic (measured: two-node loops at 20 nodes), so the
anchored learner uses ``anchor_beta`` (default 0.001 1/s, docs/learners.md).
Rewards and discounts of the transitions are eq. 6 and e^{−β t_a} with that β,
computed from the environment's own N₀ and t_a. td0 trains one more learner at each
β of ``more_betas`` and keeps the policy whose route has the lowest exact AD.

Acceptance (policy iteration's, on the exact AD): the policy's route is the result only
if its analytic AD is no worse than ρ's; otherwise the result is ρ, labelled
``how == "reference"`` (:func:`mavferry.learners.common.accept`).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from mavferry.core.io import dumps_json
from mavferry.core.scenario import Scenario
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.model import FerryModel, reward_integral, reward_integrals
from mavferry.learners.common import (
    LearningCurve,
    Progress,
    Reference,
    TrainResult,
    accept,
    scenario_meta,
)
from mavferry.planners.extract import Extraction, Policy, extract_route
from mavferry.timing import adsearch


class AnchoredAgent:
    """V(s, w) = w·ψ(s) on features anchored to the reference cycle ``ref`` (module docstring)."""

    algo = "td0"

    def __init__(
        self,
        model: FerryModel,
        ref: list[int],
        *,
        candidates: int = 10,
        w: np.ndarray | None = None,
        warm: bool = True,
        reference: str | None = None,
    ) -> None:
        if model.multicopter:
            raise ValueError("anchored features are for the constant-velocity model only")
        if not model.beta > 0:
            raise ValueError("anchored features need β > 0 (Φ is a discounted sum)")
        self.model = model
        sc = model.scenario
        n = sc.n
        self.legs = np.asarray(sc.leg_time_s, dtype=float)
        self.rates = sc.rate_matrix
        self.out_rate = self.rates.sum(axis=1)
        self.total_rate = float(self.rates.sum())
        self.beta = model.beta
        self.reward_scale = 1.0 / (self.total_rate * model.mean_leg_s**2)
        self.ref = [int(x) for x in ref]
        self.reference = None if reference is None else Reference(reference, tuple(self.ref))
        """ρ as the route the policy's is held against (:func:`~mavferry.learners.common.accept`;
        ``reference`` names its planner); None: no acceptance test."""
        self.candidates = candidates
        tab = adsearch.tables(self.legs, self.rates, self.ref)
        self.tab = tab
        delivery = tab.R[:, :, None] + tab.R[tab.nxt]  # (m, i, j)
        self.G = self._g(delivery)
        self.Gb = self._g(tab.R)
        self.LG = (self.rates[None] * self.G).sum(axis=(1, 2))
        self.phi = np.array([self._arrivals(q) for q in range(len(self.ref))])
        self.visits = [np.flatnonzero(np.asarray(self.ref) == k) for k in range(n)]
        order = np.argsort(
            np.where(np.eye(n, dtype=bool), np.inf, self.legs), axis=1, kind="stable"
        )
        sets = [set(order[i, : min(candidates, n - 1)].tolist()) for i in range(n)]
        m = len(self.ref)
        for p in range(m):
            sets[self.ref[p]].add(self.ref[(p + 1) % m])
        self.cand = [np.array(sorted(s), dtype=np.intp) for s in sets]
        if w is not None:
            self.w = np.asarray(w, dtype=float)
        else:
            self.w = np.array([-1.0, -1.0, 1.0, 0.0]) if warm else np.zeros(4)

    def _g(self, x: np.ndarray) -> np.ndarray:
        return -np.expm1(-self.beta * x) / self.beta

    def _arrivals(self, q: int) -> float:
        """Φ_q: scaled, discounted eq. 6 cost of future traffic flying ρ from phase q with
        empty buffers (expected counts; stops when the discount is below 1e-6)."""
        n, m = self.model.n, len(self.ref)
        waiting, aboard = np.zeros((n, n)), np.zeros(n)
        disc, total, p = 1.0, 0.0, q
        for _ in range(100_000):
            if disc < 1e-6:
                break
            a, b = self.ref[p], self.ref[(p + 1) % m]
            dur = float(self.legs[a, b])
            n0 = float(waiting.sum() + aboard.sum())
            total -= disc * reward_integral(n0, self.total_rate, dur, self.beta)
            disc *= math.exp(-self.beta * dur)
            waiting += self.rates * dur
            aboard[b] = 0.0
            aboard += waiting[b]
            waiting[b] = 0.0
            p = (p + 1) % m
        return total * self.reward_scale

    # ---- features and values -----------------------------------------------------------
    def phase(self, waiting: np.ndarray, pos: int) -> int:
        """The phase of ρ the state is in (module docstring)."""
        vis = self.visits[pos]
        if len(vis) == 1:
            return int(vis[0])
        ok = self.out_rate > 0
        age = np.where(ok, waiting.sum(axis=1) / np.where(ok, self.out_rate, 1.0), 0.0)
        err = (np.abs(age[None, :] - self.tab.A[vis]) * self.out_rate[None, :]).sum(axis=1)
        return int(vis[int(np.argmin(err))])

    def features(self, waiting: np.ndarray, aboard: np.ndarray, q: int) -> np.ndarray:
        """ψ(s) at phase q."""
        c = self.reward_scale
        return np.array(
            [
                float((waiting * self.G[q]).sum()) * c,
                float(aboard @ self.Gb[q]) * c,
                self.phi[q],
                1.0,
            ]
        )

    def value(self, waiting: np.ndarray, aboard: np.ndarray, pos: int) -> float:
        """V(s, w) = w·ψ(s)."""
        return float(self.w @ self.features(waiting, aboard, self.phase(waiting, pos)))

    def candidate_features(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For the candidates k of ``pos``: (k, scaled eq. 6 reward r_k, discount e^{−β t_k},
        ψ(s'_k)) with s'_k the expected next state at phase "next visit of k in ρ"."""
        c = self.cand[pos]
        t = self.legs[pos, c]
        qs = self.tab.nxt[self.phase(waiting, pos), c]
        n0 = float(waiting.sum() + aboard.sum())
        rew = -reward_integrals(n0, self.total_rate, t, self.beta) * self.reward_scale
        G, Gb = self.G[qs], self.Gb[qs]  # (K, N, N), (K, N)
        # waiting'_k = waiting + t_k λ, row k picked up (moved aboard), aboard'_k[k] = 0
        pick = waiting[c] + t[:, None] * self.rates[c]  # (K, N)
        ks = np.arange(len(c))
        wait_term = (
            np.einsum("ij,kij->k", waiting, G) + t * self.LG[qs] - (pick * G[ks, c, :]).sum(axis=1)
        )
        ab_term = Gb @ aboard - aboard[c] * Gb[ks, c] + (pick * Gb).sum(axis=1)
        psi = np.stack(
            [
                wait_term * self.reward_scale,
                ab_term * self.reward_scale,
                self.phi[qs],
                np.ones(len(c)),
            ],
            axis=1,
        )
        return c, rew, np.exp(-self.beta * t), psi

    def q_values(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> np.ndarray:
        """Eq. 7's r_k + e^{−β t_k} V(s'_k) for the candidates k of ``pos``
        (:meth:`candidate_features`); −inf for every other node."""
        c, rew, disc, psi = self.candidate_features(waiting, aboard, pos)
        out = np.full(self.model.n, -np.inf)
        out[c] = rew + disc * (psi @ self.w)
        return out

    def policy(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> int:
        """Greedy action of eq. 7 among the candidates (ties: lowest index)."""
        return int(np.argmax(self.q_values(waiting, aboard, pos)))

    def extract_policy(self, scenario: Scenario) -> Extraction:
        """The greedy policy's own route (:func:`extract_anchored`)."""
        return extract_anchored(scenario, self.model, self.policy)

    def update(self, f: np.ndarray, target: float, alpha: float) -> float:
        """Eq. 13, normalised: w ← w + α δ ψ / ‖ψ‖²; returns δ."""
        delta = target - float(self.w @ f)
        self.w += alpha * delta * f / float(f @ f)
        return delta

    # ---- persistence -----------------------------------------------------------------------
    def save(self, out_dir: Path, *, config: dict[str, object] | None = None) -> Path:
        """Write ``td0.npz`` (the weights, the reference cycle and the metadata)."""
        path = Path(out_dir) / "td0.npz"
        meta = {
            "algo": "td0",
            "features": "anchored",
            **scenario_meta(self.model.scenario),
            "beta": self.beta,
            "ref": self.ref,
            "reference": None if self.reference is None else self.reference.name,
            "candidates": self.candidates,
            "kinematics": "constant",
            "wait_s": self.model.wait_s,
            "config": config or {},
        }
        np.savez(path, w=self.w, meta=np.array(dumps_json(meta)))
        return path

    @classmethod
    def from_meta(cls, meta: dict[str, Any], w: np.ndarray, scenario: Scenario) -> AnchoredAgent:
        """Rebuild a saved agent (``TD0Agent.load`` dispatches here for anchored files)."""
        model = FerryModel.of(scenario, beta=float(meta["beta"]), wait_s=float(meta["wait_s"]))
        ref = [int(x) for x in meta["ref"]]
        if sorted(set(ref)) != list(range(scenario.n)):
            raise ValueError("the saved reference cycle does not visit every node")
        name = meta.get("reference")
        return cls(
            model, ref, candidates=int(meta["candidates"]), w=w,
            reference=None if name is None else str(name),
        )  # fmt: skip


def extraction_starts(n: int, k: int = 4) -> list[int]:
    """The few start nodes the anchored policy's route is extracted from (evenly spread)."""
    return sorted({i * n // min(k, n) for i in range(min(k, n))})


def extract_anchored(sc: Scenario, model: FerryModel, policy: Policy) -> Extraction:
    """The route of an anchored policy: rollouts from :func:`extraction_starts`, long
    enough for four laps of the longest cycle searched (2N + 2 visits) after a warm-up."""
    n = sc.n
    return extract_route(
        sc, model, policy, starts=extraction_starts(n), steps=max(60, 4 * (2 * n + 2) + 2 * n)
    )


def train_anchored(
    cfg: Any,
    env: FerryEnv,
    ref: Reference,
    *,
    progress: Progress | None = None,
    anchor_s: float = 0.0,
) -> TrainResult:
    """Algorithm 3 with anchored features: ε-greedy episodes on the message-level env, the
    eq. 13 step after every action; rewards and discounts are eq. 6 / e^{−β t_a} at
    ``cfg.anchor_beta`` from the env's N₀ and t_a. ``anchor_s`` (the warm start's search
    time) is counted in ``train_s``.

    The greedy policy is a policy-improvement step over ρ = ``ref``, on a discounted
    criterion that only approximates the AD (the smaller β, the closer). So one learner is
    trained per β in (``cfg.anchor_beta``, ``*cfg.more_betas``), each policy's route is
    evaluated exactly (analytic AD) and the best is kept (a settled cycle before a best
    window, as in :func:`extract_route`); then, as in policy iteration, it is accepted only
    if it is no worse than ρ: otherwise the result is ρ, labelled ``how == "reference"``
    with both ADs (:func:`~mavferry.learners.common.accept`). Every training counts in
    ``train_s`` and ``steps``."""
    sc = env.scenario
    betas = (cfg.anchor_beta, *cfg.more_betas)
    total = cfg.episodes * len(betas)
    t0 = time.perf_counter()
    best: tuple[AnchoredAgent, LearningCurve, Extraction] | None = None
    for k, beta in enumerate(betas):
        agent, curve = _episodes(cfg, env, ref, beta, progress, done=k * cfg.episodes, total=total)
        own = agent.extract_policy(sc)
        if best is None or (not own.settled, own.ad_s) < (not best[2].settled, best[2].ad_s):
            best = (agent, curve, own)
    assert best is not None
    agent, curve, own = best
    extraction = accept(sc, agent.model, own, ref)
    return TrainResult(
        algo="td0",
        scenario=sc,
        agent=agent,
        config=asdict(cfg),
        curve=curve,
        train_s=time.perf_counter() - t0 + anchor_s,
        extraction=extraction,
        steps=total * cfg.max_steps,
    )


def _episodes(
    cfg: Any,
    env: FerryEnv,
    ref: Reference,
    beta: float,
    progress: Progress | None,
    *,
    done: int,
    total: int,
) -> tuple[AnchoredAgent, LearningCurve]:
    """One anchored TD(0) learner at discount β: ``cfg.episodes`` episodes (Algorithm 3,
    the schedule of α and ε restarted, the env reseeded with ``cfg.seed``)."""
    model = FerryModel.of(env.scenario, beta=beta, wait_s=env.model.wait_s)
    agent = AnchoredAgent(
        model, list(ref.indices), candidates=cfg.candidates, warm=cfg.warm, reference=ref.name
    )
    rng = np.random.default_rng(cfg.seed)
    alpha, eps = cfg.alpha, cfg.epsilon
    every = max(1, round(cfg.episodes * cfg.decay_every))
    curve = LearningCurve()
    env.max_steps = cfg.max_steps
    env.reset(seed=cfg.seed)
    for ep in range(cfg.episodes):
        if ep > 0 and ep % every == 0:
            alpha, eps = alpha * cfg.decay, eps * cfg.decay
        env.reset()
        ret, delays = 0.0, []
        for _ in range(cfg.max_steps):
            pos = env.pos
            f = agent.features(env.waiting, env.aboard, agent.phase(env.waiting, pos))
            if rng.random() < eps:
                cand = agent.cand[pos]
                a = int(cand[int(rng.integers(len(cand)))])
            else:
                a = agent.policy(env.waiting, env.aboard, pos)
            n0 = float(env.waiting.sum() + env.aboard.sum())
            _, r_env, _, truncated, info = env.step(a)
            r = model.reward(n0, info["t_a"])
            target = r * agent.reward_scale + model.discount(info["t_a"]) * agent.value(
                env.waiting, env.aboard, env.pos
            )
            agent.update(f, target, alpha)
            ret += r_env
            delays.append((info["delivered"], info["delay_sum_s"]))
            if truncated:
                break
        curve.add(ret, delays, eps)
        if progress is not None:
            progress(done + ep + 1, total, eps, ret)
    return agent, curve
