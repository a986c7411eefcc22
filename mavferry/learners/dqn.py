"""Deep Q-Learning with experience replay (the seed's Algorithm 2, eq. 9-10, 14), CleanRL style.

The only module of mavferry that imports torch (the CLI imports it for
``--algo dqn`` alone). A Q-network maps the scaled observation of
:meth:`FerryModel.observe` to one Q-value per next node; the target of a
transition (s, a, r, t_a, s') is the semi-MDP Bellman target (eq. 14 with
γ = e^{-β t_a})::

    y = r · reward_scale + e^{-β t_a} · max_{a' ≠ pos(s')} Q'(s', a')

summed over ``n_step`` actions by default (``G = r₀ + γ₀ r₁ + …`` bootstrapped
with Π γ: without it the 20-node DQN collapses onto two nodes, see
docs/learners.md), with Q' a target network copied from Q every ``target_sync`` steps, the
current node masked in the max and in the ε-greedy choice, a Huber loss, Adam
and gradient-norm clipping. Episodes never terminate (``done`` is always false:
truncation at ``max_steps`` is not an end of the world, so we bootstrap).

Why the seed's DQN collapsed onto one action (seed IV-C) and why this one
cannot: its action durations became infinite, so e^{-βt} → 0 and every
Q-value → 0, and the argmax fell on action 0. Here t_a is the finite leg time
from the scenario (the masked action is never chosen), observations are O(1)
and rewards are divided by F · mean_leg² so the targets are O(1) too.
``tests/test_dqn.py`` checks that the trained policy visits every node.

Under the multicopter step durations (``FerryEnv(..., kinematics="multicopter")``,
issue 7) the observation carries a one-hot of the previous node (the corner
cost of the next step depends on it) and the saved model records the
kinematics and profile, so ``load`` rebuilds the same model.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from mavferry.core.io import dumps_json
from mavferry.core.scenario import Scenario
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.model import FerryModel
from mavferry.learners.common import (
    LearningCurve,
    Progress,
    Reference,
    TrainResult,
    check_scenario_meta,
    learned_extraction,
    model_from_meta,
    reference_of,
    scenario_meta,
)
from mavferry.planners.extract import Extraction

#: ``features="auto"``: observation features up to this many nodes, anchored ones beyond.
AUTO_OBSERVATION_MAX_NODES = 12


@dataclass(frozen=True)
class DQNConfig:
    """Hyperparameters of :func:`train` (seed Table I where it gives one)."""

    episodes: int | None = None
    """Training episodes (Table I: 10,000 × 50,000 steps, far beyond the time target); None:
    100 (observation features), 20 (anchored)."""
    max_steps: int = 200
    """Actions per episode."""
    batch_size: int = 200
    """Minibatch size (Table I: 200)."""
    lr: float = 1e-3
    """Adam step size (Table I: 0.01, which makes the Q-values oscillate here)."""
    epsilon_start: float = 1.0
    """Initial exploration rate (seed II-B: 1)."""
    epsilon_end: float = 0.02
    """Final exploration rate."""
    exploration_fraction: float = 0.5
    """Fraction of the training steps over which ε decays linearly."""
    beta: float = 0.01
    """Reward decay β (1/s): eq. 6 and the discount e^{-β t_a} (Table I: 0.01)."""
    buffer_size: int = 50_000
    """Replay memory capacity (transitions)."""
    learning_starts: int = 1_000
    """Steps of experience before the first update."""
    train_every: int = 1
    """Environment steps per gradient update."""
    target_sync: int = 500
    """C: steps between copies of Q into the target network Q'."""
    hidden: int = 128
    """Width of the two hidden layers."""
    grad_clip: float = 10.0
    """Max gradient norm."""
    double: bool = False
    """Double DQN: pick a' with Q, evaluate it with Q'."""
    dueling: bool = False
    """Dueling head: Q = V + A − mean A."""
    n_step: int = 5
    """n-step returns (1: the one-step target of Algorithm 2; 5 by default, docs/learners.md)."""
    reward_scale: float | None = None
    """Rewards are multiplied by this; None: 1 / (F · mean_leg²)."""
    device: str = "auto"
    """``auto`` (CUDA when present), ``cpu`` or ``cuda``."""
    features: Literal["auto", "observation", "anchored"] = "auto"
    """``observation``: the network reads the N²+2N observation and outputs N Q-values;
    ``anchored`` (issue 12): one shared network scores each candidate next node from six
    features (the anchored ψ of its expected next state, its eq. 6 reward and discount,
    :mod:`mavferry.learners.anchored`); ``auto`` (default): observation up to 12 nodes,
    anchored beyond (constant-velocity timing)."""
    anchor: Literal["best-cycle", "tsp"] = "best-cycle"
    """Anchored: the reference cycle ρ, as in :class:`~mavferry.learners.td0.TD0Config`
    (its search time counts in ``train_s``)."""
    anchor_beta: float = 0.001
    """Anchored: β (1/s) of eq. 6 and of the discount (docs/learners.md)."""
    candidates: int = 10
    """Anchored: actions are the reference's successors plus this many nearest nodes."""
    warm: bool = True
    """Anchored: Q(s, k) = r_k + γ_k (w₀·ψ(s'_k) + f(φ)) with w₀ = (−1, −1, 1, 0), the exact
    value of the reference, and the network f's last layer zero at the start."""
    seed: int = 0

    def __post_init__(self) -> None:
        if (self.episodes is not None and self.episodes < 1) or self.max_steps < 1:
            raise ValueError("episodes and max_steps must be >= 1")
        if self.batch_size < 1:
            raise ValueError("batch_size must be >= 1")
        if not 0 <= self.epsilon_end <= self.epsilon_start <= 1:
            raise ValueError("need 0 <= epsilon_end <= epsilon_start <= 1")
        if self.features not in ("auto", "observation", "anchored"):
            raise ValueError(f"features {self.features!r}: auto, observation or anchored")
        if self.anchor not in ("best-cycle", "tsp") or self.anchor_beta <= 0 or self.candidates < 1:
            raise ValueError("need anchor best-cycle|tsp, anchor_beta > 0, candidates >= 1")

    def resolved(self, n: int, *, multicopter: bool = False) -> DQNConfig:
        """This config with ``features`` and ``episodes`` made explicit for an N-node network."""
        feats = self.features
        if feats == "auto":
            feats = (
                "anchored" if n > AUTO_OBSERVATION_MAX_NODES and not multicopter else "observation"
            )
        return replace(
            self, features=feats, episodes=self.episodes or (20 if feats == "anchored" else 100)
        )


