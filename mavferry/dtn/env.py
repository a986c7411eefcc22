"""``mavferry/Ferry-v0``: the message-ferry environment (Gymnasium).

Registered on ``import mavferry``; ``gymnasium.make("mavferry/Ferry-v0",
scenario="missions/network1.toml")`` or with a loaded :class:`Scenario`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mavferry.core.scenario import Scenario, load_scenario
from mavferry.core.vehicle import Kinematics, VehicleProfile
from mavferry.dtn.model import FerryModel
from mavferry.timing.flight import scenario_flight

#: Default episode length, the seed's Table I (RL column).
DEFAULT_MAX_STEPS = 200


class FerryEnv(gym.Env[np.ndarray, np.int64]):
    """One UAV ferries messages between N static nodes of a partitioned network.

    Every ordered pair (i, j) generates messages as a Poisson process of rate
    λ_ij (the scenario's traffic); each message keeps its generation time, so
    every delivery delay is exact. An action flies the UAV to a node: it takes
    t_a = geodesic distance / speed + hover_s, and when the visit completes (end
    of the hover) the UAV delivers every message aboard for that node and picks
    up everything the node holds.

    With ``kinematics="multicopter"`` (issue 7) t_a comes from the multicopter
    timing model of the scenario's ``[vehicle]`` (or ``profile``): the step "at
    k, came from j, fly to l" takes ``tail[j,k,l] + d_kl/v_eff + head[j,k,l]``,
    the whole corner at k (pre and post part) plus the straight flight
    (:class:`mavferry.dtn.model.FerryModel`); the first step after a reset starts
    from hover (S0 + d/v_eff). Over a cycle the steps sum to the lap time of
    :meth:`mavferry.timing.legs.CycleTimes.lap_s`; each visit completes earlier than the
    vehicle reports it by the pre part (45 %) of its corner. The env then
    tracks the previous node (:attr:`prev`, None after a reset; a masked action
    leaves it as it was).

    ## Action space
    ``Discrete(N)``: the next node, in scenario order. The current node is
    masked (``info["action_mask"]``, :meth:`action_masks`, the convention of
    sb3-contrib's MaskablePPO). Taking it anyway is not an error: the UAV waits
    at its node for ``wait_s`` seconds (default: the shortest leg of the
    scenario) and exchanges messages there again.

    With ``wait_action=False`` (for learners without action masks, such as
    SB3's DQN) the wait is not an action at all: ``Discrete(N − 1)`` relative
    actions, action a flies to node ``(pos + 1 + a) mod N`` (the (a+1)-th node
    after the current one in scenario order; :meth:`node_of`), and
    :meth:`action_masks` is all True. (The wrapper
    :class:`mavferry.dtn.wrappers.NoWait` does the same on an env built
    without the option.)

    ## Observation space
    ``Box(0, inf, (N·N + 2N,), float32)``: messages waiting at each node per
    destination (N×N, row = source), messages aboard per destination (N), and a
    one-hot UAV position (N); counts are divided by
    :attr:`FerryModel.pair_scale` / :attr:`FerryModel.aboard_scale` so that they
    are O(1) under a policy that visits every node (a node left unvisited makes
    them grow without bound). Under ``kinematics="multicopter"`` a one-hot of the previous
    node (N, all zeros before the first leg) is appended, so the state stays
    Markov: ``Box(0, inf, (N·N + 3N,), float32)``. With ``obs_clip=c`` the
    scaled counts are clipped to ``[0, c]`` and the space is ``Box(0, c, ...)``.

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
    as a rate it is set by the backlog N₀, the thing to reduce.
    docs/learners.md, "Off-the-shelf RL: SB3", has the measurements.

    ## Starting state
    Empty buffers at t = 0 and the UAV at a random node drawn from
    ``self.np_random`` (the seed, IV), or at ``options={"start": "A"}`` (an id
    or an index).

    ## Episode end
    Never terminated; truncated after ``max_steps`` actions.

    ## Info
    ``t_a`` (s), ``discount``, ``time_s`` (simulated clock), ``node`` (id of the
    UAV's node), ``delivered`` (count), ``delays_s`` (array of the delays of the
    messages delivered by this action), ``waited`` (a masked action was taken),
    ``action_mask``.

    ## Arguments
    - ``scenario``: a :class:`Scenario` or the path of a scenario TOML file.
    - ``beta``: reward decay β (1/s), default 0.01 (seed Table I).
    - ``max_steps``: truncation horizon, default 200 (seed Table I).
    - ``wait_s``: duration of the masked action; default the shortest leg
      (multicopter: the shortest step).
    - ``kinematics``: ``"constant"`` (default; t_a = d/v + hover_s) or
      ``"multicopter"`` (see above).
    - ``profile``: a :class:`mavferry.core.vehicle.VehicleProfile` for
      ``"multicopter"``; default the scenario's ``[vehicle]``.
    - ``reward_scale``: multiplier of eq. 6 (float > 0), or ``"auto"`` for
      c = 1 / (F · mean_leg²); default 1.0 (raw eq. 6, what mavferry's td0 and
      dqn expect: they scale it themselves).
    - ``reward_rate``: divide the (scaled) reward by t_a / mean_leg (above);
      default False.
    - ``obs_clip``: clip the scaled counts of the observation to ``[0, obs_clip]``
      (float > 0); default None (unbounded).
    - ``wait_action``: True (default): ``Discrete(N)``, the current node masked;
      False: ``Discrete(N − 1)`` relative actions without the wait (above).
    - ``render_mode``: ``None`` or ``"ansi"``.

    ## Off-the-shelf RL (issue 12)
    What an SB3 user writes (measured in docs/learners.md, "Off-the-shelf RL: SB3")::

        env = gym.make("mavferry/Ferry-v0", scenario="missions/network1.toml",
                       reward_scale="auto", reward_rate=True)
        MaskablePPO("MlpPolicy", env).learn(200_000)         # sb3-contrib
        env = gym.make("mavferry/Ferry-v0", scenario="missions/network1.toml",
                       reward_scale="auto", wait_action=False)
        DQN("MlpPolicy", env).learn(200_000)                 # stable-baselines3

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
        kinematics: Kinematics = "constant",
        profile: VehicleProfile | None = None,
        reward_scale: float | Literal["auto"] = 1.0,
        obs_clip: float | None = None,
        wait_action: bool = True,
        reward_rate: bool = False,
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
        flight = scenario_flight(self.scenario, kinematics, profile)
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
        self.n_actions = n if self.wait_action else n - 1
        """Size of the action space: N, or N − 1 without the wait."""
        self.action_space = spaces.Discrete(self.n_actions)
        self.observation_space = spaces.Box(
            0.0,
            np.inf if self.obs_clip is None else self.obs_clip,
            shape=(self.model.obs_size,),
            dtype=np.float32,
        )
        self._rates = np.asarray(self.scenario.rate_matrix)
        self._rates_flat = self._rates.reshape(-1)
        self._pairs_dst = np.tile(np.arange(n), n)
        self._reset_state(0)

    # ---- state ------------------------------------------------------------------
    def _reset_state(self, start: int) -> None:
        n = self.scenario.n
        self.time_s = 0.0
        self.pos = start
        self.prev: int | None = None
        """The node the UAV flew to ``pos`` from (None after a reset); multicopter timing."""
        self.steps = 0
        self.waiting = np.zeros((n, n), dtype=np.int64)
        self.aboard = np.zeros(n, dtype=np.int64)
        # generation times: per source node, chunks of (times, destinations) not yet picked up
        self._wait_t: list[list[np.ndarray]] = [[] for _ in range(n)]
        self._wait_d: list[list[np.ndarray]] = [[] for _ in range(n)]
        # per destination node, chunks of generation times aboard
        self._aboard_t: list[list[np.ndarray]] = [[] for _ in range(n)]

    def action_masks(self) -> np.ndarray:
        """Boolean mask of the valid actions: every node but the current one
        (``wait_action=False``: all True, no action stays)."""
        if not self.wait_action:
            return np.ones(self.scenario.n - 1, dtype=bool)
        mask = np.ones(self.scenario.n, dtype=bool)
        mask[self.pos] = False
        return mask

    def node_of(self, action: int, pos: int | None = None) -> int:
        """The node index ``action`` flies to from ``pos`` (default: the UAV's node)."""
        a, n = int(action), self.scenario.n
        here = self.pos if pos is None else pos
        if not 0 <= a < self.n_actions:
            raise ValueError(f"action {a} is outside Discrete({self.n_actions})")
        return a if self.wait_action else (here + 1 + a) % n

    def observe(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> np.ndarray:
        """The observation of a state (counts may be expected, non-integer counts): the
        model's scaled vector, clipped to ``obs_clip``; what a policy trained on this env
        reads (route extraction calls it)."""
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
        self._generate(t_a)
        self.time_s += t_a
        if not waited:
            self.prev = self.pos
        self.pos = a
        delays = self._exchange(a)
        self.steps += 1
        info = {
            "t_a": t_a,
            "discount": self.model.discount(t_a),
            "time_s": self.time_s,
            "node": self.scenario.nodes[a].id,
            "delivered": len(delays),
            "delays_s": delays,
            "waited": waited,
            "action_mask": self.action_masks(),
            "raw_reward": raw_reward,
        }
        truncated = self.steps >= self.max_steps
        reward = raw_reward * self.reward_scale
        if self.reward_rate:
            reward *= self.model.mean_leg_s / t_a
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
        """Poisson arrivals for every pair over (time, time + duration]."""
        rng = self.np_random
        counts = rng.poisson(self._rates_flat * duration_s)
        total = int(counts.sum())
        if total == 0:
            return
        n = self.scenario.n
        self.waiting += counts.reshape(n, n)
        times = self.time_s + rng.uniform(0.0, duration_s, size=total)
        dsts = np.repeat(self._pairs_dst, counts)
        per_src = counts.reshape(n, n).sum(axis=1)
        bounds = np.cumsum(per_src)
        start = 0
        for i in np.flatnonzero(per_src):
            stop = int(bounds[i])
            self._wait_t[i].append(times[start:stop])
            self._wait_d[i].append(dsts[start:stop])
            start = stop

    def _exchange(self, k: int) -> np.ndarray:
        """Deliver aboard messages for ``k``, pick up what ``k`` holds; return the delays."""
        if self._aboard_t[k]:
            gen = np.concatenate(self._aboard_t[k])
            delays = self.time_s - gen
            self._aboard_t[k] = []
        else:
            delays = np.empty(0)
        self.aboard[k] = 0
        if self._wait_t[k]:
            t = np.concatenate(self._wait_t[k])
            d = np.concatenate(self._wait_d[k])
            order = np.argsort(d, kind="stable")
            t, d = t[order], d[order]
            cuts = np.cumsum(np.bincount(d, minlength=self.scenario.n))
            lo = 0
            for j in range(self.scenario.n):
                hi = int(cuts[j])
                if hi > lo:
                    self._aboard_t[j].append(t[lo:hi])
                lo = hi
            self._wait_t[k] = []
            self._wait_d[k] = []
        self.aboard += self.waiting[k]
        self.waiting[k] = 0
        return delays
