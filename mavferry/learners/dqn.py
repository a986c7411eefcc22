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

The module reads top to bottom as CleanRL's ``dqn.py`` does: the config, the networks and
agents, then :class:`ReplayBuffer` (the memory D), :class:`NStepReturns`, the two feature
views (:class:`ObservationView`: the observation in, one Q per node; :class:`AnchoredView`:
six features per candidate in, one Q each), :func:`td_step` (one gradient step on eq. 14)
and :func:`train`, the one loop of Algorithm 2 for both views.

Under the multicopter step durations (``FerryEnv(..., flight=MulticopterFlight(...))``,
issue 7) the observation carries a one-hot of the previous node (the corner
cost of the next step depends on it) and the saved model records the
kinematics and profile, so ``load`` rebuilds the same model.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from collections.abc import Iterator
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
    ferry_env,
    flight_meta,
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
    """Double DQN: pick a' with Q, evaluate it with Q' (both feature views)."""
    dueling: bool = False
    """Dueling head: Q = V + A − mean A."""
    n_step: int = 5
    """n-step returns (1: the one-step target of Algorithm 2; 5 by default, docs/learners.md);
    observation features only: the anchored network takes one-step targets."""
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
            **flight_meta(self.model),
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


# ---- the replay memory, the n-step return, the two feature views -------------------------------
@dataclass(frozen=True)
class Batch:
    """A minibatch of transitions as tensors: inputs ``x``, actions ``act``, n-step returns
    ``ret`` and discounts ``disc`` (Π e^{-β t_a}), the next inputs ``nxt`` and which of the next
    actions are allowed (``mask``, the max of eq. 14 runs over those)."""

    x: torch.Tensor
    act: torch.Tensor
    ret: torch.Tensor
    disc: torch.Tensor
    nxt: torch.Tensor
    mask: torch.Tensor


