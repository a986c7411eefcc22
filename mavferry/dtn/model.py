"""The ferry's model of the network: the seed's reward (eq. 6) in closed form,
the semi-MDP discount, observation scaling and the expected next state of an action.

This is what a model-based learner (the seed's TD(0), Algorithm 3) uses to look
one action ahead, and what :class:`mavferry.dtn.env.FerryEnv` uses to score and
observe its message-level simulation, so both see the same numbers.

The step durations come from one :class:`~mavferry.timing.flight.FlightModel` (issue 22:
built once per run, passed down; the default the constant model of the scenario's
``[vehicle]``). Under :class:`~mavferry.timing.flight.ConstantFlight` a step is the
scenario's leg time d/v + hover_s. Under :class:`~mavferry.timing.flight.MulticopterFlight`
(issue 7) a step's duration depends on the node the ferry came from: the step "at k, came from j, fly to l" takes
``tail[j, k, l] + straight[k, l] + head[j, k, l]``
(:meth:`mavferry.timing.legs.CycleTimes.leg_tensors`): the whole corner at k (its pre
part, 45 %, and its post part, 55 %, both known once l is chosen) plus d/v_eff.
Over a cycle the step durations sum to :meth:`CycleTimes.lap_s` exactly; each
visit is seen earlier than the vehicle reports it by the pre part of its corner.
The first step after a reset has no previous node: it starts from hover,
``start[k, l] + straight[k, l]`` (S0, :meth:`CycleTimes.start_tensor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics
from mavferry.timing.flight import FlightModel, flight_or_constant


def reward_integral(n0: float, total_rate: float, duration_s: float, beta: float) -> float:
    """∫₀^T (F t + N₀) e^{-βt} dt in closed form (seed eq. 6 without its sign).

    ``= N₀ (1 - e^{-βT})/β + F (1 - e^{-βT}(1 + βT))/β²``; for β → 0 it tends to
    ``N₀ T + F T²/2`` (series used when βT is tiny, to avoid cancellation).
    """
    t = duration_s
    x = beta * t
    if x < 1e-4:
        # expansions in x = βT: (1-e^-x)/β = T(1 - x/2 + x²/6), (1-e^-x(1+x))/β² = T²(1/2 - x/3 + x²/8)
        a = t * (1.0 - x / 2.0 + x * x / 6.0)
        b = t * t * (0.5 - x / 3.0 + x * x / 8.0)
    else:
        em = math.exp(-x)
        a = -math.expm1(-x) / beta
        b = (1.0 - em * (1.0 + x)) / (beta * beta)
    return n0 * a + total_rate * b


def reward_integrals(
    n0: float, total_rate: float, durations_s: np.ndarray, beta: float
) -> np.ndarray:
    """:func:`reward_integral` for an array of durations (same formulas, vectorised)."""
    t = np.asarray(durations_s, dtype=float)
    x = beta * t
    small = x < 1e-4
    with np.errstate(divide="ignore", invalid="ignore"):
        em = np.exp(-x)
        a = np.where(small, t * (1.0 - x / 2.0 + x * x / 6.0), -np.expm1(-x) / beta)
        b = np.where(
            small, t * t * (0.5 - x / 3.0 + x * x / 8.0), (1.0 - em * (1.0 + x)) / (beta * beta)
        )
    return n0 * a + total_rate * b


@dataclass(frozen=True)
class FerryModel:
    """Deterministic quantities of a scenario that the environment and learners share.

    Observation layout (all float32, O(1) on the seed networks)::

        [ waiting[i, j] / pair_scale   for i, j in N×N (row-major, diagonal always 0)
          aboard[j]     / aboard_scale for j in N
          one-hot position             N
          one-hot previous node        N   (multicopter only; all 0 before the first leg) ]

    ``pair_scale`` is the expected backlog of one pair over a round-robin lap,
    ``F · mean_leg / (N-1)``; ``aboard_scale = F · mean_leg`` the backlog aboard.

    ``flight`` chooses the step durations (module docstring). Under multicopter the
    previous node ``prev`` is part of the state (the corner cost of the next step depends
    on it): :meth:`duration_s`, :meth:`observe` and :meth:`expected_next` take it; under
    constant they ignore it.
    """

    scenario: Scenario
    flight: FlightModel
    """The flight model of the steps (module docstring)."""
    beta: float = 0.01
    wait_s: float = 0.0
    """Duration of the masked action (staying at the current node)."""

    @classmethod
    def of(
        cls,
        scenario: Scenario,
        *,
        beta: float = 0.01,
        wait_s: float | None = None,
        flight: FlightModel | None = None,
    ) -> FerryModel:
        """Model under ``flight`` (None: the constant model of the scenario's ``[vehicle]``),
        ``wait_s`` defaulting to the shortest leg (shortest step) of the scenario."""
        flight = flight_or_constant(scenario, flight)
        if wait_s is None:
            if flight.kinematics == "constant":
                legs = scenario.leg_time_s[~np.eye(scenario.n, dtype=bool)]
                wait_s = float(legs.min())
            else:
                model = cls(scenario=scenario, flight=flight, beta=beta, wait_s=1.0)
                wait_s = float(model._valid_steps.min())
        if not (wait_s > 0 and math.isfinite(wait_s)):
            raise ValueError(f"wait_s = {wait_s} must be a positive finite number of seconds")
        return cls(scenario=scenario, flight=flight, beta=beta, wait_s=wait_s)

    # ---- multicopter step tensors ----------------------------------------------------
    @cached_property
    def _steps(self) -> tuple[np.ndarray, np.ndarray]:
        """``step[j, k, l]``: duration of "at k, came from j, fly to l" (N×N×N), and
        ``first[k, l]``: the first step from hover (N×N)."""
        times = self.flight.energy.cycles(self.scenario)
        straight, head, tail = times.leg_tensors()
        step = tail + straight[None, :, :] + head
        first = straight + times.start_tensor()
        return step, first

    @cached_property
    def _valid_steps(self) -> np.ndarray:
        """Durations of every step j → k → l with j ≠ k ≠ l (flat)."""
        step, _ = self._steps
        n = self.n
        j, k, m = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
        return step[(j != k) & (k != m)]

    def step_durations_s(self, pos: int, prev: int | None = None) -> np.ndarray:
        """(N,) t_a of every action from ``pos`` (``prev``: the node before; multicopter
        only), ``wait_s`` at ``pos`` (the masked action)."""
        if self.kinematics == "constant":
            dur = np.array(self.scenario.leg_time_s[pos], dtype=float)
        else:
            step, first = self._steps
            dur = (first[pos] if prev is None or prev == pos else step[prev, pos]).copy()
        dur[pos] = self.wait_s
        return dur

    # ---- scales -----------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of nodes."""
        return self.scenario.n

    @property
    def kinematics(self) -> Kinematics:
        """The flight model's name: ``"constant"`` or ``"multicopter"``."""
        return self.flight.kinematics

    @property
    def multicopter(self) -> bool:
        """True under the multicopter step durations (the previous node is in the state)."""
        return self.kinematics == "multicopter"

    @cached_property
    def mean_leg_s(self) -> float:
        """Mean duration of a leg between two distinct nodes (multicopter: of a step j→k→l)."""
        if self.multicopter:
            return float(self._valid_steps.mean())
        n = self.n
        return float(self.scenario.leg_time_s.sum() / (n * (n - 1)))

    @property
    def pair_scale(self) -> float:
        """Divisor of waiting counts in the observation."""
        return max(self.scenario.total_rate * self.mean_leg_s / (self.n - 1), 1e-9)

    @property
    def aboard_scale(self) -> float:
        """Divisor of aboard counts in the observation."""
        return max(self.scenario.total_rate * self.mean_leg_s, 1e-9)

    @property
    def obs_size(self) -> int:
        """Length of the observation vector."""
        return self.n * self.n + (3 if self.multicopter else 2) * self.n

    # ---- dynamics ---------------------------------------------------------------
    def duration_s(self, pos: int, action: int, prev: int | None = None) -> float:
        """t_a: the step time (module docstring), or ``wait_s`` for the masked action."""
        if action == pos:
            return self.wait_s
        if self.kinematics == "constant":
            return float(self.scenario.leg_time_s[pos, action])
        step, first = self._steps
        if prev is None or prev == pos:
            return float(first[pos, action])
        return float(step[prev, pos, action])

    def reward(self, n0: float, duration_s: float) -> float:
        """Seed eq. 6: r = -∫₀^{t_a} (F t + N₀) e^{-βt} dt."""
        return -reward_integral(n0, self.scenario.total_rate, duration_s, self.beta)

    def discount(self, duration_s: float) -> float:
        """Semi-MDP discount over an action, e^{-β t_a}."""
        return math.exp(-self.beta * duration_s)

    def observe(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> np.ndarray:
        """The scaled observation vector (see the class docstring)."""
        out = np.empty(self.obs_size, dtype=np.float32)
        n = self.n
        out[: n * n] = waiting.reshape(-1) / self.pair_scale
        out[n * n : n * n + n] = aboard / self.aboard_scale
        out[n * n + n :] = 0.0
        out[n * n + n + pos] = 1.0
        if self.multicopter and prev is not None:
            out[n * n + 2 * n + prev] = 1.0
        return out

    def expected_next(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Expected state after each action k (the one-step look-ahead of seed eq. 7).

        Returns ``(waiting', aboard', reward, duration)`` with shapes (N, N, N),
        (N, N), (N,), (N,): during t_k the backlog grows by λ·t_k in expectation;
        on arrival at k the UAV delivers aboard[k] and picks up waiting'[k, :].
        Action ``pos`` (masked) waits ``wait_s`` and exchanges at ``pos`` again.
        ``prev`` (multicopter: the node the UAV came from, None after a reset)
        sets the durations; the previous node after action k ≠ pos is ``pos``.
        """
        n = self.n
        dur = self.step_durations_s(pos, prev)
        rates = self.scenario.rate_matrix
        w_next = waiting[None, :, :] + dur[:, None, None] * rates[None, :, :]
        ks = np.arange(n)
        picked = w_next[ks, ks, :]  # (N, N): row k = what node k holds on arrival
        a_next = aboard[None, :] + picked
        a_next[ks, ks] = 0.0
        w_next[ks, ks, :] = 0.0
        n0 = float(waiting.sum() + aboard.sum())
        rew = -reward_integrals(n0, self.scenario.total_rate, dur, self.beta)
        return w_next, a_next, rew, dur


def matched_beta(scenario: Scenario, beta: float, flight: FlightModel | None = None) -> float:
    """β giving the same discount per average action under ``flight`` as ``beta`` under
    the constant model: β · mean_leg(constant) / mean_leg(flight) (None: constant).

    The multicopter's steps are about twice as long (the speed cap), so the seed's
    β = 0.01 1/s would halve the learners' horizon in actions; ``mavferry train`` /
    ``run --kinematics multicopter`` train with this β instead (docs/learners.md).
    """
    if flight is None or flight.kinematics == "constant":
        return beta
    const = FerryModel.of(scenario, beta=beta)
    model = FerryModel.of(scenario, beta=beta, flight=flight)
    return beta * const.mean_leg_s / model.mean_leg_s
