"""TD(0) with linear value approximation: the seed's RL (Algorithm 3, eq. 6-8, 12, 13).

One readable module, CleanRL style. The value of a count state s = (waiting
N×N, aboard N, position) is linear in features (seed eq. 12)::

    V(s, w) = w · φ(s),   φ(s) = [ observation(s), 1 ]

with the observation of :meth:`FerryModel.observe` (waiting counts per pair
÷ pair_scale, aboard counts per destination ÷ aboard_scale, one-hot position)
plus a bias. ``features="position"`` adds one copy of the count block per UAV
position (φ ⊗ one-hot), so that a message waiting at D can be worth more when
the UAV is at A than when it is at C; see docs/learners.md for when it helps.

Acting (eq. 7) looks one action ahead on the model: for every next node k the
expected next state s'_k (:meth:`FerryModel.expected_next`), the eq. 6 reward
r_k and the duration t_k give ``Q(s, k) = r_k + e^{-β t_k} V(s'_k)``; the
policy is the argmax over k ≠ position, ε-greedy while training. Learning
(eq. 8/13) uses the transition the message-level environment really made::

    δ = r + e^{-β t_a} V(s', w) − V(s, w),   w ← w + α δ φ(s) / ‖φ(s)‖²

Changes from the seed, all for stability or speed (docs/learners.md):

- rewards are divided by ``F · mean_leg²`` (O(1) per action) and the step is
  normalised by ‖φ(s)‖² (NLMS), so α = 0.3 converges instead of diverging;
- α and ε are halved at 20 %, 40 %, 60 % and 80 % of the episodes (Algorithm 3
  as written also halves them at episode 0);
- default 100 episodes × 200 steps instead of Table I's 10,000 × 200: on
  network1-4 the route is settled long before (docs/learners.md);
- default features ``"position"``: the seed's features leave network4 3-4 %
  above the best cycle, position-dependent ones 1.3 %.

Under the multicopter step durations (``FerryEnv(..., flight=MulticopterFlight(...))``,
issue 7) the state also holds the previous node: φ gets its one-hot (the
observation's last N entries), the look-ahead charges each action the step
duration of :meth:`FerryModel.expected_next` given that node (the corner at the
current node included), and the saved model records the kinematics and profile.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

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

Features = Literal["seed", "position", "anchored", "auto"]
#: ``features="auto"``: position features up to this many nodes, anchored ones beyond.
AUTO_POSITION_MAX_NODES = 12


@dataclass(frozen=True)
class TD0Config:
    """Hyperparameters of :func:`train` (seed Table I unless noted)."""

    episodes: int | None = None
    """Training episodes (Table I: 10,000); None: 100 (seed/position features), 20 (anchored)."""
    max_steps: int = 200
    """Actions per episode (Table I: 200)."""
    alpha: float = 0.3
    """Initial step size α (Table I: 0.3), applied to the ‖φ‖²-normalised step."""
    epsilon: float = 0.3
    """Initial exploration rate ε (Table I: 0.3)."""
    beta: float = 0.01
    """Reward decay β (1/s) of eq. 6 and the semi-MDP discount e^{-β t_a} (Table I: 0.01)."""
    decay: float = 0.5
    """Factor applied to α and ε at each decay point (Algorithm 3: 0.5)."""
    decay_every: float = 0.2
    """Decay points as a fraction of the episodes (Algorithm 3: every 20 %)."""
    features: Features = "auto"
    """``"seed"``: observation + bias (eq. 12); ``"position"``: plus the count block ⊗ one-hot
    position; ``"anchored"``: four features relative to a reference cycle, one weight vector
    for any N (:mod:`mavferry.learners.anchored`, issue 12); ``"auto"`` (default): position up
    to 12 nodes, anchored beyond (constant-velocity timing; position under multicopter)."""
    anchor: Literal["best-cycle", "tsp"] = "best-cycle"
    """Anchored features: the reference cycle ρ (warm start, and what the policy's route is
    held against): ``"best-cycle"``, the better of the search's route and the TSP tour; or
    the TSP tour. Its search time counts in ``train_s``."""
    anchor_beta: float = 0.001
    """Anchored features: β (1/s) of eq. 6 and of the discount (docs/learners.md, issue 12)."""
    more_betas: tuple[float, ...] = (0.0003,)
    """Anchored features: one more learner is trained at each of these β (1/s) too; the
    policy whose route has the lowest exact AD is kept (docs/learners.md); (): only
    ``anchor_beta``."""
    candidates: int = 10
    """Anchored features: actions are the reference's successors plus this many nearest nodes."""
    warm: bool = True
    """Anchored features: start from w = (−1, −1, 1, 0), the reference cycle's exact value on
    the expected-count model; False: from zero."""
    reward_scale: float | None = None
    """Rewards are multiplied by this; None: 1 / (F · mean_leg²)."""
    seed: int = 0
    """Seeds the environment's traffic, its random starts and the ε-greedy choices."""

    def __post_init__(self) -> None:
        if (self.episodes is not None and self.episodes < 1) or self.max_steps < 1:
            raise ValueError("episodes and max_steps must be >= 1")
        if not 0 < self.alpha <= 1 or not 0 <= self.epsilon <= 1 or self.beta < 0:
            raise ValueError("need 0 < alpha <= 1, 0 <= epsilon <= 1, beta >= 0")
        if self.features not in ("seed", "position", "anchored", "auto"):
            raise ValueError(f"features {self.features!r}: seed, position, anchored or auto")
        betas_ok = self.anchor_beta > 0 and all(b > 0 for b in self.more_betas)
        if self.anchor not in ("best-cycle", "tsp") or not betas_ok or self.candidates < 1:
            raise ValueError(
                "need anchor best-cycle|tsp, anchor_beta and more_betas > 0 (Φ needs a discount), "
                "candidates >= 1"
            )

    def resolved(self, n: int, *, multicopter: bool = False) -> TD0Config:
        """This config with ``features`` and ``episodes`` made explicit for an N-node network."""
        feats = self.features
        if feats == "auto":
            big = n > AUTO_POSITION_MAX_NODES and not multicopter
            feats = "anchored" if big else "position"
        eps = self.episodes or (20 if feats == "anchored" else 100)
        return replace(self, features=feats, episodes=eps)


