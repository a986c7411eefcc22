"""Decentralised TD(0) for K ferries (issue 17 item 3c): the seed's learner, one per ferry,
on shared buffers.

K ferries fly over one network and share its buffers. The environment is
event-driven (:class:`mavferry.dtn.fleetsim.FleetSim`): the next event is the next arrival of *any*
ferry; that ferry delivers what it carries for its node and **decides its next node
alone, on the shared state**
(waiting counts per pair, what every ferry carries, where every other ferry is
flying and when it gets there), and which messages it takes along. Every ferry uses the
same policy and weights.

**Warm start (the reference plan).** Each ferry f has a reference cycle ρ_f and a
phase on it: the planners' best *shared* fleet plan (``shared``, ``shared-K`` or
``shared-tsp``, whichever has the lowest fleet AD: K ferries on one cycle at even
offsets; :func:`reference_plan`). Its planning time counts in ``train_s``.

**Value** (seed eq. 12): V(x) = w·ψ(x), four features of a *post-decision* state x
(the shared state with the deciding ferry committed to its next node), computed on
the **joint continuation**: every ferry flies to the node it is bound for and then
follows its ρ from that node's next phase. On that timeline of visits (of all K
ferries, up to the horizon H where e^{−βH} = 1e−3)

    ψ₁ = c Σ_ij waiting_ij g(d_ij)      d_ij: when the message at i reaches j (without
                                        hand-overs: the first visitor of i takes it)
    ψ₂ = c Σ_f Σ_j aboard_fj g(d_fj)    d_fj: when the message aboard f reaches j
    ψ₃ = −c · (discounted eq. 6 cost of the traffic not yet generated at each node, in
         the gaps between its visits)
    ψ₄ = 1
    with g(x) = (1 − e^{−βx}) / β and c = 1 / (F · mean_leg²) (as in
    :mod:`mavferry.learners.anchored`).

Under eq. 6 a message not delivered for τ seconds costs g(τ), so w = (−1, −1, 1, 0)
is the value of the fleet flying the reference from x on the expected-count model
(exact up to the horizon without hand-overs, close with them: below) — the learner
starts there (``warm=True``). The features do
not grow with N, and they see the *other* ferries: a node another ferry reaches soon
is cheap to leave, a node it has just emptied is worth little, and bunching up behind
another ferry makes ψ₃ worse — which is how ferries learn to spread out.

**Policy** (eq. 7 as a post-decision look-ahead): the ferry that arrives chooses
``argmax_k w·ψ(x_k)`` over its candidates k (ρ_f's successors of its node plus the
``candidates`` nearest nodes that ρ_f visits), where x_k is the state with it bound
for k, arriving after t_k, then following ρ_f from k's next phase; ε-greedy while
training. With a reference this is a policy-improvement step over the reference plan,
taken by each ferry when it reaches a node.

**Learning** (eq. 8/13 on the semi-MDP of the events): between the decision at event
n and the next event (any ferry's arrival) Δt later, the reward is eq. 6 over Δt for
all messages in the system, r = −∫₀^{Δt} (N₀ + F t) e^{−βt} dt, the discount e^{−βΔt}:

    δ = c r + e^{−βΔt} w·ψ(x_{n+1}) − w·ψ(x_n),   w ← w + α δ ψ(x_n) / ‖ψ(x_n)‖²

on Poisson counts (the environment is stochastic while training).

**Extraction** (:func:`extract_fleet`): the greedy policy rolled out on the
expected-count environment (deterministic) from the reference plan's positions at a
few start times, each ferry's visit sequence cut into its repeating cycle
(:func:`mavferry.core.route.find_period`, 3 repeats), its offset read off the
rollout clock. One cycle for all ferries is labelled ``td0 (learned, shared)``,
different cycles ``td0 (learned, routes)`` (hand-overs at shared nodes); a ferry that
never settles, or routes that together miss a node, are labelled (``unsettled``,
``misses-nodes``), never passed off as a cycle. The plan is scored by the fleet
referee (:func:`mavferry.dtn.fleet.fleet_ad`).

**Hand-overs** (``handover=True``, the default): nodes are stores, as in the fleet
referee. When a ferry leaves a node, each message there or aboard it goes with the
ferry or stays, whichever the joint continuation delivers sooner: a message at a node
takes the visitor (now or later) whose ride reaches its destination first, and one
aboard may be left once more at a node of its ferry's path for a later visitor there.
ψ is computed on that rule (suffix minima of the delivery times over each node's
visits), so w = (−1, −1, 1, 0) stays close to the reference's value (the environment
may hand a message over more than once; ``tests/test_fleet_learner.py`` bounds the
gap at 2 % on network1). ``handover=False``: a message rides the ferry that picked it
up, and ψ is exact up to the horizon — but a plan that relies on hand-overs is then
misjudged (docs/fleet.md). Partition plans are not used as warm starts.

With hand-overs and a shared reference (every lap equal) the continuation is periodic
once every ferry has reached the node it is bound for (at T*), so ψ₃ is summed over
the visits before T* + 2L plus the lap [T* + L, T* + 2L) times e^{−βL}/(1 − e^{−βL})
(exact, on a window of four laps); otherwise up to the horizon H.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from mavferry.core.route import Route, find_period
from mavferry.core.scenario import Scenario
from mavferry.dtn.fleet import FleetError, FleetPlan, fleet_ad
from mavferry.dtn.fleetsim import (
    FleetPolicy,
    FleetSim,
    FleetState,
    RefCycle,
    fleet_rollout,
    warm_up,
)
from mavferry.dtn.model import reward_integral
from mavferry.learners.common import LearningCurve, Progress
from mavferry.planners.baselines import best_cycle
from mavferry.planners.fleet import FLEET_STRATEGIES, check_fleet_size

#: Fleet strategies whose plans can warm-start the learner (one cycle shared by K ferries).
SHARED_STRATEGIES = ("shared", "shared-K", "shared-tsp")
#: The features' horizon H: e^{−βH} = HORIZON_DISCOUNT.
HORIZON_DISCOUNT = 1e-3
#: A delivery time standing for "not within the continuation" (hand-over features).
NEVER_S = 1e7


@dataclass(frozen=True)
class FleetTD0Config:
    """Hyperparameters of :func:`train` (the anchored td0's, docs/learners.md, unless noted)."""

    episodes: int = 20
    """Training episodes; 0: no training (the greedy policy at the warm-start weights: the
    pure policy-improvement step over the reference plan)."""
    max_steps: int = 200
    """Decisions per episode, all ferries together (one per arrival)."""
    alpha: float = 0.3
    """Initial step size α of the ‖ψ‖²-normalised TD(0) step (Table I: 0.3)."""
    epsilon: float = 0.3
    """Initial exploration rate ε (Table I: 0.3): a uniformly random candidate."""
    beta: float = 0.001
    """β (1/s) of eq. 6 and of the discount e^{−βt} (the anchored learner's ``anchor_beta``;
    Table I's 0.01 makes the look-ahead myopic, docs/learners.md)."""
    decay: float = 0.5
    """Factor applied to α and ε at each decay point (Algorithm 3: 0.5)."""
    decay_every: float = 0.2
    """Decay points as a fraction of the episodes (Algorithm 3: every 20 %)."""
    candidates: int = 10
    """Actions of a ferry at node v: its reference's successors of v plus this many nearest
    nodes (that its reference visits)."""
    warm: bool = True
    """Start from w = (−1, −1, 1, 0), the reference plan's exact value; False: from zero."""
    handover: bool = True
    """Messages change ferries at nodes: a message at a node boards the ferry (now or later)
    whose continuation delivers it first, and one aboard may be left once at a node of its
    ferry's path for a later visitor (as the fleet referee's earliest-arrival routing, up to
    that one hand-over); False: a message rides the ferry that picked it up."""
    starts: int = 4
    """Extraction: rollouts from the reference positions at this many evenly spread times."""
    seed: int = 0
    """Seeds the environment's Poisson traffic, its random start times and ε-greedy."""

    def __post_init__(self) -> None:
        if self.episodes < 0 or self.max_steps < 1 or self.starts < 1 or self.candidates < 1:
            raise ValueError("need episodes >= 0, max_steps >= 1, starts >= 1, candidates >= 1")
        if not 0 < self.alpha <= 1 or not 0 <= self.epsilon <= 1 or not self.beta > 0:
            raise ValueError("need 0 < alpha <= 1, 0 <= epsilon <= 1, beta > 0")


# --------------------------------------------------------------------------- reference


def reference_plan(scenario: Scenario, k: int, *, seed: int = 0) -> FleetPlan:
    """The warm start: the shared fleet strategy (:data:`SHARED_STRATEGIES`) with the lowest
    fleet AD for K ferries."""
    check_fleet_size(scenario, k)
    best = best_cycle(scenario, seed=seed)
    plans = [FLEET_STRATEGIES[s](scenario, k, seed=seed, best=best) for s in SHARED_STRATEGIES]
    return min(plans, key=lambda p: fleet_ad(scenario, p).ad_s)


# --------------------------------------------------------------------------- the agent


@dataclass(frozen=True)
class _Timeline:
    """One ferry's continuation: visit completion times, nodes, Σ_j λ_ij e^{−β R_j} of the
    ride after each visit, the ferry and its phase per visit."""

    t: np.ndarray
    nodes: np.ndarray
    e_ride: np.ndarray
    ferry: np.ndarray
    phases: np.ndarray
    deliver: np.ndarray | None = None
    """(visits, N): completion of the ferry's next visit of j after each visit (hand-overs)."""

    def first_delivery(self, ride_s: np.ndarray) -> np.ndarray:
        """(N,) when the ferry first reaches each node on this continuation."""
        n = ride_s.shape[1]
        return self.t[0] + np.where(np.arange(n) == self.nodes[0], 0.0, ride_s[self.phases[0]])


class FleetTD0Agent:
    """V(x, w) = w·ψ(x) on the joint-continuation features (module docstring), one weight
    vector for every ferry."""

    algo = "td0"

    def __init__(
        self,
        scenario: Scenario,
        plan: FleetPlan,
        *,
        beta: float = 0.001,
        candidates: int = 10,
        warm: bool = True,
        handover: bool = True,
    ) -> None:
        self.scenario = scenario
        self.plan = plan
        self.handover = handover
        self.beta = beta
        n = scenario.n
        self.rates = scenario.rate_matrix
        self.legs = np.asarray(scenario.leg_time_s, dtype=float)
        mean_leg = float(self.legs.sum() / (n * (n - 1)))
        self.reward_scale = 1.0 / (scenario.total_rate * mean_leg**2)
        self.horizon_s = math.log(1.0 / HORIZON_DISCOUNT) / beta
        idx = plan.indices(scenario)
        self.refs = [RefCycle.of(scenario, r, self.horizon_s) for r in idx]
        self.w = np.array([-1.0, -1.0, 1.0, 0.0]) if warm else np.zeros(4)
        self.out_rate = self.rates.sum(axis=1)
        # visits covering the horizon from any phase; Σ_j λ_ij e^{−β R_pj} per unrolled visit
        self.spans = [len(r.unrolled_nodes) - r.m for r in self.refs]
        laps = [r.lap_s for r in self.refs]
        periodic = handover and all(abs(x - laps[0]) <= 1e-9 * laps[0] for x in laps)
        self.period_s: float | None = laps[0] if periodic else None
        """Equal laps (a shared reference): ψ with hand-overs sums one lap of the periodic
        schedule as a geometric series instead of the visits up to the horizon."""
        self.e_ride = []
        for r in self.refs:
            e = (self.rates[r.nodes] * np.exp(-beta * r.ride_s)).sum(axis=1)
            self.e_ride.append(np.tile(e, len(r.unrolled_nodes) // r.m))
        order = np.argsort(np.where(np.eye(n, dtype=bool), np.inf, self.legs), axis=1)
        self.cand: list[list[np.ndarray]] = []
        for ref in self.refs:
            on = set(ref.nodes.tolist())
            per_node = [
                set([int(u) for u in order[v] if int(u) in on and int(u) != v][:candidates])
                for v in range(n)
            ]
            for p in range(ref.m):
                per_node[int(ref.nodes[p])].add(int(ref.nodes[(p + 1) % ref.m]))
            self.cand.append([np.array(sorted(c), dtype=np.intp) for c in per_node])

    def _g(self, x: np.ndarray) -> np.ndarray:
        return -np.expm1(-self.beta * x) / self.beta

    # ---- features -----------------------------------------------------------------------
    def _timeline(self, g: int, eta: float, phase: int, until_s: float | None = None) -> _Timeline:
        """Ferry g's continuation: its visits from completing visit ``phase`` after ``eta``,
        then its reference cycle, far enough to cover the horizon (or up to ``until_s``)."""
        ref = self.refs[g]
        span = self.spans[g]
        if until_s is not None:
            rel = ref.unrolled_s[phase : phase + span] - ref.unrolled_s[phase]
            span = max(1, int(np.searchsorted(rel, until_s - eta, side="right")))
        t = eta + ref.unrolled_s[phase : phase + span] - ref.unrolled_s[phase]
        nodes = ref.unrolled_nodes[phase : phase + span]
        e_ride = self.e_ride[g][phase : phase + span]
        phases = (phase + np.arange(span)) % ref.m
        deliver = t[:, None] + ref.ride_s[phases] if self.handover else None
        return _Timeline(t, nodes, e_ride, np.full(span, g, dtype=np.intp), phases, deliver)

    def _until(self, s: FleetState, f: int | None) -> float | None:
        """With a periodic reference and hand-overs: the end of the window ψ needs (every
        ferry's first arrival, then four laps; module docstring), else None (the horizon)."""
        if self.period_s is None:
            return None
        first = float(s.eta_s.max())
        if f is not None:
            first = max(first, float(self.legs[int(s.target[f])].max()))
        return first + 4 * self.period_s

    def _state_timelines(self, s: FleetState, until_s: float | None = None) -> list[_Timeline]:
        return [
            self._timeline(g, float(s.eta_s[g]), int(s.phase[g]), until_s)
            for g in range(len(self.refs))
        ]

    def _psi(self, s: FleetState, lines: Sequence[_Timeline]) -> np.ndarray:
        """ψ on the joint continuation ``lines`` (one timeline per ferry)."""
        n, b = self.scenario.n, self.beta
        ids = np.arange(n)
        aboard_cost = 0.0
        for g, tl in enumerate(lines):
            # aboard: delivered at ferry g's first visit of j on its continuation
            first = tl.t[0] + np.where(ids == tl.nodes[0], 0.0, self.refs[g].ride_s[tl.phases[0]])
            aboard_cost += float(s.aboard[g] @ self._g(first))
        times = np.concatenate([tl.t for tl in lines])
        nodes = np.concatenate([tl.nodes for tl in lines])
        order = np.lexsort((times, nodes))
        times, nodes = times[order], nodes[order]
        e_ride = np.concatenate([tl.e_ride for tl in lines])[order]
        new_node = np.concatenate(([True], nodes[1:] != nodes[:-1]))
        prev = np.where(new_node, 0.0, np.concatenate(([0.0], times[:-1])))
        # waiting now: picked up at the first visit of its node, rides that ferry to j
        firsts = order[np.flatnonzero(new_node)]
        ferries = np.concatenate([tl.ferry for tl in lines])[firsts]
        phases = np.concatenate([tl.phases for tl in lines])[firsts]
        t_first = np.concatenate([tl.t for tl in lines])[firsts]
        at = np.concatenate([tl.nodes for tl in lines])[firsts]
        rides = np.stack(
            [self.refs[int(g)].ride_s[int(p)] for g, p in zip(ferries, phases, strict=True)]
        )
        wait_cost = float((s.waiting[at] * self._g(t_first[:, None] + rides)).sum())
        # traffic born at node i in (prev, t]: Σ_j λ_ij ∫ (e^{−βs} − e^{−β(t + R_j)})/β ds
        born = (np.exp(-b * prev) - np.exp(-b * times)) / b**2
        ride = (times - prev) * np.exp(-b * times) * e_ride / b
        future = float((self.out_rate[nodes] * born - ride).sum())
        c = self.reward_scale
        return np.array([wait_cost * c, aboard_cost * c, -future * c, 1.0])

    def _psi_handover(
        self, s: FleetState, lines: Sequence[_Timeline], f: int | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """ψ with hand-overs on the joint continuation, and which destinations the deciding
        ferry ``f`` should take along (module docstring). A message at a node boards the
        visitor (now or later) that delivers it first; a message aboard may also be left
        once at a node of its ferry's path for a later visitor there."""
        b, kf = self.beta, len(lines)
        firsts_by = [
            tl.first_delivery(self.refs[g].ride_s) for g, tl in enumerate(lines)
        ]  # own deliveries
        parts_t = [tl.t for tl in lines]
        parts_i = [tl.nodes for tl in lines]
        parts_g = [tl.ferry for tl in lines]
        parts_d = [tl.deliver for tl in lines]
        if f is not None:  # the deciding ferry's exchange now, at its node
            parts_t.append(np.zeros(1))
            parts_i.append(np.array([int(s.target[f])], dtype=np.intp))
            parts_g.append(np.array([f], dtype=np.intp))
            parts_d.append(firsts_by[f][None, :])
        times = np.concatenate(parts_t)
        nodes = np.concatenate(parts_i)
        ferries = np.concatenate(parts_g)
        deliver = np.minimum(np.concatenate([d for d in parts_d if d is not None]), NEVER_S)
        order = np.lexsort((times, nodes))
        times, nodes, ferries, deliver = times[order], nodes[order], ferries[order], deliver[order]
        new_node = np.concatenate(([True], nodes[1:] != nodes[:-1]))
        last = np.concatenate((new_node[1:], [True]))
        seg = np.cumsum(new_node) - 1
        # best[p, j]: the earliest delivery by a visitor of the node at visit p or later
        off = seg[:, None] * (10 * NEVER_S)  # a later node's segment never leaks back
        best = np.minimum.accumulate((deliver + off)[::-1], axis=0)[::-1] - off
        after = np.where(last[:, None], NEVER_S, np.roll(best, -1, axis=0))
        at = np.flatnonzero(new_node)
        p0 = -1
        if f is not None:  # the exchange now is the first visit of the ferry's node (time 0)
            p0 = int(at[int(np.flatnonzero(nodes[at] == int(s.target[f]))[0])])
        later = np.ones(len(times), dtype=bool)
        if p0 >= 0:
            later[p0] = False
        # aboard ferry g: its own delivery, or left at a later node of its path for a
        # later visitor there (for the deciding ferry: not at its node now — that is `after`)
        carried = [
            np.minimum(firsts_by[g], after[(ferries == g) & later].min(axis=0, initial=NEVER_S))
            for g in range(kf)
        ]
        aboard_cost = sum(float(s.aboard[g] @ self._g(carried[g])) for g in range(kf) if g != f)
        held = s.waiting[nodes[at]].copy()
        value = best[at]
        board = None
        if f is not None:
            row = int(np.flatnonzero(at == p0)[0])
            value[row] = np.minimum(best[p0], carried[f])
            held[row] = held[row] + s.aboard[f]
            board = carried[f] <= after[p0]
        wait_cost = float((held * self._g(value)).sum())
        prev = np.where(new_node, 0.0, np.concatenate(([0.0], times[:-1])))
        born = (np.exp(-b * prev) - np.exp(-b * times)) / b**2
        lam = self.rates[nodes]
        ride = (times - prev)[:, None] * np.exp(-b * best) / b
        term = (lam * (born[:, None] - ride)).sum(axis=1)
        if self.period_s is None:
            future = float(term.sum())
        else:  # periodic from every ferry's first arrival on: one lap stands for all later ones
            lap = self.period_s
            # the block [T* + L, T* + 2L) holds one lap of visits; a visit on its edges (the
            # ferry that arrives last, at T* + L and T* + 2L) must fall in exactly once
            t_star = max(float(tl.t[0]) for tl in lines) - 1e-6 * lap
            block = (times >= t_star + lap) & (times < t_star + 2 * lap)
            q = math.exp(-b * lap)
            future = float(term[times < t_star + 2 * lap].sum() + term[block].sum() * q / (1 - q))
        c = self.reward_scale
        return np.array([wait_cost * c, aboard_cost * c, -future * c, 1.0]), board

    def features(self, s: FleetState, f: int | None = None, k: int | None = None) -> np.ndarray:
        """ψ of the post-decision state: ``s`` with ferry ``f`` (at its target) bound for
        ``k`` (None: ``s`` as it is, every ferry bound for its target)."""
        return self.evaluate(s, f, k)[0]

    def evaluate(
        self, s: FleetState, f: int | None = None, k: int | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(ψ of the post-decision state, the destinations ferry ``f`` takes along: None
        without hand-overs)."""
        until = self._until(s, f)
        lines = self._state_timelines(s, until)
        if f is not None and k is not None:
            lines[f] = self._bound_for(s, f, k, until)
        if self.handover:
            return self._psi_handover(s, lines, f)
        return self._psi(s, lines), None

    def _bound_for(self, s: FleetState, f: int, k: int, until_s: float | None = None) -> _Timeline:
        v = int(s.target[f])
        ph = int(self.refs[f].next_phase[int(s.phase[f]), k])
        return self._timeline(f, float(self.legs[v, k]), ph, until_s)

    def q_values(
        self, s: FleetState, f: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray | None]]:
        """(candidates k of ferry f at its node, w·ψ(x_k) for each, the ψ(x_k) rows, the
        messages it takes along for each)."""
        cand = self.cand[f][int(s.target[f])]
        until = self._until(s, f)
        lines = self._state_timelines(s, until)
        psis, boards = [], []
        for k in cand:
            lines[f] = self._bound_for(s, f, int(k), until)
            if self.handover:
                psi, board = self._psi_handover(s, lines, f)
            else:
                psi, board = self._psi(s, lines), None
            psis.append(psi)
            boards.append(board)
        psi_all = np.array(psis)
        return cand, psi_all @ self.w, psi_all, boards

    def reference_policy(self, s: FleetState, f: int) -> int:
        """Ferry f's next node on its reference cycle (the warm-up before the policy acts)."""
        ref = self.refs[f]
        return int(ref.nodes[(int(s.phase[f]) + 1) % ref.m])

    def policy(self, s: FleetState, f: int) -> int:
        """Greedy choice of ferry f (ties: the lowest node index)."""
        cand, q, _, _ = self.q_values(s, f)
        return int(cand[int(np.argmax(q))])

    def route(self, s: FleetState, f: int, k: int) -> np.ndarray | None:
        """The destinations ferry f takes along when it flies to k (None: no hand-overs)."""
        return self.evaluate(s, f, k)[1] if self.handover else None

    def update(self, psi: np.ndarray, target: float, alpha: float) -> float:
        """Eq. 13, normalised: w ← w + α δ ψ / ‖ψ‖²; returns δ."""
        delta = target - float(self.w @ psi)
        self.w += alpha * delta * psi / float(psi @ psi)
        return delta


# --------------------------------------------------------------------------- extraction


@dataclass(frozen=True)
class FleetExtraction:
    """The K cycles a fleet policy flies, and how they were found."""

    plan: FleetPlan
    """The routes (canonical rotation) and offsets read off the rollout clock."""
    how: str
    """``"cycles"`` (every ferry settled into a repeating cycle, the routes together visit
    every node), ``"unsettled"`` (some ferry never settled: its route is the last window
    of its rollout visiting what its tail visits, not a cycle it flies) or
    ``"misses-nodes"`` (the routes together miss a node: AD infinite, never to be flown)."""
    settled: tuple[bool, ...]
    """Per ferry: its visit sequence ends in a cycle repeated ≥ 3 times."""
    ad_s: float
    """Fleet referee's AD of ``plan`` (inf for ``misses-nodes``)."""
    missing: tuple[str, ...] = ()
    """Node ids no route visits."""
    start_s: float = 0.0
    """The rollout's start time on the reference plan's clock."""

    @property
    def shared(self) -> bool:
        """True when every ferry flies the same cycle."""
        return len({r.nodes for r in self.plan.routes}) == 1


def _cycle_of(visits: list[tuple[int, float]], ids: Sequence[str]) -> tuple[list[int], float, bool]:
    """(cycle as node indices, completion time of its first visit, settled) of one ferry."""
    seq = [v for v, _ in visits]
    cycle = find_period(seq, min_repeats=3)
    if cycle is not None:
        m = len(cycle)
        # the canonical rotation (by node id) and its latest full lap in the rollout
        rot = min((cycle[a:] + cycle[:a] for a in range(m)), key=lambda c: [ids[x] for x in c])
        for a in range(len(seq) - m, -1, -1):
            if seq[a : a + m] == rot:
                return rot, visits[a][1], True
    tail = seq[len(seq) // 2 :]
    want = set(tail)
    # the last window of the tail that visits everything the tail visits, as a cycle
    for a in range(len(tail) - len(want), -1, -1):
        for b in range(a + len(want), len(tail) + 1):
            win = tail[a:b]
            if set(win) == want and win[0] != win[-1]:
                off = len(seq) - len(tail) + a
                return win, visits[off][1], False
    return tail[-2:], visits[-2][1], False


def plan_from_rollout(
    scenario: Scenario, visits: list[list[tuple[int, float]]], start_s: float = 0.0
) -> FleetExtraction:
    """The fleet plan of a rollout: each ferry's cycle and offset, labelled and scored."""
    routes, offsets, settled = [], [], []
    for per_ferry in visits:
        cycle, t_first, ok = _cycle_of(per_ferry, scenario.ids)
        routes.append(Route.from_indices(scenario, cycle))
        offsets.append(t_first)
        settled.append(ok)
    # offsets relative to the earliest ferry's (a common shift changes no delay), mod each lap
    base = min(offsets)
    offsets = [(o - base) % r.lap_time_s(scenario) for o, r in zip(offsets, routes, strict=True)]
    covered = {v for r in routes for v in r.nodes}
    missing = tuple(i for i in scenario.ids if i not in covered)
    shared = len({r.nodes for r in routes}) == 1
    kind = "shared" if shared else "routes"
    plan = FleetPlan(tuple(routes), tuple(offsets), f"td0 (learned, {kind})")
    if missing:
        return FleetExtraction(plan, "misses-nodes", tuple(settled), math.inf, missing, start_s)
    try:
        ad = fleet_ad(scenario, plan).ad_s
    except FleetError:
        ad = math.inf
    how = "cycles" if all(settled) else "unsettled"
    return FleetExtraction(plan, how, tuple(settled), ad, (), start_s)


def extract_fleet(
    scenario: Scenario,
    agent: FleetTD0Agent,
    *,
    starts: int = 4,
    policy: FleetPolicy | None = None,
) -> FleetExtraction:
    """Roll the greedy policy out on the expected-count environment from the reference
    plan's positions at ``starts`` evenly spread times (empty buffers, then one longest lap
    of the reference plan to fill them: :func:`warm_up`), each long enough
    for four laps of the longest cycle searched (2N + 2 visits) per ferry after a warm-up;
    keep the best plan: settled and covering first, then the lowest fleet AD."""
    n = scenario.n
    steps = max(60, 4 * (2 * n + 2) + 2 * n)
    sim = FleetSim(scenario, agent.refs, None, handover=agent.handover)
    lap = max(r.lap_s for r in agent.refs)
    pol = policy or agent.policy
    cands = []
    for i in range(starts):
        t0 = i * lap / starts
        visits = fleet_rollout(
            sim, pol, agent.plan.offsets_s, t0, steps, router=agent.route,
            warmup=agent.reference_policy, warmup_s=lap,
        )  # fmt: skip
        cands.append(plan_from_rollout(scenario, visits, t0))
    rank = {"cycles": 0, "unsettled": 1, "misses-nodes": 2}
    return min(cands, key=lambda e: (rank[e.how], e.ad_s))


# --------------------------------------------------------------------------- training


@dataclass(frozen=True)
class FleetTrainResult:
    """A finished K-ferry training run."""

    scenario: Scenario
    uavs: int
    config: dict[str, Any]
    reference: FleetPlan
    """The warm start (the planners' best shared plan)."""
    reference_ad_s: float
    extraction: FleetExtraction
    weights: tuple[float, ...]
    train_s: float
    """Wall time: the reference's planning, the training and the extraction."""
    curve: LearningCurve = field(default_factory=LearningCurve)
    steps: int = 0
    algo: str = "td0"
    """The fleet learner's name in :data:`mavferry.learners.registry.FLEET_LEARNERS`."""

    @property
    def plan(self) -> FleetPlan:
        """The learned fleet plan."""
        return self.extraction.plan

    @property
    def ad_s(self) -> float:
        """Fleet referee's AD of the learned plan."""
        return self.extraction.ad_s

    def warning(self) -> str | None:
        """A line for the table when the learned plan must not be flown as it is."""
        ex = self.extraction
        if ex.how == "misses-nodes":
            return (
                f"warning: the learned fleet plan never visits {', '.join(ex.missing)}: "
                "AD infinite, it must not be flown"
            )
        if ex.how == "unsettled":
            who = ", ".join(str(f + 1) for f, ok in enumerate(ex.settled) if not ok)
            return (
                f"warning: ferry {who} never settled into a cycle: its route is the last "
                "window of its rollout, not a cycle the policy flies"
            )
        return None


def train(
    cfg: FleetTD0Config,
    scenario: Scenario,
    *,
    uavs: int,
    reference: FleetPlan | None = None,
    reference_s: float = 0.0,
    progress: Progress | None = None,
) -> FleetTrainResult:
    """Decentralised TD(0) for ``uavs`` ferries (module docstring). ``reference``: the warm
    start (default :func:`reference_plan`, its time counted in ``train_s``; a given one
    counts ``reference_s``)."""
    check_fleet_size(scenario, uavs)
    t_all = time.perf_counter()
    if reference is None:
        reference = reference_plan(scenario, uavs, seed=cfg.seed)
    if reference.k != uavs:
        raise FleetError(f"reference plan has {reference.k} routes for {uavs} ferries")
    agent = FleetTD0Agent(
        scenario, reference, beta=cfg.beta, candidates=cfg.candidates, warm=cfg.warm,
        handover=cfg.handover,
    )  # fmt: skip
    rng = np.random.default_rng(cfg.seed)
    sim = FleetSim(scenario, agent.refs, rng, handover=cfg.handover)
    lap = max(r.lap_s for r in agent.refs)
    c, beta, total = agent.reward_scale, cfg.beta, scenario.total_rate
    alpha, eps = cfg.alpha, cfg.epsilon
    every = max(1, round(cfg.episodes * cfg.decay_every))
    curve = LearningCurve()
    for ep in range(cfg.episodes):
        if ep > 0 and ep % every == 0:
            alpha, eps = alpha * cfg.decay, eps * cfg.decay
        s = sim.reset(reference.offsets_s, float(rng.uniform(0.0, lap)))
        warm_up(sim, s, agent.reference_policy, lap, agent.route)
        psi_prev: np.ndarray | None = None
        ret = 0.0
        for _ in range(cfg.max_steps):
            f, dt, n0 = sim.advance(s)
            cand, q, psis, boards = agent.q_values(s, f)
            explore = rng.random() < eps
            pick = int(rng.integers(len(cand))) if explore else int(np.argmax(q))
            k, psi = int(cand[pick]), psis[pick]
            if psi_prev is not None:  # TD(0) on the previous decision: eq. 6 over Δt
                r = -reward_integral(n0, total, dt, beta)
                target = r * c + math.exp(-beta * dt) * float(agent.w @ psi)
                agent.update(psi_prev, target, alpha)
                ret += r
            sim.commit(s, f, k, boards[pick])
            psi_prev = psi
        curve.add(ret, [], eps)
        if progress is not None:
            progress(ep + 1, cfg.episodes, eps, ret)
    extraction = extract_fleet(scenario, agent, starts=cfg.starts)
    ref_ad = fleet_ad(scenario, reference).ad_s
    return FleetTrainResult(
        scenario=scenario,
        uavs=uavs,
        config=asdict(cfg),
        reference=reference,
        reference_ad_s=ref_ad,
        extraction=extraction,
        weights=tuple(float(x) for x in agent.w),
        train_s=time.perf_counter() - t_all + reference_s,
        curve=curve,
        steps=cfg.episodes * cfg.max_steps,
    )


__all__ = [
    "SHARED_STRATEGIES",
    "FleetExtraction",
    "FleetTD0Agent",
    "FleetTD0Config",
    "FleetTrainResult",
    "extract_fleet",
    "plan_from_rollout",
    "reference_plan",
    "train",
]
