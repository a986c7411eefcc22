"""``mavferry/Ferry-v0``: the message-ferry environment (Gymnasium).

Registered on ``import mavferry``; ``gymnasium.make("mavferry/Ferry-v0",
scenario="missions/network1.toml")`` or with a loaded :class:`Scenario`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mavferry.core.scenario import Scenario, load_scenario
from mavferry.dtn.model import FerryModel
from mavferry.dtn.reference import DEFAULT_BETA, DEFAULT_SLOTS, ReferenceFrame
from mavferry.timing import adsearch
from mavferry.timing.flight import FlightModel

#: Default episode length, the seed's Table I (RL column).
DEFAULT_MAX_STEPS = 200
#: ``reference="search"``: perturbations of the env's own best-cycle search (timing.adsearch).
SEARCH_KICKS = 32


@functools.lru_cache(maxsize=8)
def reference_cycle(scenario: Scenario, kind: str) -> tuple[int, ...]:
    """``reference="tour"``: :func:`mavferry.timing.adsearch.short_tour`; ``"search"``:
    :func:`~mavferry.timing.adsearch.search` from it both ways (``SEARCH_KICKS``, seed 0).
    Deterministic, cached per scenario (vectorised envs build it once)."""
    legs = np.asarray(scenario.leg_time_s, dtype=float)
    tour = adsearch.short_tour(legs)
    if kind == "tour" or scenario.n <= 2:
        return tuple(int(x) for x in tour)
    _, found, _ = adsearch.search(
        legs, scenario.rate_matrix, [tour, tour[::-1]], max_len=2 * scenario.n + 2,
        kicks=SEARCH_KICKS, seed=0,
    )  # fmt: skip
    return tuple(int(x) for x in found)


class FerryEnv(gym.Env[np.ndarray, np.int64]):
    """One UAV ferries messages between N static nodes of a partitioned network.

    Every ordered pair (i, j) generates messages as a Poisson process of rate
    λ_ij (the scenario's traffic). An action flies the UAV to a node: it takes
    t_a = geodesic distance / speed + hover_s, and when the visit completes (end
    of the hover) the UAV delivers every message aboard for that node and picks
    up everything the node holds.

    With a multicopter ``flight`` model (issue 7,
    :class:`mavferry.timing.flight.MulticopterFlight`) t_a comes from its timing: the
    step "at k, came from j, fly to l" takes ``tail[j,k,l] + d_kl/v_eff +
    head[j,k,l]``, the whole corner at k (pre and post part) plus the straight
    flight (:class:`mavferry.dtn.model.FerryModel`); the first step after a reset
    starts from hover (S0 + d/v_eff). Over a cycle the steps sum to the lap time of
    :meth:`mavferry.timing.legs.CycleTimes.lap_s`; each visit completes earlier than
    the vehicle reports it by the pre part (45 %) of its corner. The env then
    tracks the previous node (:attr:`prev`, None after a reset; a masked action
    leaves it as it was).

    **Messages in bounded memory.** The env holds, per pair, the count of messages
    waiting and the sum of their generation times, and per destination the same for
    the messages aboard: O(N²) numbers whatever the rates and the horizon. A step
    draws the arrivals' times as before (so a seed gives the same counts, rewards and
    observations as when every message was stored), adds them into those sums and
    drops them; a delivery's total delay is then exact, ``count · t − Σ generation
    times`` (``info["delay_sum_s"]``). Per-message delays are not kept.

    ## Action Space
    Node-indexed (default, ``reference=None``): ``Discrete(N)``, the next node, in
    scenario order. The current node is masked (``info["action_mask"]``,
    :meth:`action_masks`, the convention of sb3-contrib's MaskablePPO). Taking it
    anyway is not an error: the UAV waits at its node for ``wait_s`` seconds
    (default: the shortest leg of the scenario) and exchanges messages there again.
    With ``wait_action=False`` (for learners without action masks, such as SB3's
    DQN) the wait is not an action at all: ``Discrete(N − 1)`` relative actions,
    action a flies to node ``(pos + 1 + a) mod N`` (:meth:`node_of`), and
    :meth:`action_masks` is all True (the wrapper :class:`mavferry.dtn.wrappers.NoWait`
    does the same on an env built without the option).

    Relative to a reference cycle ρ (``reference=...``, issue 28): ``Discrete(K)``
    (``slots`` = K, default 8) whatever N. Action 0 flies to **the next visit of ρ**;
    action k ≥ 1 **skips to the k-th nearest other node** of the current one (by leg
    time, ρ's next left out); slots without a node (N − 1 < K) are masked (taken
    anyway, such a slot flies to ρ's next, as action 0). There is no wait.
    :meth:`slot_nodes` gives the node of each action. The env tracks the phase of ρ,
    :attr:`phase` (after a reset: the start node's first visit in ρ; after flying to
    u: u's next visit in ρ), which sets ρ's next.
    (:mod:`mavferry.dtn.reference`.)

    ## Observation Space
    Node-indexed: ``Box(0, inf, (N·N + 2N,), float32)``: messages waiting at each
    node per destination (N×N, row = source), messages aboard per destination (N),
    and a one-hot UAV position (N); counts are divided by
    :attr:`FerryModel.pair_scale` / :attr:`FerryModel.aboard_scale` so that they are
    O(1) under a policy that visits every node (a node left unvisited makes them grow
    without bound). Under a multicopter ``flight`` a one-hot of the previous node (N,
    all zeros before the first leg) is appended, so the state stays Markov:
    ``Box(0, inf, (N·N + 3N,), float32)``. With ``obs_clip=c`` the scaled counts are
    clipped to ``[0, c]`` and the space is ``Box(0, c, ...)``.

    Relative to ρ: ``Box(-inf, inf, (4K + 1,), float32)`` whatever N: per action
    slot, [valid, the advantage of the slot over ρ's next on the expected-count
    model (the value of flying ρ afterwards, discounted at ``reference_beta``, in
    units of a mean leg's cost), the leg's time ÷ the mean leg, its immediate
    cost ÷ the same unit], then the backlog ÷ ρ's steady-state backlog: a function
    of (waiting, aboard, position, phase).

    ## Rewards
    The seed's eq. 6 in closed form, ``r = -∫₀^{t_a} (F t + N₀) e^{-βt} dt``,
    with F the total rate and N₀ all undelivered messages (at nodes and aboard)
    when the action starts. Undiscounted (β = 0), -Σr is the total delay accrued.
    The discount to apply over the action is ``info["discount"] = e^{-β t_a}``
    (a semi-MDP). The reward returned is eq. 6 × ``reward_scale`` (default 1,
    the raw eq. 6; ``"auto"``: c = 1 / (F · mean_leg²), the scale mavferry's own
    learners apply, which makes a step's reward O(1): under round robin −2,000
    to −8,000 raw on network1, −6·10⁵ to −2·10⁶ on issue 12's 20-node ``hot``
    scenario; −1.5 to −6 and −4 to −13 scaled); ``info["raw_reward"]`` is
    always eq. 6's value. With ``reward_rate=True`` it is further multiplied by
    ``mean_leg / t_a``: the mean cost *rate* over the action, times the mean
    leg. That is for learners that discount per step (SB3's γ = 0.99 per
    action) rather than per second (e^{-β t_a}, our td0 and dqn): on eq. 6 the
    immediate reward of an action is ∝ t_a whatever the backlog, so a short hop
    always looks cheaper to a policy whose value estimate is still poor, and
    early MaskablePPO settles on a loop over the shortest leg (network1's B–C);
    as a rate it is set by the backlog N₀, the thing to reduce. The reward does
    not depend on the action space (node-indexed or relative to ρ).

    With ``reference`` and ``shaping_gamma=γ`` (opt-in, issue 28) the reward is
    shaped by a potential (Ng, Harada & Russell 1999): r + γ Ψ(s') − Ψ(s), which
    leaves the optimal policies of the γ-discounted per-step problem unchanged
    (use the learner's γ: SB3's default 0.99). Ψ is the value of flying ρ for ever
    from s (:meth:`mavferry.dtn.reference.ReferenceFrame.value`) at β = −ln γ / ℓ_ρ
    (ℓ_ρ = ρ's mean leg, so that ρ's per-second discount matches γ per leg), in
    this reward's units (× reward_scale / c, and × mean_leg / ℓ_ρ as a rate): along
    ρ the shaped reward is ≈ 0, and a deviation shows in its own step.
    ``info["unshaped_reward"]`` keeps the reward before shaping.
    docs/learners.md, "Off-the-shelf RL: SB3", has the measurements.

    ## Starting State
    Empty buffers at t = 0 and the UAV at a random node drawn from
    ``self.np_random`` (the seed, IV), or at ``options={"start": "A"}`` (an id
    or an index).

    ## Episode End
    Never terminated (the network never stops generating messages); truncated
    after ``max_steps`` actions.

    ## Info
    ``t_a`` (s), ``discount``, ``time_s`` (simulated clock), ``node`` (id of the
    UAV's node), ``delivered`` (count), ``delay_sum_s`` (exact sum of the delays of
    the messages delivered by this action), ``waited`` (a masked action was taken),
    ``action_mask``, ``raw_reward``.

    ## Arguments
    - ``scenario``: a :class:`Scenario` or the path of a scenario TOML file.
    - ``beta``: reward decay β (1/s), default 0.01 (seed Table I).
    - ``max_steps``: truncation horizon, default 200 (seed Table I).
    - ``wait_s``: duration of the masked action; default the shortest leg
      (multicopter: the shortest step).
    - ``flight``: the :class:`~mavferry.timing.flight.FlightModel` that times the
      steps; default None: the constant model of the scenario's ``[vehicle]``
      (t_a = d/v + hover_s; a constant model always times the scenario's legs).
      Its wind must be the scenario's.
    - ``reward_scale``: multiplier of eq. 6 (float > 0), or ``"auto"`` for
      c = 1 / (F · mean_leg²); default 1.0 (raw eq. 6, what mavferry's td0 and
      dqn expect: they scale it themselves).
    - ``reward_rate``: divide the (scaled) reward by t_a / mean_leg (above);
      default False.
    - ``obs_clip``: clip the scaled counts of the observation to ``[0, obs_clip]``
      (float > 0); default None (unbounded). Node-indexed spaces only.
    - ``wait_action``: True (default): ``Discrete(N)``, the current node masked;
      False: ``Discrete(N − 1)`` relative actions without the wait (above).
      Node-indexed spaces only.
    - ``reference``: None (default: node-indexed spaces); ``"search"``: ρ = the
      env's own best-cycle search (:func:`mavferry.timing.adsearch.search` from
      :func:`~mavferry.timing.adsearch.short_tour` both ways, ``SEARCH_KICKS``
      perturbations, seed 0; what :func:`mavferry.planners.baselines.best_cycle`
      does beyond 12 nodes with fewer perturbations); ``"tour"``: ρ = that short
      tour; or a route (node ids or indices, visiting every node): spaces relative
      to ρ (above). Constant-velocity timing only.
    - ``slots``: K, the size of the action space relative to ρ (default 8).
    - ``reference_beta``: the features' discount (1/s), default 0.001 (the anchored
      learner's ``anchor_beta``).
    - ``shaping_gamma``: with ``reference``, shape the reward by ρ's value (above);
      default None (no shaping).
    - ``render_mode``: ``None`` or ``"ansi"``.

    ## Off-the-shelf RL (issues 12 and 28)
    What an SB3 user writes (measured in docs/learners.md, "Off-the-shelf RL: SB3")::

        env = gym.make("mavferry/Ferry-v0", scenario="missions/network1.toml",
                       reward_scale="auto", reward_rate=True)
        MaskablePPO("MlpPolicy", env).learn(200_000)         # sb3-contrib
        env = gym.make("mavferry/Ferry-v0", scenario="missions/network1.toml",
                       reward_scale="auto", wait_action=False)
        DQN("MlpPolicy", env).learn(200_000)                 # stable-baselines3
        # 20 nodes and more: spaces relative to a reference cycle
        env = gym.make("mavferry/Ferry-v0", scenario=big, reference="search",
                       reward_scale="auto", reward_rate=True)
        MaskablePPO("MlpPolicy", env).learn(200_000)

    The defaults stay the raw eq. 6 that mavferry's own learners read (they scale
    it themselves and discount by e^{-β t_a}).
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}  # noqa: RUF012 (gymnasium convention)

    def __init__(
        self,
        scenario: Scenario | str | Path,
        *,
        beta: float = 0.01,
        max_steps: int = DEFAULT_MAX_STEPS,
        wait_s: float | None = None,
        flight: FlightModel | None = None,
        reward_scale: float | Literal["auto"] = 1.0,
        obs_clip: float | None = None,
        wait_action: bool = True,
        reward_rate: bool = False,
        reference: str | Sequence[int | str] | None = None,
        slots: int = DEFAULT_SLOTS,
        reference_beta: float = DEFAULT_BETA,
        shaping_gamma: float | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        if max_steps < 1:
            raise ValueError(f"max_steps = {max_steps} must be >= 1")
        if flight is not None and flight.wind != self.scenario.wind:
            raise ValueError("FerryEnv times legs in the scenario's wind: flight.wind differs")
        self.model = FerryModel.of(self.scenario, beta=beta, wait_s=wait_s, flight=flight)
        self.max_steps = max_steps
        self.render_mode = render_mode
        n = self.scenario.n
        if reward_scale == "auto":
            self.reward_scale = 1.0 / (self.scenario.total_rate * self.model.mean_leg_s**2)
            """Multiplier of eq. 6's reward (1.0: raw)."""
        elif (
            isinstance(reward_scale, int | float) and reward_scale > 0 and np.isfinite(reward_scale)
        ):
            self.reward_scale = float(reward_scale)
        else:
            raise ValueError(f"reward_scale = {reward_scale!r} must be a number > 0 or 'auto'")
        if obs_clip is not None and not (obs_clip > 0 and np.isfinite(obs_clip)):
            raise ValueError(f"obs_clip = {obs_clip!r} must be a number > 0 or None")
        if not wait_action and n < 2:
            raise ValueError("wait_action=False needs at least 2 nodes")
        self.obs_clip = None if obs_clip is None else float(obs_clip)
        """Upper bound of the scaled counts in the observation (None: unbounded)."""
        self.reward_rate = bool(reward_rate)
        """True: the reward is eq. 6 × reward_scale × mean_leg / t_a (a cost rate per step)."""
        self.wait_action = bool(wait_action)
        """False: ``Discrete(N − 1)`` relative actions, no wait (see the class docstring)."""
        self.frame = self._frame(reference, slots, reference_beta, obs_clip)
        """The spaces relative to ρ (:mod:`mavferry.dtn.reference`); None: node-indexed."""
        if self.frame is not None:
            self.n_actions = self.frame.slots
            """Size of the action space: N, N − 1 without the wait, K relative to ρ."""
            self.observation_space = spaces.Box(
                -np.inf, np.inf, shape=(self.frame.obs_size,), dtype=np.float32
            )
        else:
            self.n_actions = n if self.wait_action else n - 1
            self.observation_space = spaces.Box(
                0.0,
                np.inf if self.obs_clip is None else self.obs_clip,
                shape=(self.model.obs_size,),
                dtype=np.float32,
            )
        self.action_space = spaces.Discrete(self.n_actions)
        self.shaping = self._shaping(shaping_gamma)
        """Relative to ρ with ``shaping_gamma``: (γ, the frame of Ψ, Ψ's scale); else None."""
        self._rates_flat = np.asarray(self.scenario.rate_matrix).reshape(-1)
        self._reset_state(0)

    def _frame(
        self,
        reference: str | Sequence[int | str] | None,
        slots: int,
        beta: float,
        obs_clip: float | None,
    ) -> ReferenceFrame | None:
        """The reference frame of ``reference`` (see the class docstring), or None."""
        if reference is None:
            return None
        if obs_clip is not None or not self.wait_action:
            raise ValueError(
                "obs_clip and wait_action=False are options of the node-indexed spaces"
            )
        sc = self.scenario
        if isinstance(reference, str) and reference in ("search", "tour"):
            ref = list(reference_cycle(sc, reference))
        elif isinstance(reference, str):
            raise ValueError(
                f"reference = {reference!r} must be 'search', 'tour', None or a list of nodes"
            )
        else:
            ref = [sc.index(x) if isinstance(x, str) else int(x) for x in reference]
        return ReferenceFrame(self.model, ref, slots=slots, beta=beta)

    def _shaping(self, gamma: float | None) -> tuple[float, ReferenceFrame, float] | None:
        """Potential-based shaping's γ, the frame whose value is Ψ (β = −ln γ / ℓ_ρ) and the
        factor that puts Ψ in the units of this env's reward (class docstring)."""
        if gamma is None:
            return None
        if self.frame is None:
            raise ValueError("shaping_gamma needs reference= (Ψ is the reference's value)")
        if not 0 < gamma < 1:
            raise ValueError(f"shaping_gamma = {gamma!r} must be in (0, 1)")
        fr = self.frame
        leg = fr.tab.lap / fr.m
        psi = ReferenceFrame(
            self.model, fr.ref.tolist(), slots=fr.slots, beta=-math.log(gamma) / leg
        )
        unit = self.reward_scale / fr.c * (self.model.mean_leg_s / leg if self.reward_rate else 1)
        return float(gamma), psi, unit

    def potential(self) -> float:
        """Ψ(s), the shaping potential of the env's state (0 without ``shaping_gamma``)."""
        if self.shaping is None or self.phase is None:
            return 0.0
        _, psi, unit = self.shaping
        return unit * psi.value(self.waiting, self.aboard, self.phase)

    # ---- state ------------------------------------------------------------------
    def _reset_state(self, start: int) -> None:
        n = self.scenario.n
        self.time_s = 0.0
        self.pos = start
        self.prev: int | None = None
        """The node the UAV flew to ``pos`` from (None after a reset); multicopter timing."""
        self.steps = 0
        self.phase: int | None = None if self.frame is None else self.frame.start_phase(start)
        """Relative to ρ: the visit of ρ the ferry is at (class docstring); else None."""
        self.waiting = np.zeros((n, n), dtype=np.int64)
        self.aboard = np.zeros(n, dtype=np.int64)
        self.waiting_gen_s = np.zeros((n, n))
        """Σ generation times of the messages waiting, per pair (s)."""
        self.aboard_gen_s = np.zeros(n)
        """Σ generation times of the messages aboard, per destination (s)."""

    def action_masks(self) -> np.ndarray:
        """Boolean mask of the valid actions: every node but the current one
        (``wait_action=False``: all True, no action stays; relative to ρ: the slots
        that have a node)."""
        if self.frame is not None:
            return self.slot_nodes() >= 0
        if not self.wait_action:
            return np.ones(self.scenario.n - 1, dtype=bool)
        mask = np.ones(self.scenario.n, dtype=bool)
        mask[self.pos] = False
        return mask

    def slot_nodes(self, pos: int | None = None, phase: int | None = None) -> np.ndarray:
        """The node of each action from ``pos`` (default the UAV's node) at ``phase`` of ρ
        (default the env's), −1 for a masked one: relative to ρ a slot without a node,
        node-indexed the wait."""
        here = self.pos if pos is None else pos
        if self.frame is not None:
            q = self.phase if phase is None else phase
            assert q is not None
            return self.frame.slot_nodes(q, here)
        nodes = np.array([self.node_of(a, here) for a in range(self.n_actions)], dtype=np.intp)
        nodes[nodes == here] = -1
        return nodes

    def node_of(self, action: int, pos: int | None = None, phase: int | None = None) -> int:
        """The node index ``action`` flies to from ``pos`` (default: the UAV's node; relative
        to ρ at ``phase``, default the env's). A masked slot relative to ρ (N − 1 < K)
        flies to ρ's next, as slot 0 does."""
        a, n = int(action), self.scenario.n
        here = self.pos if pos is None else pos
        if not 0 <= a < self.n_actions:
            raise ValueError(f"action {a} is outside Discrete({self.n_actions})")
        if self.frame is not None:
            nodes = self.slot_nodes(here, phase)
            return int(nodes[a] if nodes[a] >= 0 else nodes[0])
        return a if self.wait_action else (here + 1 + a) % n

    def observe(
        self,
        waiting: np.ndarray,
        aboard: np.ndarray,
        pos: int,
        prev: int | None = None,
        phase: int | None = None,
    ) -> np.ndarray:
        """The observation of a state (counts may be expected, non-integer counts): the
        model's scaled vector, clipped to ``obs_clip``, or the features relative to ρ at
        ``phase`` (default the env's); what a policy trained on this env reads (route
        extraction calls it)."""
        if self.frame is not None:
            q = self.phase if phase is None else phase
            assert q is not None
            return self.frame.observe(waiting, aboard, pos, q)
        obs = self.model.observe(waiting, aboard, pos, prev)
        if self.obs_clip is not None:
            np.minimum(obs, np.float32(self.obs_clip), out=obs)
        return obs

    def _obs(self) -> np.ndarray:
        return self.observe(self.waiting, self.aboard, self.pos, self.prev)

    # ---- gymnasium API ------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Empty buffers at t = 0; the UAV at ``options["start"]`` or a random node."""
        super().reset(seed=seed)
        start_opt = (options or {}).get("start")
        if start_opt is None:
            start = int(self.np_random.integers(self.scenario.n))
        elif isinstance(start_opt, str):
            start = self.scenario.index(start_opt)
        else:
            start = int(start_opt)
            if not 0 <= start < self.scenario.n:
                raise ValueError(f"options['start'] = {start} is not a node index")
        self._reset_state(start)
        return self._obs(), {
            "time_s": 0.0,
            "node": self.scenario.nodes[start].id,
            "action_mask": self.action_masks(),
        }

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Fly to node ``action`` (or wait, if it is the current node); see the class docstring."""
        a = self.node_of(int(action))
        waited = a == self.pos
        t_a = self.model.duration_s(self.pos, a, self.prev)
        n0 = int(self.waiting.sum() + self.aboard.sum())
        raw_reward = self.model.reward(n0, t_a)
        psi0 = self.potential()
        self._generate(t_a)
        self.time_s += t_a
        if not waited:
            self.prev = self.pos
        if self.frame is not None and self.phase is not None:
            self.phase = self.frame.next_phase(self.phase, a)
        self.pos = a
        delivered, delay_sum_s = self._exchange(a)
        self.steps += 1
        info = {
            "t_a": t_a,
            "discount": self.model.discount(t_a),
            "time_s": self.time_s,
            "node": self.scenario.nodes[a].id,
            "delivered": delivered,
            "delay_sum_s": delay_sum_s,
            "waited": waited,
            "action_mask": self.action_masks(),
            "raw_reward": raw_reward,
        }
        truncated = self.steps >= self.max_steps
        reward = raw_reward * self.reward_scale
        if self.reward_rate:
            reward *= self.model.mean_leg_s / t_a
        if self.shaping is not None:
            info["unshaped_reward"] = reward
            reward += self.shaping[0] * self.potential() - psi0
        return self._obs(), reward, False, truncated, info

    def render(self) -> str | None:
        """``ansi``: one line with the clock, the UAV's node and the backlogs."""
        if self.render_mode != "ansi":
            return None
        ids = self.scenario.ids
        held = ", ".join(f"{ids[i]}:{int(self.waiting[i].sum())}" for i in range(self.scenario.n))
        return (
            f"t={self.time_s:9.1f}s at {ids[self.pos]} | waiting {held} | "
            f"aboard {int(self.aboard.sum())}"
        )

    # ---- message-level dynamics -----------------------------------------------------
    def _generate(self, duration_s: float) -> None:
        """Poisson arrivals for every pair over (time, time + duration]: the counts, and the
        sums of their (uniform) generation times."""
        rng = self.np_random
        counts = rng.poisson(self._rates_flat * duration_s)
        total = int(counts.sum())
        if total == 0:
            return
        n = self.scenario.n
        self.waiting += counts.reshape(n, n)
        times = self.time_s + rng.uniform(0.0, duration_s, size=total)
        pair = np.repeat(np.arange(n * n), counts)
        self.waiting_gen_s += np.bincount(pair, weights=times, minlength=n * n).reshape(n, n)

    def _exchange(self, k: int) -> tuple[int, float]:
        """Deliver what is aboard for ``k``, pick up what ``k`` holds; return (messages
        delivered, the sum of their delays in s)."""
        delivered = int(self.aboard[k])
        delay_sum_s = delivered * self.time_s - float(self.aboard_gen_s[k]) if delivered else 0.0
        self.aboard[k] = 0
        self.aboard_gen_s[k] = 0.0
        self.aboard += self.waiting[k]
        self.aboard_gen_s += self.waiting_gen_s[k]
        self.waiting[k] = 0
        self.waiting_gen_s[k] = 0.0
        return delivered, delay_sum_s