class DuelingHead(nn.Module):
    """Q(s, a) = V(s) + A(s, a) − mean_a A(s, a) (Wang et al. 2016)."""

    def __init__(self, hidden: int, n_actions: int) -> None:
        super().__init__()
        self.value = nn.Linear(hidden, 1)
        self.advantage = nn.Linear(hidden, n_actions)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Combine the two streams."""
        adv = self.advantage(x)
        return self.value(x) + adv - adv.mean(dim=-1, keepdim=True)


def q_network(obs_size: int, n_actions: int, hidden: int, *, dueling: bool = False) -> nn.Module:
    """Two hidden ReLU layers and a linear (or dueling) head (seed III-B: one hidden layer)."""
    head: nn.Module = DuelingHead(hidden, n_actions) if dueling else nn.Linear(hidden, n_actions)
    return nn.Sequential(
        nn.Linear(obs_size, hidden),
        nn.ReLU(),
        nn.Linear(hidden, hidden),
        nn.ReLU(),
        head,
    )


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class DQNAgent:
    """A Q-network and its greedy masked policy on count states."""

    algo = "dqn"

    def __init__(
        self,
        model: FerryModel,
        net: nn.Module,
        *,
        hidden: int,
        device: torch.device,
        dueling: bool = False,
        reference: Reference | None = None,
    ) -> None:
        self.model = model
        self.net = net
        self.hidden = hidden
        self.device = device
        self.dueling = dueling
        self.reference = reference
        """The route the policy's is held against (the TSP tour after :func:`train`,
        :func:`~mavferry.learners.common.accept`); None: no acceptance test."""

    def q_values(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> np.ndarray:
        """Q(s, ·) with the current node at -inf (``prev``: multicopter only)."""
        obs = torch.as_tensor(self.model.observe(waiting, aboard, pos, prev), device=self.device)
        with torch.no_grad():
            q = self.net(obs[None])[0].double().cpu().numpy()
        q[pos] = -np.inf
        return q

    def policy(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> int:
        """Greedy masked action."""
        return int(np.argmax(self.q_values(waiting, aboard, pos, prev)))

    def save(self, out_dir: Path) -> Path:
        """``dqn.pt`` (the state_dict) and ``dqn.json`` (what is needed to rebuild the net)."""
        out_dir = Path(out_dir)
        path = out_dir / "dqn.pt"
        torch.save({k: v.cpu() for k, v in self.net.state_dict().items()}, path)
        meta = {
            "algo": "dqn",
            **scenario_meta(self.model.scenario),
            "beta": self.model.beta,
            "hidden": self.hidden,
            "dueling": self.dueling,
            "kinematics": self.model.kinematics,
            "profile": None if self.model.profile is None else asdict(self.model.profile),
            "wait_s": self.model.wait_s,
            "reference": None if self.reference is None else self.reference.as_dict(),
        }
        (out_dir / "dqn.json").write_text(dumps_json(meta, indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: Path, scenario: Scenario, *, device: str = "auto") -> DQNAgent:
        """Rebuild from ``dqn.pt`` + ``dqn.json`` (ValueError when they do not fit ``scenario``)."""
        path = Path(path)
        meta = json.loads(path.with_suffix(".json").read_text())
        check_scenario_meta(meta, path, "dqn", scenario)
        if meta.get("features") == "anchored":
            return AnchoredDQNAgent.load_meta(path, meta, scenario)  # type: ignore[return-value]
        model = model_from_meta(meta, scenario)
        dev = _device(device)
        dueling = bool(meta.get("dueling", False))
        net = q_network(model.obs_size, model.n, int(meta["hidden"]), dueling=dueling).to(dev)
        net.load_state_dict(torch.load(path, map_location=dev, weights_only=True))
        net.eval()
        ref = Reference.from_meta(meta.get("reference"), model.n)
        return cls(
            model, net, hidden=int(meta["hidden"]), device=dev, dueling=dueling, reference=ref
        )


def train(
    cfg: DQNConfig, env_or_scenario: FerryEnv | Scenario, *, progress: Progress | None = None
) -> TrainResult:
    """Algorithm 2 on the message-level environment; returns the agent and its route: the
    policy's where its analytic AD is no worse than the reference's (the TSP tour; anchored
    features: ρ, the better of the search's route and the TSP tour), else the reference,
    labelled ``how == "reference"`` (:func:`mavferry.learners.common.accept`)."""
    env = (
        env_or_scenario
        if isinstance(env_or_scenario, FerryEnv)
        else FerryEnv(env_or_scenario, beta=cfg.beta, max_steps=cfg.max_steps)
    )
    cfg = cfg.resolved(env.model.n, multicopter=env.model.multicopter)
    assert cfg.episodes is not None
    if cfg.features == "anchored":
        return _train_anchored(cfg, env, progress)
    env.max_steps = cfg.max_steps
    model = env.model
    n, obs_size = model.n, model.obs_size
    dev = _device(cfg.device)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small nets: one thread is fastest, and deterministic
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    q = q_network(obs_size, n, cfg.hidden, dueling=cfg.dueling).to(dev)
    q_target = q_network(obs_size, n, cfg.hidden, dueling=cfg.dueling).to(dev)
    q_target.load_state_dict(q.state_dict())
    opt = torch.optim.Adam(q.parameters(), lr=cfg.lr)
    scale = cfg.reward_scale or 1.0 / (model.scenario.total_rate * model.mean_leg_s**2)
    t_ref = time.perf_counter()
    ref = reference_of(model.scenario, model, search=False)
    ref_s = time.perf_counter() - t_ref
    agent = DQNAgent(model, q, hidden=cfg.hidden, device=dev, dueling=cfg.dueling, reference=ref)

    cap = cfg.buffer_size
    b_obs = np.zeros((cap, obs_size), np.float32)
    b_next = np.zeros((cap, obs_size), np.float32)
    b_act = np.zeros(cap, np.int64)
    b_rew = np.zeros(cap, np.float32)
    b_disc = np.zeros(cap, np.float32)
    b_npos = np.zeros(cap, np.int64)
    size = ptr = 0

    total = cfg.episodes * cfg.max_steps
    decay_steps = max(1, int(cfg.exploration_fraction * total))
    curve = LearningCurve()
    step = 0
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=cfg.seed)
    for ep in range(cfg.episodes):
        obs, _ = env.reset()
        ret, delays = 0.0, []
        pending: deque[tuple[np.ndarray, int, float, float]] = deque()
        losses: list[float] = []
        eps = cfg.epsilon_start
        for _ in range(cfg.max_steps):
            frac = min(1.0, step / decay_steps)
            eps = cfg.epsilon_start + frac * (cfg.epsilon_end - cfg.epsilon_start)
            pos = env.pos
            if rng.random() < eps:
                a = (pos + int(rng.integers(1, n))) % n
            else:
                with torch.no_grad():
                    qa = q(torch.as_tensor(obs, device=dev)[None])[0]
                qa[pos] = -torch.inf
                a = int(torch.argmax(qa))
            nxt, r, _, truncated, info = env.step(a)
            pending.append((obs, a, r * scale, info["discount"]))
            # n-step semi-MDP return: G = r0 + g0 r1 + g0 g1 r2 ..., bootstrapped with Π g
            while len(pending) >= cfg.n_step or (truncated and pending):
                g_ret, g_disc = 0.0, 1.0
                for _, _, rr, dd in pending:
                    g_ret += g_disc * rr
                    g_disc *= dd
                o0, a0, _, _ = pending.popleft()
                b_obs[ptr], b_next[ptr], b_act[ptr] = o0, nxt, a0
                b_rew[ptr], b_disc[ptr], b_npos[ptr] = g_ret, g_disc, env.pos
                ptr, size = (ptr + 1) % cap, min(size + 1, cap)
            obs = nxt
            step += 1
            ret += r
            delays.append((info["delivered"], info["delay_sum_s"]))
            if step >= cfg.learning_starts and step % cfg.train_every == 0:
                loss = _learn(
                    cfg,
                    q,
                    q_target,
                    opt,
                    rng,
                    size,
                    dev,
                    b_obs,
                    b_next,
                    b_act,
                    b_rew,
                    b_disc,
                    b_npos,
                )
                losses.append(loss)
            if step % cfg.target_sync == 0:
                q_target.load_state_dict(q.state_dict())
            if truncated:
                break
        curve.add(ret, delays, eps, loss=float(np.mean(losses)) if losses else math.nan)
        if progress is not None:
            progress(ep + 1, cfg.episodes, eps, ret)
    train_s = time.perf_counter() - t0 + ref_s
    q.eval()
    extraction = learned_extraction(model.scenario, agent)
    torch.set_num_threads(threads)
    return TrainResult(
        algo="dqn",
        scenario=model.scenario,
        agent=agent,
        config=asdict(cfg),
        curve=curve,
        train_s=train_s,
        extraction=extraction,
        steps=step,
    )


def _learn(
    cfg: DQNConfig,
    q: nn.Module,
    q_target: nn.Module,
    opt: torch.optim.Optimizer,
    rng: np.random.Generator,
    size: int,
    dev: torch.device,
    b_obs: np.ndarray,
    b_next: np.ndarray,
    b_act: np.ndarray,
    b_rew: np.ndarray,
    b_disc: np.ndarray,
    b_npos: np.ndarray,
) -> float:
    """One minibatch step on the Huber loss to the masked semi-MDP target; returns the loss."""
    idx = rng.integers(0, size, size=cfg.batch_size)

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(x[idx]).to(dev)

    obs, nxt, act, rew, disc, npos = t(b_obs), t(b_next), t(b_act), t(b_rew), t(b_disc), t(b_npos)
    rows = torch.arange(len(idx), device=dev)
    with torch.no_grad():
        q_next = q_target(nxt)
        q_next[rows, npos] = -torch.inf  # mask the current node in the max (eq. 9)
        if cfg.double:
            q_online = q(nxt)
            q_online[rows, npos] = -torch.inf
            best = q_next[rows, q_online.argmax(dim=1)]
        else:
            best = q_next.max(dim=1).values
        y = rew + disc * best
    pred = q(obs)[rows, act]
    loss = nn.functional.smooth_l1_loss(pred, y)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    nn.utils.clip_grad_norm_(q.parameters(), cfg.grad_clip)
    opt.step()
    return float(loss.detach())


# ---- anchored features: one network scores every candidate (issue 12) -----------------------
class CandidateQ(nn.Module):
    """Q(s, k) = r_k + γ_k (w₀·ψ(s'_k) + f(φ(s, k))) with φ = (ψ(s'_k), r_k, γ_k): eq. 7's
    look-ahead with a learned residual f (two hidden ReLU layers) over the anchored value."""

    def __init__(self, hidden: int, w0: np.ndarray) -> None:
        super().__init__()
        self.f = nn.Sequential(
            nn.Linear(6, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 1),
        )
        last = self.f[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.register_buffer("w0", torch.as_tensor(np.asarray(w0, np.float32)))

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        """``phi`` (..., 6) → Q (...)."""
        psi, rew, disc = phi[..., :4], phi[..., 4], phi[..., 5]
        return rew + disc * (psi @ self.get_buffer("w0") + self.f(phi)[..., 0])


class AnchoredDQNAgent:
    """A :class:`CandidateQ` over the candidates of :class:`~mavferry.learners.anchored.AnchoredAgent`."""

    algo = "dqn"

    def __init__(
        self,
        helper: Any,
        net: CandidateQ,
        *,
        hidden: int,
        device: torch.device,
        reference: str | None = None,
    ) -> None:
        self.helper = helper
        self.model = helper.model
        self.net = net
        self.hidden = hidden
        self.device = device
        self.reference = None if reference is None else Reference(reference, tuple(helper.ref))
        """ρ as the route the policy's is held against (``reference`` names its planner;
        :func:`~mavferry.learners.common.accept`); None: no acceptance test."""

    def features(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(candidates, φ (K, 6))."""
        c, rew, disc, psi = self.helper.candidate_features(waiting, aboard, pos)
        return c, np.concatenate([psi, rew[:, None], disc[:, None]], axis=1).astype(np.float32)

    def q_values(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> np.ndarray:
        """Q(s, k) for the candidates, −inf for every other node."""
        c, phi = self.features(waiting, aboard, pos)
        with torch.no_grad():
            q = self.net(torch.as_tensor(phi, device=self.device)).double().cpu().numpy()
        out = np.full(self.model.n, -np.inf)
        out[c] = q
        return out

    def policy(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> int:
        """Greedy action among the candidates."""
        return int(np.argmax(self.q_values(waiting, aboard, pos)))

    def extract_policy(self, scenario: Scenario) -> Extraction:
        """The greedy policy's own route (:func:`~mavferry.learners.anchored.extract_anchored`)."""
        from mavferry.learners.anchored import extract_anchored

        return extract_anchored(scenario, self.model, self.policy)

    def save(self, out_dir: Path) -> Path:
        """``dqn.pt`` (state_dict) and ``dqn.json`` (reference cycle, β, candidates, width)."""
        out_dir = Path(out_dir)
        path = out_dir / "dqn.pt"
        torch.save({k: v.cpu() for k, v in self.net.state_dict().items()}, path)
        meta = {
            "algo": "dqn",
            "features": "anchored",
            **scenario_meta(self.model.scenario),
            "beta": self.model.beta,
            "hidden": self.hidden,
            "ref": self.helper.ref,
            "reference": None if self.reference is None else self.reference.name,
            "candidates": self.helper.candidates,
            "kinematics": "constant",
            "wait_s": self.model.wait_s,
        }
        (out_dir / "dqn.json").write_text(dumps_json(meta, indent=2) + "\n")
        return path

    @classmethod
    def load_meta(cls, path: Path, meta: dict[str, Any], scenario: Scenario) -> AnchoredDQNAgent:
        """Rebuild from ``dqn.pt`` and its already-read ``dqn.json``."""
        from mavferry.learners.anchored import AnchoredAgent

        helper = AnchoredAgent.from_meta(meta, np.zeros(4), scenario)
        dev = _device("auto")
        net = CandidateQ(int(meta["hidden"]), np.zeros(4)).to(dev)
        net.load_state_dict(torch.load(path, map_location=dev, weights_only=True))
        net.eval()
        name = meta.get("reference")
        return cls(
            helper, net, hidden=int(meta["hidden"]), device=dev,
            reference=None if name is None else str(name),
        )  # fmt: skip


def _train_anchored(cfg: DQNConfig, env: FerryEnv, progress: Progress | None) -> TrainResult:
    """DQN with experience replay on anchored candidate features: ε-greedy over the
    candidates, one-step semi-MDP target ``y = r c + γ max_k' Q'(s', k')`` (eq. 14) with the
    rewards and discounts at ``cfg.anchor_beta`` from the env's N₀ and t_a. The policy's
    route is accepted only where it is no worse than ρ's (as in anchored td0)."""
    from mavferry.learners.anchored import AnchoredAgent

    t_ref = time.perf_counter()
    sc = env.scenario
    ref = reference_of(sc, env.model, search=cfg.anchor == "best-cycle", seed=cfg.seed)
    anchor_s = time.perf_counter() - t_ref
    model = FerryModel.of(sc, beta=cfg.anchor_beta, wait_s=env.model.wait_s)
    helper = AnchoredAgent(model, list(ref.indices), candidates=cfg.candidates)
    dev = _device(cfg.device)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    w0 = np.array([-1.0, -1.0, 1.0, 0.0]) if cfg.warm else np.zeros(4)
    q = CandidateQ(cfg.hidden, w0).to(dev)
    q_target = CandidateQ(cfg.hidden, w0).to(dev)
    q_target.load_state_dict(q.state_dict())
    opt = torch.optim.Adam(q.parameters(), lr=cfg.lr)
    agent = AnchoredDQNAgent(helper, q, hidden=cfg.hidden, device=dev, reference=ref.name)
    kmax = max(len(c) for c in helper.cand)
    cap = cfg.buffer_size
    b_phi = np.zeros((cap, 6), np.float32)
    b_rew = np.zeros(cap, np.float32)
    b_disc = np.zeros(cap, np.float32)
    b_next = np.zeros((cap, kmax, 6), np.float32)
    b_mask = np.zeros((cap, kmax), bool)
    size = ptr = step = 0
    assert cfg.episodes is not None
    total = cfg.episodes * cfg.max_steps
    decay_steps = max(1, int(cfg.exploration_fraction * total))
    start_eps = min(cfg.epsilon_start, 0.3) if cfg.warm else cfg.epsilon_start
    curve = LearningCurve()
    env.max_steps = cfg.max_steps
    t0 = time.perf_counter()
    env.reset(seed=cfg.seed)
    for ep in range(cfg.episodes):
        env.reset()
        ret, delays = 0.0, []
        cand, phi = agent.features(env.waiting, env.aboard, env.pos)
        eps = start_eps
        for _ in range(cfg.max_steps):
            eps = start_eps + min(1.0, step / decay_steps) * (cfg.epsilon_end - start_eps)
            if rng.random() < eps:
                i = int(rng.integers(len(cand)))
            else:
                with torch.no_grad():
                    i = int(torch.argmax(q(torch.as_tensor(phi, device=dev))))
            n0 = float(env.waiting.sum() + env.aboard.sum())
            _, r_env, _, truncated, info = env.step(int(cand[i]))
            cand2, phi2 = agent.features(env.waiting, env.aboard, env.pos)
            b_phi[ptr] = phi[i]
            b_rew[ptr] = model.reward(n0, info["t_a"]) * helper.reward_scale
            b_disc[ptr] = model.discount(info["t_a"])
            b_next[ptr] = 0.0
            b_next[ptr, : len(cand2)] = phi2
            b_mask[ptr] = False
            b_mask[ptr, : len(cand2)] = True
            ptr, size = (ptr + 1) % cap, min(size + 1, cap)
            cand, phi = cand2, phi2
            step += 1
            ret += r_env
            delays.append((info["delivered"], info["delay_sum_s"]))
            if step >= cfg.learning_starts and step % cfg.train_every == 0:
                idx = rng.integers(0, size, size=cfg.batch_size)
                with torch.no_grad():
                    qn = q_target(torch.from_numpy(b_next[idx]).to(dev))
                    qn[~torch.from_numpy(b_mask[idx]).to(dev)] = -torch.inf
                    y = (
                        torch.from_numpy(b_rew[idx]).to(dev)
                        + torch.from_numpy(b_disc[idx]).to(dev) * qn.max(dim=1).values
                    )
                pred = q(torch.from_numpy(b_phi[idx]).to(dev))
                loss = nn.functional.smooth_l1_loss(pred, y)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(q.parameters(), cfg.grad_clip)
                opt.step()
            if step % cfg.target_sync == 0:
                q_target.load_state_dict(q.state_dict())
            if truncated:
                break
        curve.add(ret, delays, eps)
        if progress is not None:
            progress(ep + 1, cfg.episodes, eps, ret)
    train_s = time.perf_counter() - t0 + anchor_s
    q.eval()
    extraction = learned_extraction(sc, agent)
    torch.set_num_threads(threads)
    return TrainResult(
        algo="dqn",
        scenario=sc,
        agent=agent,
        config=asdict(cfg),
        curve=curve,
        train_s=train_s,
        extraction=extraction,
        steps=step,
    )