class ReplayBuffer:
    """The replay memory D of Algorithm 2: a ring of the last ``capacity`` transitions
    (x, a, G, Γ, x', mask'), in preallocated float32 arrays, sampled uniformly."""

    def __init__(
        self, capacity: int, x_shape: tuple[int, ...], next_shape: tuple[int, ...], n_next: int
    ) -> None:
        self.x = np.zeros((capacity, *x_shape), np.float32)
        self.act = np.zeros(capacity, np.int64)
        self.ret = np.zeros(capacity, np.float32)
        self.disc = np.zeros(capacity, np.float32)
        self.nxt = np.zeros((capacity, *next_shape), np.float32)
        self.mask = np.zeros((capacity, n_next), bool)
        self.capacity = capacity
        self.size = 0
        """Transitions held (at most ``capacity``)."""
        self.ptr = 0
        """Where the next transition goes (the oldest is overwritten once full)."""

    def add(
        self, x: np.ndarray, act: int, ret: float, disc: float, nxt: np.ndarray, mask: np.ndarray
    ) -> None:
        """Store one transition (``nxt`` may be shorter than the slot: the rest is zero,
        masked out)."""
        i = self.ptr
        self.x[i], self.act[i], self.ret[i], self.disc[i] = x, act, ret, disc
        self.nxt[i] = 0.0
        self.nxt[i, : len(nxt)] = nxt
        self.mask[i] = False
        self.mask[i, : len(mask)] = mask
        self.ptr, self.size = (i + 1) % self.capacity, min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int, device: torch.device) -> Batch:
        """``batch_size`` transitions drawn uniformly with replacement."""
        idx = rng.integers(0, self.size, size=batch_size)

        def t(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(a[idx]).to(device)

        return Batch(t(self.x), t(self.act), t(self.ret), t(self.disc), t(self.nxt), t(self.mask))


class NStepReturns:
    """The n-step semi-MDP return ``G = r₀ + γ₀ r₁ + γ₀γ₁ r₂ + …`` and its bootstrap
    discount ``Γ = Π γ`` over the last ``n`` actions (n = 1: Algorithm 2's one-step target)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.pending: deque[tuple[np.ndarray, int, float, float]] = deque()

    def push(self, x: np.ndarray, act: int, reward: float, disc: float) -> None:
        """One action taken from input ``x``: its scaled reward and e^{-β t_a}."""
        self.pending.append((x, act, reward, disc))

    def ready(self, flush: bool) -> Iterator[tuple[np.ndarray, int, float, float]]:
        """(x, a, G, Γ) of each action whose n steps are done (``flush``: of all pending,
        at the end of an episode), bootstrapped from the state reached now."""
        while len(self.pending) >= self.n or (flush and self.pending):
            g_ret, g_disc = 0.0, 1.0
            for _, _, rr, dd in self.pending:
                g_ret += g_disc * rr
                g_disc *= dd
            x, act, _, _ = self.pending.popleft()
            yield x, act, g_ret, g_disc


#: A view's state at a decision: observation features (observation, position); anchored
#: features (candidates, φ, N₀).
State = tuple[Any, ...]


class ObservationView:
    """``features="observation"``: the Q-network reads the scaled observation of
    :meth:`FerryModel.observe` and outputs one Q-value per node; the current node is masked
    in the ε-greedy choice and in the max; rewards are the env's eq. 6 times
    ``reward_scale``, over ``n_step`` actions. A state is (observation, position)."""

    def __init__(self, cfg: DQNConfig, env: FerryEnv, dev: torch.device) -> None:
        model = env.model
        self.n, self.dev, self.n_step = model.n, dev, cfg.n_step
        self.epsilon_start = cfg.epsilon_start
        self.scale = cfg.reward_scale or 1.0 / (model.scenario.total_rate * model.mean_leg_s**2)
        self.q = q_network(model.obs_size, self.n, cfg.hidden, dueling=cfg.dueling).to(dev)
        self.target = q_network(model.obs_size, self.n, cfg.hidden, dueling=cfg.dueling).to(dev)
        ref = reference_of(model.scenario, model, search=False)
        self.agent = DQNAgent(
            model, self.q, hidden=cfg.hidden, device=dev, dueling=cfg.dueling, reference=ref
        )
        self.buffer = ReplayBuffer(cfg.buffer_size, (model.obs_size,), (model.obs_size,), self.n)

    def state(self, env: FerryEnv, obs: np.ndarray) -> State:
        """(observation, position)."""
        return obs, env.pos

    def explore(self, rng: np.random.Generator, s: State) -> int:
        """A uniformly random node other than the current one."""
        return (s[1] + int(rng.integers(1, self.n))) % self.n

    def greedy(self, s: State) -> int:
        """argmax_a Q(s, a) over the nodes other than the current one."""
        with torch.no_grad():
            qa = self.q(torch.as_tensor(s[0], device=self.dev)[None])[0]
        qa[s[1]] = -torch.inf
        return int(torch.argmax(qa))

    def node(self, s: State, a: int) -> int:
        """The node action ``a`` flies to (the action is the node)."""
        return a

    def transition(
        self, s: State, a: int, r: float, info: dict[str, Any]
    ) -> tuple[np.ndarray, int, float, float]:
        """(x, a, scaled reward, discount) of the action just taken."""
        return s[0], a, r * self.scale, float(info["discount"])

    def bootstrap(self, s: State) -> tuple[np.ndarray, np.ndarray]:
        """(x', allowed next actions): every node but the current one (eq. 9's mask)."""
        mask = np.ones(self.n, bool)
        mask[s[1]] = False
        return s[0], mask

    @staticmethod
    def taken(q: nn.Module, x: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q(x, a) of the actions taken."""
        return q(x)[torch.arange(len(act), device=act.device), act]


class AnchoredView:
    """``features="anchored"`` (issue 12): one :class:`CandidateQ` scores each candidate next
    node of :class:`~mavferry.learners.anchored.AnchoredAgent` from its six features; the
    rewards and discounts are eq. 6 at ``cfg.anchor_beta`` from the env's N₀ and t_a, one-step
    targets (``n_step`` is not used). Its reference cycle ρ is searched here (timed by the
    caller). A state is (candidates, φ (K, 6), N₀)."""

    def __init__(self, cfg: DQNConfig, env: FerryEnv, dev: torch.device) -> None:
        from mavferry.learners.anchored import AnchoredAgent

        sc = env.scenario
        ref = reference_of(sc, env.model, search=cfg.anchor == "best-cycle", seed=cfg.seed)
        self.model = FerryModel.of(sc, beta=cfg.anchor_beta, wait_s=env.model.wait_s)
        self.helper = AnchoredAgent(self.model, list(ref.indices), candidates=cfg.candidates)
        self.dev, self.n_step = dev, 1
        self.epsilon_start = min(cfg.epsilon_start, 0.3) if cfg.warm else cfg.epsilon_start
        w0 = np.array([-1.0, -1.0, 1.0, 0.0]) if cfg.warm else np.zeros(4)
        self.q = CandidateQ(cfg.hidden, w0).to(dev)
        self.target = CandidateQ(cfg.hidden, w0).to(dev)
        self.agent = AnchoredDQNAgent(
            self.helper, self.q, hidden=cfg.hidden, device=dev, reference=ref.name
        )
        kmax = max(len(c) for c in self.helper.cand)
        self.buffer = ReplayBuffer(cfg.buffer_size, (6,), (kmax, 6), kmax)

    def state(self, env: FerryEnv, obs: np.ndarray) -> State:
        """(candidates, φ, N₀) of the env's state."""
        cand, phi = self.agent.features(env.waiting, env.aboard, env.pos)
        return cand, phi, float(env.waiting.sum() + env.aboard.sum())

    def explore(self, rng: np.random.Generator, s: State) -> int:
        """A uniformly random candidate (its index)."""
        return int(rng.integers(len(s[0])))

    def greedy(self, s: State) -> int:
        """The candidate of highest Q (its index)."""
        with torch.no_grad():
            return int(torch.argmax(self.q(torch.as_tensor(s[1], device=self.dev))))

    def node(self, s: State, a: int) -> int:
        """The node of candidate ``a``."""
        return int(s[0][a])

    def transition(
        self, s: State, a: int, r: float, info: dict[str, Any]
    ) -> tuple[np.ndarray, int, float, float]:
        """(φ of the candidate taken, a, its eq. 6 reward at ``anchor_beta``, discount)."""
        t_a = info["t_a"]
        rew = self.model.reward(s[2], t_a) * self.helper.reward_scale
        return s[1][a], a, rew, self.model.discount(t_a)

    def bootstrap(self, s: State) -> tuple[np.ndarray, np.ndarray]:
        """(φ of the next candidates, all allowed)."""
        return s[1], np.ones(len(s[0]), bool)

    @staticmethod
    def taken(q: nn.Module, x: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q of the candidates taken (``x`` is their φ)."""
        return q(x)


def td_step(
    q: nn.Module,
    q_target: nn.Module,
    opt: torch.optim.Optimizer,
    b: Batch,
    view: ObservationView | AnchoredView,
    cfg: DQNConfig,
) -> float:
    """One gradient step on the Huber loss to the masked semi-MDP target (eq. 14):
    ``y = G + Γ max_{a' allowed} Q'(x', a')`` (``double``: a' chosen by Q); returns the loss."""
    with torch.no_grad():
        q_next = q_target(b.nxt).masked_fill(~b.mask, -torch.inf)
        if cfg.double:
            choice = q(b.nxt).masked_fill(~b.mask, -torch.inf).argmax(dim=1, keepdim=True)
            best = q_next.gather(1, choice)[:, 0]
        else:
            best = q_next.max(dim=1).values
        y = b.ret + b.disc * best
    loss = nn.functional.smooth_l1_loss(view.taken(q, b.x, b.act), y)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    nn.utils.clip_grad_norm_(q.parameters(), cfg.grad_clip)
    opt.step()
    return float(loss.detach())


# ---- training: Algorithm 2, one loop ------------------------------------------------------------
def train(
    cfg: DQNConfig, env_or_scenario: FerryEnv | Scenario, *, progress: Progress | None = None
) -> TrainResult:
    """Algorithm 2 on the message-level environment, for either feature view; returns the
    agent and its route: the policy's where its analytic AD is no worse than the reference's
    (observation features: the TSP tour; anchored: ρ, the better of the search's route and the
    TSP tour), else the reference, labelled ``how == "reference"``
    (:func:`mavferry.learners.common.accept`)."""
    env = ferry_env(env_or_scenario, beta=cfg.beta, max_steps=cfg.max_steps)
    cfg = cfg.resolved(env.model.n, multicopter=env.model.multicopter)
    assert cfg.episodes is not None
    env.max_steps = cfg.max_steps
    dev = _device(cfg.device)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small nets: one thread is fastest, and deterministic
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    t_ref = time.perf_counter()
    view = (
        AnchoredView(cfg, env, dev)
        if cfg.features == "anchored"
        else ObservationView(cfg, env, dev)
    )
    ref_s = time.perf_counter() - t_ref  # the reference's search counts in train_s
    q, q_target = view.q, view.target
    q_target.load_state_dict(q.state_dict())
    opt = torch.optim.Adam(q.parameters(), lr=cfg.lr)
    eps_start = view.epsilon_start
    decay_steps = max(1, int(cfg.exploration_fraction * cfg.episodes * cfg.max_steps))
    curve = LearningCurve()
    step = 0
    t0 = time.perf_counter()
    env.reset(seed=cfg.seed)
    for ep in range(cfg.episodes):
        obs, _ = env.reset()
        s = view.state(env, obs)
        returns = NStepReturns(view.n_step)  # an episode's actions bootstrap within it
        ret, delays, losses = 0.0, [], []
        eps = eps_start
        for _ in range(cfg.max_steps):
            eps = eps_start + min(1.0, step / decay_steps) * (cfg.epsilon_end - eps_start)
            a = view.explore(rng, s) if rng.random() < eps else view.greedy(s)
            obs, r, _, truncated, info = env.step(view.node(s, a))
            returns.push(*view.transition(s, a, r, info))
            s = view.state(env, obs)
            for x, act, g_ret, g_disc in returns.ready(flush=truncated):
                view.buffer.add(x, act, g_ret, g_disc, *view.bootstrap(s))
            step += 1
            ret += r
            delays.append((info["delivered"], info["delay_sum_s"]))
            if step >= cfg.learning_starts and step % cfg.train_every == 0:
                batch = view.buffer.sample(rng, cfg.batch_size, dev)
                losses.append(td_step(q, q_target, opt, batch, view, cfg))
            if step % cfg.target_sync == 0:
                q_target.load_state_dict(q.state_dict())
            if truncated:
                break
        curve.add(ret, delays, eps, loss=float(np.mean(losses)) if losses else math.nan)
        if progress is not None:
            progress(ep + 1, cfg.episodes, eps, ret)
    train_s = time.perf_counter() - t0 + ref_s
    q.eval()
    extraction = learned_extraction(env.scenario, view.agent)
    torch.set_num_threads(threads)
    return TrainResult(
        algo="dqn",
        scenario=env.scenario,
        agent=view.agent,
        config=asdict(cfg),
        curve=curve,
        train_s=train_s,
        extraction=extraction,
        steps=step,
    )
