"""K ferries on shared buffers, event-driven: the environment of the K-ferry learner
(:mod:`mavferry.learners.fleet_td0`, issue 17 item 3c), and its rollouts.

The next event is the next arrival of *any* ferry: that ferry delivers what it carries
for its node and decides its next node alone, on the shared state (:class:`FleetState`:
waiting counts per pair, what every ferry carries, where every other ferry is flying and
when it gets there, its phase on its reference cycle). With hand-overs (``handover=True``)
the node's store and the ferry's load are split by the destinations the ferry takes along
(:meth:`FleetSim.commit`, ``board``); without, a ferry takes everything its node holds.
Poisson counts with a generator (training), expected counts without (extraction,
deterministic). :class:`RefCycle` holds the tables of one ferry's reference cycle ρ that
the state's phases refer to. A policy and a router are callables
(:data:`FleetPolicy`, :data:`Router`): :func:`fleet_rollout` flies them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mavferry.core.scenario import Scenario


@dataclass(frozen=True)
class RefCycle:
    """Tables of one ferry's reference cycle ρ (node indices, m visits, lap L)."""

    nodes: np.ndarray
    """ρ as node indices (m,)."""
    lap_s: float
    within_s: np.ndarray
    """Completion time of visit p within a lap, from visit 0 (m,)."""
    ride_s: np.ndarray
    """ride_s[p, j]: time from visit p to the next visit of j after it (inf: ρ never visits j)."""
    next_phase: np.ndarray
    """next_phase[p, k]: the phase of the next visit of k after visit p (−1: never)."""
    unrolled_nodes: np.ndarray
    """ρ repeated to cover the horizon from any phase."""
    unrolled_s: np.ndarray
    """Completion times of ``unrolled_nodes`` from visit 0."""

    @classmethod
    def of(cls, scenario: Scenario, route: Sequence[int], horizon_s: float) -> RefCycle:
        """The tables of ``route`` (node indices) for features up to ``horizon_s``."""
        legs = np.asarray(scenario.leg_time_s, dtype=float)
        rho = np.asarray(route, dtype=np.intp)
        m, n = len(rho), scenario.n
        leg = legs[rho, np.roll(rho, -1)]
        lap = float(leg.sum())
        within = np.concatenate(([0.0], np.cumsum(leg)[:-1]))
        # two laps of completion times: the next visit of j after p is in (p, p + m]
        t2 = np.concatenate((within, within + lap))
        n2 = np.concatenate((rho, rho))
        ride = np.full((m, n), np.inf)
        nxt = np.full((m, n), -1, dtype=np.intp)
        for p in range(m):
            for q in range(p + m, p, -1):  # backwards: the earliest visit after p wins
                j = int(n2[q])
                ride[p, j] = t2[q] - within[p]
                nxt[p, j] = q % m
        laps = math.ceil(horizon_s / lap) + 2
        unrolled = np.tile(rho, laps)
        times = (within[None, :] + lap * np.arange(laps)[:, None]).ravel()
        return cls(rho, lap, within, ride, nxt, unrolled, times)

    @property
    def m(self) -> int:
        """Visits per lap."""
        return len(self.nodes)


@dataclass
class FleetState:
    """The shared state at a decision: buffers, and each ferry's next node, time to get
    there and phase on its reference (mutable: the environment advances it)."""

    waiting: np.ndarray
    """(N, N) messages waiting at node i for j."""
    aboard: np.ndarray
    """(K, N) messages ferry f carries for j."""
    target: np.ndarray
    """(K,) the node each ferry is bound for (or, for the deciding ferry, has just reached)."""
    eta_s: np.ndarray
    """(K,) time until each ferry reaches ``target`` (0 for the deciding one)."""
    phase: np.ndarray
    """(K,) each ferry's phase on its reference cycle at ``target``."""
    clock_s: float = 0.0