class TD0Agent:
    """The linear value function V(s, w) and its one-step look-ahead policy (eq. 7)."""

    algo = "td0"

    def __init__(
        self,
        model: FerryModel,
        *,
        features: Features = "position",
        reward_scale: float | None = None,
        w_base: np.ndarray | None = None,
        w_pos: np.ndarray | None = None,
        reference: Reference | None = None,
    ) -> None:
        self.model = model
        self.features = features
        self.reference = reference
        """The route the policy's is held against (the TSP tour after :func:`train`,
        :func:`~mavferry.learners.common.accept`); None: no acceptance test."""
        n = model.n
        self.n_counts = n * n + n
        sc = model.scenario
        self.reward_scale = reward_scale or 1.0 / (sc.total_rate * model.mean_leg_s**2)
        self.w_base = np.zeros(model.obs_size + 1) if w_base is None else np.asarray(w_base, float)
        self.w_pos = np.zeros((n, self.n_counts)) if w_pos is None else np.asarray(w_pos, float)
        self._scale = np.concatenate(
            [np.full(n * n, 1.0 / model.pair_scale), np.full(n, 1.0 / model.aboard_scale)]
        )

    # ---- features and values -----------------------------------------------------
    def counts(self, waiting: np.ndarray, aboard: np.ndarray) -> np.ndarray:
        """The scaled count block of φ (the observation without the one-hot), shape (..., N²+N)."""
        lead = waiting.shape[:-2]
        flat = np.concatenate([waiting.reshape(*lead, -1), aboard], axis=-1)
        return flat * self._scale

    def value(self, c: np.ndarray, pos: int, prev: int | None = None) -> float:
        """V(s, w) = w·φ(s) for one state given its count block ``c`` (and, under
        multicopter, the previous node ``prev``)."""
        v = float(self.w_base[: self.n_counts] @ c) + self.w_base[self.n_counts + pos]
        v += self.w_base[-1]
        if self.model.multicopter and prev is not None:
            v += self.w_base[self.n_counts + self.model.n + prev]
        if self.features == "position":
            v += float(self.w_pos[pos] @ c)
        return v

    def q_values(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> np.ndarray:
        """Eq. 7's argument for every next node k: r_k + e^{-β t_k} V(s'_k); -inf at ``pos``."""
        w_next, a_next, rew, dur = self.model.expected_next(waiting, aboard, pos, prev)
        c = self.counts(w_next, a_next)  # (N, N²+N): row k = next state of action k
        nc = self.n_counts
        v = c @ self.w_base[:nc] + self.w_base[nc : nc + self.model.n] + self.w_base[-1]
        if self.model.multicopter:  # the previous node after action k is ``pos``
            v += self.w_base[nc + self.model.n + pos]
        if self.features == "position":
            v += np.einsum("km,km->k", c, self.w_pos)
        q = rew * self.reward_scale + np.exp(-self.model.beta * dur) * v
        q[pos] = -np.inf
        return q

    def policy(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> int:
        """Greedy action of eq. 7 (ties go to the lowest node index)."""
        return int(np.argmax(self.q_values(waiting, aboard, pos, prev)))

    def update(
        self, c: np.ndarray, pos: int, target: float, alpha: float, prev: int | None = None
    ) -> float:
        """Eq. 13 step towards ``target`` (normalised by ‖φ‖²); returns the TD error δ."""
        delta = target - self.value(c, pos, prev)
        cc = float(c @ c)
        with_prev = self.model.multicopter and prev is not None
        norm = cc + 2.0 + (cc if self.features == "position" else 0.0) + (1.0 if with_prev else 0.0)
        step = alpha * delta / norm
        nc = self.n_counts
        self.w_base[:nc] += step * c
        self.w_base[nc + pos] += step
        self.w_base[-1] += step
        if with_prev:
            assert prev is not None
            self.w_base[nc + self.model.n + prev] += step
        if self.features == "position":
            self.w_pos[pos] += step * c
        return delta

    # ---- persistence ---------------------------------------------------------------
    def save(self, out_dir: Path, *, config: dict[str, object] | None = None) -> Path:
        """Write ``td0.npz`` (weights + metadata) into ``out_dir``."""
        path = Path(out_dir) / "td0.npz"
        meta = {
            "algo": "td0",
            **scenario_meta(self.model.scenario),
            "beta": self.model.beta,
            "features": self.features,
            "reward_scale": self.reward_scale,
            **flight_meta(self.model),
            "wait_s": self.model.wait_s,
            "reference": None if self.reference is None else self.reference.as_dict(),
            "config": config or {},
        }
        np.savez(path, w_base=self.w_base, w_pos=self.w_pos, meta=np.array(dumps_json(meta)))
        return path

    @classmethod
    def load(cls, path: Path, scenario: Scenario) -> TD0Agent:
        """Rebuild the agent saved by :meth:`save` for ``scenario`` (ValueError on a mismatch)."""
        with np.load(Path(path), allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in data.files if k != "meta"}
        check_scenario_meta(meta, path, "td0", scenario)
        if meta.get("features") == "anchored":
            from mavferry.learners.anchored import AnchoredAgent

            return AnchoredAgent.from_meta(meta, arrays["w"], scenario)  # type: ignore[return-value]
        w_base, w_pos = arrays["w_base"], arrays["w_pos"]
        model = model_from_meta(meta, scenario)
        if w_base.shape != (model.obs_size + 1,):
            raise ValueError(f"{path}: weights of shape {w_base.shape} do not fit {model.obs_size}")
        return cls(
            model,
            features=meta["features"],
            reward_scale=float(meta["reward_scale"]),
            w_base=w_base,
            w_pos=w_pos,
            reference=Reference.from_meta(meta.get("reference"), model.n),
        )


def train(
    cfg: TD0Config, env_or_scenario: FerryEnv | Scenario, *, progress: Progress | None = None
) -> TrainResult:
    """Algorithm 3: ε-greedy episodes on the message-level env, eq. 13 after every action.

    Pass a :class:`FerryEnv` to choose its timing (``kinematics=``, ``profile=``);
    a :class:`Scenario` gets the constant-velocity env. ``features="anchored"`` (the
    default beyond 12 nodes) runs :func:`mavferry.learners.anchored.train_anchored`
    from the reference cycle ``cfg.anchor`` (``"best-cycle"``: the better of the search's
    route and the TSP tour). The result's route is the policy's where its analytic AD is
    no worse than the reference's — the TSP tour for the seed's features, ρ for anchored
    ones — and the reference, labelled ``how == "reference"``, where it is worse
    (:func:`mavferry.learners.common.accept`); the reference's time counts in ``train_s``."""
    env = ferry_env(env_or_scenario, beta=cfg.beta, max_steps=cfg.max_steps)
    cfg = cfg.resolved(env.model.n, multicopter=env.model.multicopter)
    assert cfg.episodes is not None
    if cfg.features == "anchored":
        from mavferry.learners.anchored import train_anchored

        t_ref = time.perf_counter()
        search = cfg.anchor == "best-cycle"
        ref = reference_of(env.scenario, env.model, search=search, seed=cfg.seed)
        return train_anchored(
            cfg, env, ref, progress=progress, anchor_s=time.perf_counter() - t_ref
        )
    env.max_steps = cfg.max_steps
    model = env.model
    assert cfg.features in ("seed", "position")
    t0 = time.perf_counter()
    ref = reference_of(model.scenario, model, search=False)
    agent = TD0Agent(model, features=cfg.features, reward_scale=cfg.reward_scale, reference=ref)
    rng = np.random.default_rng(cfg.seed)
    n = model.n
    alpha, eps = cfg.alpha, cfg.epsilon
    every = max(1, round(cfg.episodes * cfg.decay_every))
    curve = LearningCurve()
    env.reset(seed=cfg.seed)
    for ep in range(cfg.episodes):
        if ep > 0 and ep % every == 0:
            alpha, eps = alpha * cfg.decay, eps * cfg.decay
        env.reset()
        c = agent.counts(env.waiting, env.aboard)
        ret, delays = 0.0, []
        for _ in range(cfg.max_steps):
            pos, prev = env.pos, env.prev
            if rng.random() < eps:
                a = (pos + int(rng.integers(1, n))) % n
            else:
                a = agent.policy(env.waiting, env.aboard, pos, prev)
            _, r, _, truncated, info = env.step(a)
            c_next = agent.counts(env.waiting, env.aboard)
            v_next = agent.value(c_next, env.pos, env.prev)
            target = r * agent.reward_scale + info["discount"] * v_next
            agent.update(c, pos, target, alpha, prev)
            c = c_next
            ret += r
            delays.append((info["delivered"], info["delay_sum_s"]))
            if truncated:
                break
        curve.add(ret, delays, eps)
        if progress is not None:
            progress(ep + 1, cfg.episodes, eps, ret)
    train_s = time.perf_counter() - t0
    extraction = learned_extraction(model.scenario, agent)
    return TrainResult(
        algo="td0",
        scenario=model.scenario,
        agent=agent,
        config=asdict(cfg),
        curve=curve,
        train_s=train_s,
        extraction=extraction,
        steps=cfg.episodes * cfg.max_steps,
    )
