"""Non-learning online controllers: the oracle fixed cycle and the cycle re-searched every lap.

- :func:`fixed_controller`: the best cycle (:func:`mavferry.planners.baselines.best_cycle`)
  planned on the true long-run mean rates (:func:`mavferry.dtn.traffic.mean_rates`), flown
  for ever whatever happens: the *oracle fixed cycle*.
- :class:`ReplanController`: at the end of every lap of its current cycle (and at once
  when the next planned node is believed down, or a node is believed back up) it
  re-searches the cycle on the current belief: the believed rates λ̂ and the nodes believed
  up. The search is :func:`mavferry.timing.search.search_cycles` on the analytic AD of the
  live nodes: exhaustive over short cycles where (m-1)^L ≤ ``exhaustive_limit``, then
  steepest descent from the incumbent and the oracle cycle (restricted to the live nodes;
  round robin when neither visits them all), no random restarts: a few milliseconds a lap, not the 1.4 s of the
  full search (a full-strength search per rate pattern was tried and did worse on
  network4-onoff, docs/adaptive.md).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.online import Belief, CycleController, OnlineSim
from mavferry.dtn.traffic import mean_rates, mean_scenario
from mavferry.planners.baselines import best_cycle
from mavferry.timing.cycles import analytic_ad_idx
from mavferry.timing.search import search_cycles


def oracle_cycle(scenario: Scenario, leg_time_s: np.ndarray | None = None) -> Route:
    """The best cycle on the true long-run mean rates (outages left out); cached per scenario
    and legs (the search is deterministic and takes about a second). ``leg_time_s``: the legs
    the ferry flies (default the scenario's, d/v + hover; e.g. a multicopter's from a stop to
    a stop, :func:`mavferry.dtn.online.stop_to_stop_legs`)."""
    if leg_time_s is not None and np.array_equal(leg_time_s, scenario.leg_time_s):
        leg_time_s = None  # the scenario's own legs: its cached oracle, searched once
    key = None if leg_time_s is None else np.asarray(leg_time_s, dtype=float).tobytes()
    return _oracle_cycle(scenario, key)


@functools.lru_cache(maxsize=32)
def _oracle_cycle(scenario: Scenario, legs_key: bytes | None) -> Route:
    n = scenario.n
    legs = None if legs_key is None else np.frombuffer(legs_key, dtype=float).reshape(n, n)
    return best_cycle(mean_scenario(scenario), leg_time_s=legs)


def regime_cycle_ad(
    scenario: Scenario, *, samples: int | None = None, seed: int = 0
) -> tuple[float, float]:
    """What knowing the on/off state can buy a cyclic ferry, in the fluid limit (``onoff`` only).

    Sources switch independently, so the regime S (the set of sources on) has the stationary
    probability P(S) = Π_{i∈S} p_on Π_{i∉S} (1 − p_on) and the rates λ_ij (1 if i ∈ S else
    off_factor). A clairvoyant ferry flying, in every regime, that regime's best cycle with
    no switching cost delivers the volume-weighted

        AD_regime = Σ_S P(S) F_S AD*(S) / Σ_S P(S) F_S,

    AD*(S) the analytic AD of the best cycle for S (the search of
    :func:`mavferry.planners.baselines.best_cycle`, no random restarts). Returns
    (AD_regime, the oracle cycle's AD under the same weighting) in seconds. The sum runs
    over all 2^N regimes, or, with ``samples``, over that many regimes drawn from P(S)
    (seeded; each weighs 1/samples: the Monte Carlo estimate of both sums, for networks
    whose 2^N regimes are too many to search).
    """
    tr = scenario.traffic
    if tr.model != "onoff":
        raise ValueError(f"{scenario.name}: regimes exist only under onoff traffic")
    base = np.asarray(scenario.rate_matrix)
    oracle = oracle_cycle(scenario).validate(scenario)
    legs = np.asarray(scenario.leg_time_s)
    if samples is None:
        regimes: Iterable[tuple[tuple[bool, ...], float]] = (
            (on, float(np.prod(np.where(on, tr.p_on, 1.0 - tr.p_on))))
            for on in itertools.product((False, True), repeat=scenario.n)
        )
    else:
        if samples < 1:
            raise ValueError(f"samples: {samples}, expected at least 1")
        rng = np.random.default_rng([seed, 2627])
        regimes = (
            (tuple(bool(x) for x in rng.random(scenario.n) < tr.p_on), 1.0 / samples)
            for _ in range(samples)
        )
    searched: dict[tuple[bool, ...], tuple[float, float]] = {}  # regime → (AD*, AD oracle)
    num = num_fixed = den = 0.0
    for on, p in regimes:
        rates = base * np.where(on, 1.0, tr.off_factor)[:, None]
        volume = float(rates.sum())
        if p == 0.0 or volume == 0.0:
            continue
        if on not in searched:
            sc = dataclasses.replace(
                scenario, rates=tuple(tuple(float(x) for x in r) for r in rates)
            )
            best = best_cycle(sc, restarts=0, exhaustive_limit=5000).validate(sc)
            searched[on] = (
                analytic_ad_idx(legs, rates, best),
                analytic_ad_idx(legs, rates, oracle),
            )
        num += p * volume * searched[on][0]
        num_fixed += p * volume * searched[on][1]
        den += p * volume
    return num / den, num_fixed / den


def fixed_controller(scenario: Scenario, route: Route | None = None) -> CycleController:
    """Fly ``route`` (default: :func:`oracle_cycle`) for ever."""
    r = route or oracle_cycle(scenario)
    return CycleController(r.validate(scenario), name="fixed")


def _restrict(cycle: list[int], live: list[int]) -> list[int]:
    """The cycle with the dead nodes left out and repeated consecutive visits merged,
    as indices into ``live``."""
    where = {node: k for k, node in enumerate(live)}
    out: list[int] = []
    for node in cycle:
        if node in where and (not out or out[-1] != where[node]):
            out.append(where[node])
    while len(out) > 1 and out[0] == out[-1]:
        out.pop()
    return out


def _same_cycle(a: list[int], b: list[int]) -> bool:
    """``a`` is a rotation of ``b``."""
    return len(a) == len(b) and any(a == b[k:] + b[:k] for k in range(len(b)))


class ReplanController:
    """The cycle re-searched every lap on the current belief (module docstring)."""

    name = "replan"

    def __init__(self, initial: list[int], *, exhaustive_limit: int = 100) -> None:
        self.initial = list(initial)
        self.exhaustive_limit = exhaustive_limit
        self.plan: list[int] = list(initial)
        self._k = 0
        self._live: tuple[int, ...] = ()
        self.replans = 0

    def reset(self, sim: OnlineSim) -> None:
        """Start on the initial cycle."""
        self.legs = sim.legs
        self.plan = list(self.initial)
        self._k = self.plan.index(sim.pos) if sim.pos in self.plan else -1
        self._live = tuple(range(sim.n))
        self.replans = 0

    def _search(self, b: Belief) -> None:
        live = [i for i in range(len(b.down)) if not b.down[i]]
        self._live = tuple(live)
        self.replans += 1
        m = len(live)
        if m < 2:
            self.plan = live or [b.pos]
            self._k = 0
            return
        legs = self.legs[np.ix_(live, live)]
        rates = b.rates[np.ix_(live, live)]
        starts: list[list[int]] = []
        for cand in (_restrict(self.plan, live), _restrict(self.initial, live)):
            if len(set(cand)) == m and not any(_same_cycle(cand, s) for s in starts):
                starts.append(cand)
        starts = starts or [list(range(m))]
        if rates.sum() > 0:
            _, best = search_cycles(
                lambda idx: analytic_ad_idx(legs, rates, idx), m, starts,
                max_len=2 * m + 2, exhaustive_limit=self.exhaustive_limit, restarts=0, seed=0,
            )  # fmt: skip
        else:
            best = starts[0]
        plan = [live[k] for k in best]
        if _same_cycle(plan, self.plan) and 0 <= self._k < len(self.plan):
            return  # the same cycle: keep flying it from where the ferry is in it
        # continue from the ferry's node, at the visit that follows the node it came from
        hits = [p for p in range(len(plan)) if plan[p] == b.pos]
        if hits:
            p = next((q for q in hits if plan[q - 1] == b.prev), hits[0])
            plan = plan[p:] + plan[:p]
            self._k = 0
        else:
            self._k = -1
        self.plan = plan

    def decide(self, belief: Belief) -> int:
        """The next visit of the plan, re-searched at a lap's end or when the live set changes."""
        live = tuple(i for i in range(len(belief.down)) if not belief.down[i])
        nxt = (self._k + 1) % len(self.plan)
        if nxt == 0 or live != self._live or belief.down[self.plan[nxt]]:
            self._search(belief)
            nxt = (self._k + 1) % len(self.plan)
        self._k = nxt
        return self.plan[nxt]


#: A visit index past every plan: "no such visit".
_NEVER = 1 << 40


@dataclass(frozen=True)
class CostModel:
    """What :func:`rollout_costs` integrates: the horizon T, the drain D past it, and the
    rates relaxing to ``mean_rates`` with time constant ``relax_s`` (None: held constant)."""

    horizon_s: float
    drain_s: float = 0.0
    mean_rates: np.ndarray | None = field(default=None, compare=False)
    relax_s: float | None = None


@dataclass(frozen=True)
class CycleTables:
    """Where every node's next visit is from each position p of the base cycle (L visits,
    N nodes), once per leg-time matrix, so that a plan's continuation "the cycle from
    position q" needs no search over its visits: ``nodes`` (L,) the node of each position;
    ``ahead`` (L, M) the nodes of the M visits after p (M reaches past T + D) and
    ``ahead_s`` their completion times after p's; ``occ`` (L, N) the position of node j's
    next visit after p (-1: none), ``steps`` how many visits on (``_NEVER``: none) and
    ``gap_s`` how long after (inf: none); ``ring`` (3, L + M) over positions p mod L: p,
    the visits to its node's next visit and back to its previous one; ``order`` (L, N) the
    nodes by ``gap_s`` and ``keys`` (L N,) the sorted gaps, row p offset by p ``band``."""

    nodes: np.ndarray
    ahead: np.ndarray
    ahead_s: np.ndarray
    occ: np.ndarray
    steps: np.ndarray
    gap_s: np.ndarray
    ring: np.ndarray
    order: np.ndarray
    keys: np.ndarray
    band: float

    @classmethod
    def build(cls, cycle: list[int], legs: np.ndarray, reach_s: float) -> CycleTables:
        """The tables of ``cycle`` on ``legs``; plans reach ``reach_s`` past their first visit."""
        c = np.asarray(cycle)
        lc = len(c)
        step = legs[c, np.roll(c, -1)]  # leg from visit q to visit q+1
        m = min(
            int(np.ceil(reach_s / max(float(step.min()), 1e-9))) + 1,
            (int(np.ceil(reach_s / float(step.sum()))) + 1) * lc,
        )
        q = np.arange(lc)[:, None]
        ahead = (q + 1 + np.arange(m)[None, :]) % lc
        hit = c[(q + 1 + np.arange(lc)) % lc][:, :, None] == np.arange(legs.shape[0])
        steps = np.where(hit.any(axis=1), hit.argmax(axis=1) + 1, _NEVER)
        back = (c[(q - 1 - np.arange(lc)) % lc] == c[:, None]).argmax(axis=1) + 1
        clock = np.concatenate([[0.0], np.cumsum(np.tile(step, 2))])
        gap = np.where(steps < _NEVER, clock[np.minimum(q + steps, 2 * lc)] - clock[q], np.inf)
        p, order, band = np.arange(lc + m) % lc, np.argsort(gap, axis=1), 4.0 * float(step.sum())
        keys = q * band + np.minimum(np.take_along_axis(gap, order, axis=1), band / 2.0)
        return cls(
            c,
            c[ahead],
            np.cumsum(step[(ahead - 1) % lc], axis=1),
            np.where(steps < _NEVER, (q + steps) % lc, -1),
            steps,
            gap,
            np.stack([p, steps[p, c[p]], back[p]]),
            order,
            keys.ravel(),
            band,
        )


def _window(table: np.ndarray, start: np.ndarray, width: int) -> np.ndarray:
    """(F, K, width), C-ordered: columns start[k] … start[k] + width − 1 of ``table`` (F, ·)."""
    return np.take(np.lib.stride_tricks.sliding_window_view(table, width, axis=1), start, axis=1)


class PlanCosts:
    """:func:`rollout_costs` on one belief, what every plan of a decision shares computed once.

    Each term of the cost is a visit's source row dotted with its delivery times d_j:
    (λ̄ · d), (w · d) and, relaxing, ((λ₀ − λ̄) · d). On a plan's continuation along the base
    cycle (:class:`CycleTables`) a visit at position p completed at t delivers to j at
    min(t + g_pj, T + D), so where t + max_j g_pj ≤ T + D the dot is t Σ_seen X_ij +
    (Σ_seen X_ij g_pj + (T + D) Σ_unseen X_ij) (seen: the live nodes of the cycle): two
    numbers per position, once per decision, instead of N delivery times per visit. Nearer
    T + D it is (T + D) Σ_j X_ij − (T + D − t) Σ_{j: g_pj ≤ T + D − t} X_ij
    + Σ_{same j} X_ij g_pj, from prefix sums over the nodes sorted by g_pj. The plans' first
    ``prefix`` visits are dotted with their delivery times found in the plan. The same sums
    in another order: equal to ~1e-15 relative."""

    def __init__(self, model: CostModel, belief: Belief, cycle: CycleTables | None = None) -> None:
        waiting, rates = belief.waiting, belief.rates
        self.t_gen = float(model.horizon_s)
        self.t_cap = self.t_gen + float(model.drain_s)
        self.live = ~np.asarray(belief.down, dtype=bool)
        self.relax = model.mean_rates is not None and model.relax_s is not None
        base = np.asarray(model.mean_rates if self.relax else rates, dtype=float)
        self.tau = float(model.relax_s or 0.0)
        # the rows dotted with the delivery times: base rates, waiting, relaxing part
        self.x = np.stack([base, waiting] + ([rates - base] if self.relax else []))
        self.x_sum = self.x.sum(axis=2)
        self.aboard, self.cycle = belief.aboard, cycle
        if cycle is not None:  # per position: slope and intercept of the dots, row sums, max gap
            seen = self.live & (cycle.steps[0] < _NEVER)
            c = cycle.nodes
            xc, g_seen = self.x[:, c], np.where(seen, cycle.gap_s, 0.0)  # built once, used twice
            gap = np.einsum("xpn,pn->xp", xc, g_seen)
            self.by_pos = np.vstack(
                [
                    (self.x * seen).sum(axis=2)[:, c],
                    gap + self.t_cap * (self.x * ~seen).sum(axis=2)[:, c],
                    self.x_sum[:, c],
                    np.where(seen, cycle.gap_s, -np.inf).max(axis=1)[None],
                ]
            )[:, cycle.ring[0]]
            # by position, over the nodes by gap: cumulative X_ij and X_ij g_pj (seen j)
            xs = np.take_along_axis(np.where(seen, xc, 0.0), cycle.order[None], axis=2)
            gs = np.take_along_axis(g_seen, cycle.order, axis=1)
            cum = np.cumsum(np.stack([xs, xs * gs]), axis=3)
            self.by_gap = np.concatenate([np.zeros((*cum.shape[:3], 1)), cum], axis=3)

    def costs(
        self, nodes: np.ndarray, times: np.ndarray, prefix: int, start: np.ndarray | None = None
    ) -> np.ndarray:
        """(K,) costs of the plans ``nodes``, ``times`` (K, S): the first ``prefix`` visits
        any, the rest the cycle from position start[k] on (without ``start``: all any)."""
        tc, tg = self.t_cap, self.t_gen
        s = max(int((times < tc).sum(axis=1).max()), 1)  # visits past T + D change nothing
        nodes, times = nodes[:, :s], np.ascontiguousarray(times[:, :s])
        p, rows = (s if start is None else min(prefix, s)), np.arange(nodes.shape[0])[:, None]
        start = None if p == s else start
        nxt, same, before = self._links(nodes, p, start)
        own = self.live[nodes] & (times < tc)
        v = np.where(own, np.minimum(times, tg), 0.0)
        a = np.where(own & (before >= 0), np.minimum(_at(times, before), tg), 0.0)
        first = own & (before < 0)
        end = np.zeros(nxt[:, 0].shape)  # each node's last visit before T + D (0: none)
        last = own & ~(_at(times, same) < tc)
        end[np.nonzero(last)[0], nodes[last]] = v[last]
        out = self._after(end) + self._deliver(times, rows, nxt[:, 0]) @ self.aboard
        if p:
            given = np.einsum(
                "xkpn,kpn->xkp",
                self.x[:, nodes[:, :p]],
                self._deliver(times, rows[:, :, None], nxt[:, 1:]),
            )
            out += self._gaps(v[:, :p], a[:, :p], first[:, :p], given, self.x_sum[:, nodes[:, :p]])
        need = own & ((a < tg) | first)  # the visits whose dots count (up to column e)
        e = int(np.flatnonzero(need.any(axis=0)).max(initial=p - 1)) + 1
        if start is not None and e > p:
            dots, src = self._cycle_dots(nodes, times, start, need[:, p:e], p)
            out += self._gaps(v[:, p:e], a[:, p:e], first[:, p:e], dots, src)
        return np.asarray(out, dtype=float)

    def _links(
        self, nodes: np.ndarray, p: int, start: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the plans' nodes are visited: ``nxt`` (K, p + 1, N) the index of node j's
        first visit at or after index r ≤ p, and for every visit the index of its node's
        next visit (``_NEVER``: none) and previous one (-1: none); the visits from p on are
        the cycle's from position start[k] (p = S without ``start``)."""
        (k, s), n, cyc = nodes.shape, self.live.size, self.cycle
        after = np.full((k, n), _NEVER)
        if cyc is not None and start is not None:  # the first visit at or after start[k]
            after = np.where(cyc.nodes[start][:, None] == np.arange(n), p, p + cyc.steps[start])
        nxt, same, before = after[:, None], np.zeros((k, 0), int), np.zeros((k, 0), int)
        if p:
            hit, idx = nodes[:, :p, None] == np.arange(n), np.arange(p)[:, None]
            later = np.minimum.accumulate(np.where(hit, idx, _NEVER)[:, ::-1], axis=1)[:, ::-1]
            nxt = np.concatenate([np.minimum(later, after[:, None]), after[:, None]], axis=1)
            prev = np.maximum.accumulate(np.where(hit, idx, -1), axis=1)
            same = np.take_along_axis(nxt[:, 1:], nodes[:, :p, None], axis=2)[..., 0]
            before = np.take_along_axis(prev[:, :-1], nodes[:, 1:p, None], axis=2)[..., 0]
            before = np.hstack([np.full((k, 1), -1), before])
        if cyc is None or start is None:
            return nxt, same, before
        _, nsame, back = _window(cyc.ring, start, s - p)
        m = np.arange(p, s)
        new = m - back < p  # a node's first visit on the cycle: after its last given one
        b = np.where(new, -1, m - back)
        for r in range(p):
            b = np.where(new & (nodes[:, p:] == nodes[:, r : r + 1]), r, b)
        return nxt, np.hstack([same, m + nsame]), np.hstack([before, b])

    def _cycle_dots(
        self, nodes: np.ndarray, times: np.ndarray, start: np.ndarray, need: np.ndarray, p: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(X, K, W) the dots of W = ``need``'s columns of visits from index p on, the
        cycle's from position start[k] (class docstring), and their row sums; where a
        delivery is capped at T + D and the dot is needed, its delivery times are found in
        the plan."""
        cyc, w = self.cycle, need.shape[1]
        assert cyc is not None
        win = _window(self.by_pos, start, w)
        x = len(self.x)
        dots = times[:, p : p + w] * win[:x] + win[x : 2 * x]
        kk, jj = np.nonzero(need & (times[:, p : p + w] + win[-1] > self.t_cap))
        if kk.size:  # Σ_j X_ij min(t + g_pj, T + D): the nodes reached by T + D by their gaps
            pos, left = (start[kk] + jj) % len(cyc.nodes), self.t_cap - times[kk, jj + p]
            cnt = np.searchsorted(cyc.keys, pos * cyc.band + left, side="right")
            cnt -= pos * self.live.size
            dots[:, kk, jj] = (
                self.t_cap * self.x_sum[:, nodes[kk, jj + p]]
                - left * self.by_gap[0][:, pos, cnt]
                + self.by_gap[1][:, pos, cnt]
            )
        return dots, win[2 * x : 3 * x]

    def _deliver(self, times: np.ndarray, rows: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Delivery times to every node j (last axis) at visit ``idx`` of plan ``rows``:
        capped at T + D, and T + D for a node down."""
        s = times.shape[1]
        t = np.where(idx < s, times[rows, np.minimum(idx, s - 1)], self.t_cap)
        return np.where(self.live, np.minimum(t, self.t_cap), self.t_cap)

    def _gaps(
        self, v: np.ndarray, a: np.ndarray, first: np.ndarray, dots: np.ndarray, src: np.ndarray
    ) -> np.ndarray:
        """(K,) the messages generated in each visit's gap (a, v] and, at a node's first
        visit, those waiting; ``dots`` (X, K, S) the visits' dots, ``src`` their row sums."""
        tc, tau = self.t_cap, self.tau
        seg = (v - a) * dots[0] - (v * v - a * a) / 2.0 * src[0]
        seg += np.where(first, dots[1] - tc * src[1], 0.0)
        if self.relax:
            ea, ev = np.exp(-a / tau), np.exp(-v / tau)
            seg += (
                tau * (ea - ev) * dots[2]
                + (tau * (v * ev - a * ea) + tau * tau * (ev - ea)) * src[2]
            )
        return np.asarray(seg.sum(axis=1))

    def _after(self, end: np.ndarray) -> np.ndarray:
        """(K,) the waiting messages counted to T + D where their node is never visited, and
        those generated after each node's last visit ``end`` (K, N) (before T: min(end, T))."""
        tg, tc, tau = self.t_gen, self.t_cap, self.tau
        out = tc * self.x_sum[1].sum() + ((tg - end) * tc - (tg**2 - end**2) / 2.0) @ self.x_sum[0]
        if self.relax:
            ea, et = np.exp(-end / tau), math.exp(-tg / tau)
            expo = tc * tau * (ea - et) + tau * (tg * et - end * ea) + tau * tau * (et - ea)
            out += expo @ self.x_sum[2]
        return np.asarray(out)


def _at(times: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """times[k, idx[k, m]] (inf where idx is past the plan; any value where it is < 0)."""
    s = times.shape[1]
    flat = np.take(times, np.minimum(idx, s - 1) + s * np.arange(len(times))[:, None])
    return np.where(idx < s, flat, np.inf)


def rollout_costs(
    legs: np.ndarray,
    seqs: np.ndarray,
    times: np.ndarray,
    waiting: np.ndarray,
    aboard: np.ndarray,
    rates: np.ndarray,
    horizon_s: float,
    down: np.ndarray | None = None,
    mean_rates: np.ndarray | None = None,
    relax_s: float | None = None,
    drain_s: float = 0.0,
) -> np.ndarray:
    """Expected cost ∫₀^T N(t) dt of each of K visit plans under the fluid-Poisson model.

    Row r of ``seqs`` (K, S) is a plan: the nodes visited after *now* (t = 0, the ferry has
    just made its visit at its node and holds ``aboard``), completed at ``times`` (K, S),
    increasing. N(t) is the number of undelivered messages; T = ``horizon_s``. The model:
    ``waiting`` (N, N) messages wait at i for j now, new ones are generated at the constant
    rates ``rates`` (N, N) over [0, T] (a Poisson process: expected counts are exact), a
    visit to i picks up everything i holds and delivers everything aboard for i; visits to
    nodes in ``down`` do nothing. A message generated at s ≥ 0 (or waiting, s = 0) and
    delivered at D adds min(D, T) − s to the cost. With visits of i at v₀ = 0 < v₁ < …, the
    messages i → j of the gap (v_{m-1}, v_m] are picked up at v_m and delivered at d_mj, the
    first visit of j after it, so (all times clipped at T)::

        cost = Σ_j aboard_j d₀_j + Σ_ij waiting_ij d_{first(i), j}
               + Σ_m Σ_j λ_ij [(v_m − v_{m-1}) d_mj − (v_m² − v_{m-1}²)/2] + Σ_i Σ_j λ_ij (T − v_last)²/2

    (the last term: messages generated after i's last visit before T). Vectorised over the
    K plans and the N destinations (no Python loop over visits; :class:`PlanCosts`).

    With ``mean_rates`` λ̄ and ``relax_s`` τ, the rates relax from ``rates`` to λ̄ over the
    horizon, λ(s) = λ̄ + (λ₀ − λ̄) e^{-s/τ} — the expected rate of an on/off source given its
    rate now, τ = 1 / (1/mean_on + 1/mean_off) — and each gap's term is the exact integral
    ∫_a^v λ(s)(d − s) ds; the exponential part, with E(s) = e^{-s/τ}, is
    (λ₀ − λ̄)[d τ (E_a − E_v) + τ (v E_v − a E_a) + τ² (E_v − E_a)]. ``legs`` is unused.

    With ``drain_s`` D > 0 the cost is that of the messages waiting or aboard now and of
    those generated in [0, T), each *to its delivery* (plan visits up to T + D; a message
    not delivered by T + D counts to T + D): the same sums with the generation windows
    clipped at T (v, a → min(v, T), min(a, T)) and the delivery times at T + D, and the
    tail ∫_{v_last}^{T} λ(s) (T + D − s) ds. D = 0 is the cost above. It removes the
    truncated horizon's bias for plans that leave a large backlog at T (their messages'
    delays past T are counted), at the price of ignoring what is generated after T."""
    del legs
    down = np.zeros(rates.shape[0], dtype=bool) if down is None else down
    now = Belief(0.0, 0, None, waiting, aboard, rates, down)
    model = CostModel(float(horizon_s), float(drain_s), mean_rates, relax_s)
    return PlanCosts(model, now).costs(seqs, times, seqs.shape[1])


#: The rollout's margin by knowledge mode (a share of the base plan's cost): deviate only
#: when the predicted gain exceeds it. Larger where the belief is worse (``observed``:
#: counts are λ̂ · elapsed); chosen on training members 1000-1005 of family 0 (3 h, seed 1),
#: never on the evaluation members: mean ratio to the fixed cycle for margins 0.002 / 0.01 /
#: 0.03: full 0.988 / 0.991 / 0.996, observed 1.004 / 0.996 / 0.999, beacons 0.984 / 0.999 /
#: 0.994 (docs/adaptive.md).
ROLLOUT_MARGINS: dict[str, float] = {"full": 0.002, "beacons": 0.002, "observed": 0.01}


@dataclass(frozen=True)
class RolloutVariant:
    """A rollout variant: the drain past the horizon (laps; 0: the truncated ∫₀^T N dt), the
    lookahead (1 or 2 steps) and the belief's estimator (``gamma``, ``onoff``, or None: the
    sim's own, :attr:`mavferry.dtn.online.Knowledge.estimator`)."""

    complete_laps: float = 0.0
    lookahead: int = 1
    estimator: str | None = None

    @property
    def label(self) -> str:
        """E.g. ``c1.5-L2-gamma`` (the labels of docs/adaptive.md)."""
        return f"c{self.complete_laps:g}-L{self.lookahead}-{self.estimator or 'sim'}"


#: The plain rollout: one step, the truncated horizon, the sim's estimator (``rollout-plain``).
PLAIN_ROLLOUT = RolloutVariant()

#: What ``rollout`` flies by knowledge mode (a design decision, issue 26): the variants the
#: policy search of ``rollout-ps`` chose on family 0's training members 1000-1011 and its
#: guard kept on the validation members 1012-1023 (docs/adaptive.md, "second round"):
#: ``full`` the plain rollout (the guard refused the drain and two steps), ``observed`` the
#: ``onoff`` estimator (on/off traffic only; the sim's elsewhere), ``beacons`` the drain of
#: 1.5 laps with two steps (the sim's estimator: ``gamma`` unless asked, as searched).
#: Held out (family 0's 30 members, 3 h, seed 0), median ratio to the fixed cycle: full
#: 0.970, observed 0.984 (plain 0.998), beacons 0.964 (plain 0.974).
ROLLOUT_DEFAULTS: dict[str, RolloutVariant] = {
    "full": PLAIN_ROLLOUT,
    "observed": RolloutVariant(0.0, 1, "onoff"),
    "beacons": RolloutVariant(1.5, 2),
}


@dataclass(frozen=True)
class RolloutSettings:
    """How a :class:`RolloutController` is built (its keyword arguments; the class docstring
    says what each does). ``complete_laps``, ``lookahead`` and ``estimator``, where given,
    replace those of the variant flown (``variant``; default :data:`ROLLOUT_DEFAULTS` by
    the sim's knowledge mode)."""

    horizon_laps: float = 2.0
    margin: float | None = None
    guard_laps: float | None = 1.5
    mean_rates: np.ndarray | None = field(default=None, compare=False)
    relax_s: float | None = None
    expand: int = 4
    variant: RolloutVariant | None = None
    complete_laps: float | None = None
    lookahead: int | None = None
    estimator: str | None = None

    def __post_init__(self) -> None:
        if not self.horizon_laps >= 1.0:
            raise ValueError(f"horizon_laps = {self.horizon_laps} must be >= 1 (one lap at least)")
        if self.margin is not None and not self.margin >= 0.0:
            raise ValueError(f"margin = {self.margin} must be >= 0")
        if self.guard_laps is not None and not self.guard_laps >= 1.0:
            raise ValueError(f"guard_laps = {self.guard_laps} must be >= 1")
        if self.lookahead not in (None, 1, 2) or self.expand < 1:
            raise ValueError(f"lookahead = {self.lookahead} must be 1 or 2 and expand >= 1")
        if self.complete_laps is not None and not self.complete_laps >= 0.0:
            raise ValueError(f"complete_laps = {self.complete_laps} must be >= 0")
        if self.estimator not in (None, "gamma", "onoff"):
            raise ValueError(f"estimator = {self.estimator!r} must be gamma or onoff")

    def resolve(self, mode: str) -> RolloutVariant:
        """The variant flown under ``mode``: the one asked (default :data:`ROLLOUT_DEFAULTS`
        by mode), with the fields given here in its place."""
        asked: dict[str, Any] = {
            "complete_laps": self.complete_laps,
            "lookahead": self.lookahead,
            "estimator": self.estimator,
        }
        return dataclasses.replace(
            self.variant or ROLLOUT_DEFAULTS[mode],
            **{k: v for k, v in asked.items() if v is not None},
        )


class RolloutController:
    """One-step rollout of a base cycle (policy improvement, Bertsekas' rollout algorithm).

    The base policy is the fixed cycle ``cycle`` (the oracle cycle), flown from a phase:
    at each decision the controller knows which visit of the cycle it is at. For every
    candidate next node k (the live nodes other than the ferry's), it scores the plan
    "fly to k, then follow the cycle from k's next occurrence (from the current phase) on"
    by its expected cost ∫₀^T N dt over a horizon T of ``horizon_laps`` laps of the cycle
    (at least one), under the current belief: the believed waiting counts (exact under
    ``full``, beacon reports or λ̂ · elapsed otherwise), the exact cargo, and the believed
    rates held constant over the horizon (:func:`rollout_costs`). The cycle's own next
    visit is one of the candidates (its plan is the base policy's own continuation); the
    controller deviates only when a candidate is cheaper by more than ``margin`` times the
    base plan's cost, and then resumes the cycle at k.

    Why it cannot lose to its base in expectation (under the model): the base plan's score
    is the base policy's cost-to-go J_base(x) and every alternative scored is Q_base(x, u);
    choosing min_u Q_base(x, u) ≤ Q_base(x, μ(x)) = J_base(x) at every step gives
    J_rollout ≤ J_base by induction — the cost-improvement property of rollout
    (D. P. Bertsekas, *Rollout, Policy Iteration and Distributed Reinforcement Learning*,
    2020, §2.1; Bertsekas, Tsitsiklis & Wu, "Rollout algorithms for combinatorial
    optimization", J. Heuristics 3, 1997). The property is exact for the model's
    expectation with an infinite horizon; here it is approximate twice over: the horizon
    is truncated (T ≥ one lap, so every node's next visit is in the plan) and the model's
    rates and counts are the belief, not the truth. ``margin`` > 0 keeps the base action
    when the predicted gain is within the model's error (default: :data:`ROLLOUT_MARGINS`
    by knowledge mode; docs/adaptive.md measures it). A guard: when a live node owed a
    visit (cargo for it, or a message believed waiting) has not been visited for
    ``guard_laps`` laps, the controller flies the base cycle (which reaches it within a
    lap) until it is — repeated deviations could otherwise skip a node for long (one batch
    of network4-onoff under beacons did, before the guard).

    Built from :class:`RolloutSettings` (``settings``, its fields as keywords in their
    place). The variant flown (:meth:`RolloutSettings.resolve` in :meth:`reset`;
    :data:`PLAIN_ROLLOUT` is ``rollout-plain``) combines two extensions (issue 26, second
    round; ``rollout-ps`` in the family bench chooses among them by policy search,
    :func:`mavferry.learners.online.search_rollout_policy`):
    ``complete_laps`` > 0 scores every plan by the cost *to delivery* of the messages
    present or generated before T (:func:`rollout_costs` with a drain of that many laps):
    the truncated ∫₀^T N dt favours plans that leave a large backlog at T, which the
    drain counts; ``lookahead = 2`` scores each of the ``expand`` cheapest first moves (and
    the base's) by its best two-step plan "k₁, k₂, then the cycle" (:meth:`plans2`), still
    keeping the base's first move unless another wins by the margin.

    :meth:`adjust` is where a learned correction of the scores goes
    (:class:`mavferry.learners.online.CorrectedRollout`): it never replaces the rollout's
    value, and the base action stays the default.
    """

    name = "rollout"

    def __init__(
        self,
        cycle: list[int],
        legs: np.ndarray,
        settings: RolloutSettings | None = None,
        *,
        name: str = "rollout",
        **kw: Any,
    ) -> None:
        """``kw``: fields of :class:`RolloutSettings` in place of those of ``settings``."""
        if len(cycle) < 2:
            raise ValueError("a cycle needs at least 2 visits")
        s = self.settings = dataclasses.replace(settings or RolloutSettings(), **kw)
        self.cycle, self.name, self.expand = list(cycle), name, s.expand
        self.horizon_laps, self.guard_laps, self.relax_s = s.horizon_laps, s.guard_laps, s.relax_s
        self.margin_asked = s.margin
        self.mean_rates = None if s.mean_rates is None else np.asarray(s.mean_rates, dtype=float)
        self._start("full", s.resolve("full"), len(legs))
        self._set_legs(np.asarray(legs, dtype=float))
        self._p = 0
        self.last: tuple[np.ndarray, np.ndarray, np.ndarray, int, int] | None = None
        """The last decision: (candidates, rollout costs, plan times, base node, chosen index)."""

    def _start(self, mode: str, variant: RolloutVariant, n: int) -> None:
        """Fly ``variant`` with the margin of ``mode``, counters and visit times cleared."""
        self.variant, self.lookahead, self.complete_laps = (
            variant,
            variant.lookahead,
            variant.complete_laps,
        )
        self.margin = ROLLOUT_MARGINS[mode] if self.margin_asked is None else self.margin_asked
        self.deviations = self.guarded = 0
        self._visit = np.zeros(n)
        self._built: tuple[np.ndarray, np.ndarray, int, np.ndarray] | None = None
        self._costs: tuple[Belief, PlanCosts] | None = None

    def _set_legs(self, legs: np.ndarray) -> None:
        self.legs = legs
        c = np.asarray(self.cycle)
        self.lap_s = float(legs[c, np.roll(c, -1)].sum())
        self.horizon_s = self.horizon_laps * self.lap_s
        self.drain_s = self.complete_laps * self.lap_s
        self.tables = CycleTables.build(self.cycle, legs, self.tables_reach_s())

    def tables_reach_s(self) -> float:
        """How far past now the base cycle's tables (the plans' tails) reach: the scoring
        window and its drain. Subclasses whose plans run further say so here."""
        return self.horizon_s + self.drain_s

    def reset(self, sim: OnlineSim) -> None:
        """Start at the first visit of the ferry's node in the cycle; the sim's leg times; the
        variant of the sim's knowledge mode (:meth:`RolloutSettings.resolve`). The variant's
        ``onoff`` estimator replaces the sim's (:meth:`mavferry.dtn.online.OnlineSim.use_estimator`)
        where it applies (``observed`` or ``beacons``, on/off traffic; an explicit ``gamma``
        everywhere); elsewhere the sim's estimator is kept. :attr:`variant` is what is flown
        (its ``estimator`` the sim's after the change; None under ``full``, where it is moot)."""
        mode = sim.knowledge.mode
        v = self.settings.resolve(mode)
        tr = sim.scenario.traffic
        applies = mode != "full" and tr.model == "onoff" and tr.mean_off_s > 0
        if v.estimator not in (None, sim.knowledge.estimator) and (
            applies or v.estimator == "gamma"
        ):
            sim.use_estimator(v.estimator)
        flown = sim.knowledge.estimator if mode != "full" else None
        self._start(mode, dataclasses.replace(v, estimator=flown), sim.n)
        self._set_legs(np.asarray(sim.legs, dtype=float))
        self._p = self.cycle.index(sim.pos) if sim.pos in self.cycle else len(self.cycle) - 1

    def plans(self, pos: int, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(occurrences, nodes (K, S), completion times (K, S)) of the plans "k, then the
        cycle" for each candidate k from the current phase."""
        tb = self.tables
        occ = tb.occ[self._p, candidates]
        first_t = self.legs[pos, candidates]
        seqs = np.concatenate([candidates[:, None], tb.ahead[occ]], axis=1)
        times = np.concatenate([first_t[:, None], first_t[:, None] + tb.ahead_s[occ]], axis=1)
        self._built = self._continuation(seqs, times, occ, 0)
        return occ, seqs, times

    def plans2(
        self, pos: int, firsts: np.ndarray, live: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(first indices into ``firsts``, nodes, times) of the two-step plans "k₁, then k₂,
        then the cycle from k₂'s next occurrence after k₁'s" for every k₁ in ``firsts`` and
        every node k₂ in ``live`` other than k₁ (the plan "k₁, then the cycle" is among them:
        k₂ the cycle's visit after k₁'s occurrence)."""
        tb = self.tables
        q1 = tb.occ[self._p, firsts]
        t1 = self.legs[pos, firsts]
        f_idx, second = np.nonzero(
            live[None, :] & (np.arange(live.size)[None, :] != firsts[:, None])
        )
        k1, k2 = firsts[f_idx], second
        q2 = tb.occ[q1[f_idx], k2]
        t2 = t1[f_idx] + self.legs[k1, k2]
        seqs = np.concatenate([k1[:, None], k2[:, None], tb.ahead[q2]], axis=1)
        times = np.concatenate(
            [t1[f_idx][:, None], t2[:, None], t2[:, None] + tb.ahead_s[q2]], axis=1
        )
        self._built = self._continuation(seqs, times, q2, 1)
        return f_idx, seqs, times

    def _continuation(
        self, seqs: np.ndarray, times: np.ndarray, occ: np.ndarray, given: int
    ) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
        """How :class:`PlanCosts` reads plans whose visit ``given`` is at position occ[k] of
        the cycle and the rest its continuation: from that visit on, the cycle's (one
        visit later where a node is not on the cycle, occ = -1)."""
        if (occ >= 0).all():
            return seqs, times, given, occ
        return seqs, times, given + 1, (occ + 1) % len(self.cycle)

    def score(self, belief: Belief, seqs: np.ndarray, times: np.ndarray) -> np.ndarray:
        """The value of each plan: :func:`rollout_costs` on the belief, with the drain of
        ``complete_laps`` laps (the cost to delivery of the messages present or generated
        before T) or without (the truncated ∫₀^T N dt). The plans :meth:`plans` or
        :meth:`plans2` has just built (as built) go through the cycle's tables
        (:class:`PlanCosts`: the same cost), what a decision's plans share computed once."""
        if self._costs is None or self._costs[0] is not belief:
            model = CostModel(self.horizon_s, self.drain_s, self.mean_rates, self.relax_s)
            self._costs = (belief, PlanCosts(model, belief, self.tables))
        built = self._built
        if built is not None and built[0] is seqs and built[1] is times:
            return self._costs[1].costs(seqs, times, built[2], built[3])
        return self._costs[1].costs(seqs, times, seqs.shape[1])

    def adjust(
        self,
        belief: Belief,
        candidates: np.ndarray,
        costs: np.ndarray,
        times: np.ndarray,
        base: int,
    ) -> np.ndarray:
        """The scores the decision compares: the rollout's costs (a learned correction,
        :class:`mavferry.learners.online.CorrectedRollout`, adds to them)."""
        del belief, candidates, times, base
        return costs

    def decide(self, belief: Belief, *, explore: int | None = None) -> int:
        """The cycle's next visit unless a candidate's score is lower by the margin.
        ``explore``: fly candidate number ``explore`` instead (training's exploration)."""
        pos, self._costs = belief.pos, None  # a new belief: what its plans share, anew
        base_q = (self._p + 1) % len(self.cycle)
        base = int(self.cycle[base_q])
        if self._visit.size != len(belief.down):
            self._visit = np.zeros(len(belief.down))
        self._visit[pos] = belief.time_s
        if self.guard_laps is not None and explore is None:
            age = belief.time_s - self._visit
            owed = ~belief.down & ((belief.aboard > 0) | (belief.waiting.sum(axis=1) >= 1.0))
            if (owed & (age > self.guard_laps * self.lap_s)).any():
                self.guarded += 1  # someone is owed a visit: the cycle reaches it within a lap
                self._p = base_q
                return base
        live = ~belief.down
        live[pos] = False
        live[base] = True
        cand = np.flatnonzero(live)
        occ, seqs, times = self.plans(pos, cand)
        costs = self.score(belief, seqs, times)
        bi = int(np.flatnonzero(cand == base)[0])
        if self.lookahead == 2:
            costs = self._second_step(belief, cand, costs, bi)
        scores = self.adjust(belief, cand, costs, times, base)
        best = int(np.argmin(scores))
        if explore is not None:
            best = int(explore) % len(cand)
        elif scores[best] >= scores[bi] - self.margin * abs(scores[bi]):
            best = bi
        self.last = (cand, costs, times, base, best)
        if best == bi:
            self._p = base_q
            return base
        self.deviations += 1
        self._p = int(occ[best])
        return int(cand[best])

    def _second_step(
        self, belief: Belief, cand: np.ndarray, costs: np.ndarray, bi: int
    ) -> np.ndarray:
        """Two-step lookahead: the score of each of the ``expand`` cheapest first moves (and
        the base's) becomes the best of its two-step plans (:meth:`plans2`); the others keep
        their one-step score, which is an upper bound of their two-step one."""
        order = np.argsort(costs)[: self.expand]
        if bi not in order:
            order = np.append(order, bi)
        second_live = ~belief.down
        f_idx, seqs, times = self.plans2(belief.pos, cand[order], second_live)
        if f_idx.size == 0:
            return costs
        c2 = self.score(belief, seqs, times)
        best2 = np.full(len(order), np.inf)
        np.minimum.at(best2, f_idx, c2)
        out = costs.copy()
        out[order] = np.minimum(costs[order], best2)
        return out


def rollout_controller(
    scenario: Scenario,
    route: Route | None = None,
    *,
    relax: bool = True,
    plain: bool = False,
    cls: type[RolloutController] | None = None,
    **kw: Any,
) -> RolloutController:
    """:class:`RolloutController` on ``route`` (default: :func:`oracle_cycle`). With ``relax``
    on on/off traffic, the believed rates relax to the long-run means (the oracle's own
    knowledge, :func:`mavferry.dtn.traffic.mean_rates`) with the on/off correlation time.
    ``plain``: the plain rollout (:data:`PLAIN_ROLLOUT`, named ``rollout-plain``) instead of
    the variant of the knowledge mode (:data:`ROLLOUT_DEFAULTS`). ``cls``: a subclass built
    the same way (:mod:`mavferry.planners.multibase`, :mod:`mavferry.planners.infinite`)."""
    if plain:
        kw.setdefault("variant", PLAIN_ROLLOUT)
        kw.setdefault("name", "rollout-plain")
    r = route or oracle_cycle(scenario)
    tr = scenario.traffic
    if relax and tr.model == "onoff" and tr.mean_off_s > 0:
        kw.setdefault("mean_rates", mean_rates(scenario))
        kw.setdefault("relax_s", 1.0 / (1.0 / tr.mean_on_s + 1.0 / tr.mean_off_s))
    return (cls or RolloutController)(r.validate(scenario), np.asarray(scenario.leg_time_s), **kw)


__all__ = [
    "PLAIN_ROLLOUT",
    "ROLLOUT_DEFAULTS",
    "ROLLOUT_MARGINS",
    "ReplanController",
    "RolloutController",
    "RolloutVariant",
    "fixed_controller",
    "oracle_cycle",
    "regime_cycle_ad",
    "rollout_controller",
    "rollout_costs",
]