class FleetSim:
    """K ferries on shared buffers, event-driven (module docstring).

    ``rng`` given: Poisson message counts (training); None: expected counts (extraction,
    deterministic). :meth:`advance` moves the clock to the next arrival, exchanges there
    and returns the ferry that must decide."""

    def __init__(
        self,
        scenario: Scenario,
        refs: Sequence[RefCycle],
        rng: np.random.Generator | None,
        *,
        handover: bool = False,
    ) -> None:
        self.handover = handover
        self.scenario = scenario
        self.refs = list(refs)
        self.rates = scenario.rate_matrix
        self.total_rate = float(self.rates.sum())
        self.legs = np.asarray(scenario.leg_time_s, dtype=float)
        self.rng = rng

    def reset(self, plan_offsets_s: Sequence[float], t0_s: float) -> FleetState:
        """Empty buffers; each ferry where the reference plan has it at time ``t0_s`` (bound
        for its next visit)."""
        k, n = len(self.refs), self.scenario.n
        target = np.empty(k, dtype=np.intp)
        eta = np.empty(k)
        phase = np.empty(k, dtype=np.intp)
        for f, ref in enumerate(self.refs):
            # visit p completes at offset + within[p] + m L; the first completion after t0
            rel = (t0_s - plan_offsets_s[f] - ref.within_s) % ref.lap_s
            left = np.where(rel > 0, ref.lap_s - rel, 0.0)
            p = int(np.argmin(left))
            target[f], eta[f], phase[f] = ref.nodes[p], left[p], p
        return FleetState(np.zeros((n, n)), np.zeros((k, n)), target, eta, phase)

    def advance(self, s: FleetState) -> tuple[int, float, float]:
        """Fly every ferry until the next arrival; that ferry delivers what it carries for its
        node and (without hand-overs) picks up everything the node holds; with hand-overs the
        node's store and the ferry's load are split by :meth:`commit`.
        Returns (ferry, Δt, N₀ at the start of Δt)."""
        f = int(np.argmin(s.eta_s))
        dt = float(s.eta_s[f])
        n0 = float(s.waiting.sum() + s.aboard.sum())
        if dt > 0:
            lam = self.rates * dt
            s.waiting += lam if self.rng is None else self.rng.poisson(lam)
            s.eta_s -= dt
            s.clock_s += dt
        s.eta_s[f] = 0.0
        v = int(s.target[f])
        s.aboard[f, v] = 0.0
        if not self.handover:
            s.aboard[f] += s.waiting[v]
            s.waiting[v] = 0.0
        return f, dt, n0

    def commit(self, s: FleetState, f: int, k: int, board: np.ndarray | None = None) -> None:
        """Ferry ``f`` (at its target) flies to ``k``; with hand-overs it takes the messages
        (of its node's store and its own load) whose destinations ``board`` marks and leaves
        the others at the node."""
        v = int(s.target[f])
        if self.handover:
            if board is None:
                raise ValueError("hand-overs need the messages to board (board=...)")
            pool = s.waiting[v] + s.aboard[f]
            s.aboard[f] = np.where(board, pool, 0.0)
            s.waiting[v] = np.where(board, 0.0, pool)
        s.phase[f] = self.refs[f].next_phase[int(s.phase[f]), k]
        s.target[f] = k
        s.eta_s[f] = self.legs[v, k]


#: A fleet policy: (state, deciding ferry) → its next node.
FleetPolicy = Callable[[FleetState, int], int]

#: Which destinations a ferry takes along when it flies on: (state, ferry, next node) →
#: a boolean (N,) or None (no hand-overs: it carries everything).
Router = Callable[[FleetState, int, int], "np.ndarray | None"]


def warm_up(
    sim: FleetSim, s: FleetState, policy: FleetPolicy, until_s: float, router: Router
) -> None:
    """Fly ``policy`` (the reference's) from ``s`` until the clock passes ``until_s``, so the
    buffers hold what the reference plan leaves at its nodes (not the empty start)."""
    while s.clock_s + float(s.eta_s.min()) < until_s:
        f, _, _ = sim.advance(s)
        k = int(policy(s, f))
        sim.commit(s, f, k, router(s, f, k))


def fleet_rollout(
    sim: FleetSim,
    policy: FleetPolicy,
    offsets_s: Sequence[float],
    t0_s: float,
    steps: int,
    *,
    router: Router,
    warmup: FleetPolicy | None = None,
    warmup_s: float = 0.0,
) -> list[list[tuple[int, float]]]:
    """Each ferry's visits (node, completion time) under ``policy`` until every ferry has
    decided ``steps`` times, after ``warmup_s`` of the ``warmup`` policy (not recorded)."""
    s = sim.reset(offsets_s, t0_s)
    if warmup is not None:
        warm_up(sim, s, warmup, warmup_s, router)
    k = len(sim.refs)
    visits: list[list[tuple[int, float]]] = [[] for _ in range(k)]
    decided = [0] * k
    while min(decided) < steps:
        f, _, _ = sim.advance(s)
        visits[f].append((int(s.target[f]), s.clock_s))
        nxt = int(policy(s, f))
        if nxt == int(s.target[f]):
            raise ValueError(f"policy chose node {nxt} for ferry {f + 1}: it is there already")
        sim.commit(s, f, nxt, router(s, f, nxt))
        decided[f] += 1
    return visits


__all__ = [
    "FleetPolicy",
    "FleetSim",
    "FleetState",
    "RefCycle",
    "Router",
    "fleet_rollout",
    "warm_up",
]
