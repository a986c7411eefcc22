"""Rollout scored over an infinite horizon (issue 26, fifth round): ``rollout-inf``.

:class:`mavferry.planners.online.RolloutController` scores a plan "the move, then the cycle"
over a window of T = 2 laps (∫₀^T N dt, or with a drain the cost to delivery of what is
generated before T). Any such window favours plans by where the window cuts them. Here the
window is gone: every plan is followed until the ferry is back at a common cycle position p
(the visit of the phase the decision starts from), at a plan-dependent time T_k, after which
every plan *is* the cycle from position p. The messages generated after T_k then have the
same delay function D_ij(u) (u: time since that visit at p) in every plan, so the plans
differ by (average-cost relative value, e.g. Puterman, *Markov Decision Processes*, 1994,
§8.2):

    J_k = C_k(T_k) − ρ̄ T_k + e^{−T_k/τ} Σ_ij (λ₀ − λ̄)_ij G_ij

- C_k(T_k): the expected cost *to delivery* of the messages waiting now, aboard now and
  generated in [0, T_k), delivered by the plan's visits (:func:`delivery_costs`, exact);
- ρ̄ = Σ_ij λ̄_ij D̄_ij: the cycle's cost per second in steady state at the long-run rates λ̄,
  D̄_ij the mean of D_ij over a lap (by Little's law the cycle's AD times the total rate);
- G_ij = ∫₀^∞ e^{−u/τ} D_ij(u) du: what the rates' relaxation from λ₀ (now) to λ̄ adds to
  the messages generated after T_k (λ(s) = λ̄ + (λ₀ − λ̄) e^{−s/τ}, τ the on/off correlation
  time; 0 for stationary traffic).

J_k is the plan's infinite-horizon expected total delay up to a constant common to all
plans, so its minimiser is the exact rollout of the cycle under the model (the horizon and
the drain are no longer parameters): the argument of ``RolloutController`` holds with no
truncation. J_k does not change when T_k is taken a whole lap later (tested), and the
differences J_k − J_base equal those of the cost to delivery over a long horizon computed
independently (tested). The cost: plans are scored by an explicit vectorised sum over their
visits rather than the cycle tables' prefix sums.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mavferry.core.scenario import Scenario
from mavferry.dtn.online import Belief
from mavferry.planners.online import RolloutController, rollout_controller


def _relax_terms(a: np.ndarray, v: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """For ∫_a^v e^{-s/τ} (d − s) ds = d·A + B: (A, B)."""
    ea, ev = np.exp(-a / tau), np.exp(-v / tau)
    return tau * (ea - ev), tau * (v * ev - a * ea) + tau * tau * (ev - ea)


def _visits(
    nodes: np.ndarray, times: np.ndarray, live: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per visit r of each plan (K, S): the delivery time of every node j to a pick-up there
    (K, S, N: the first visit of j after r; inf: none in the plan), the previous visit of the
    same node (K, S; -inf: none), whether the visit counts (its node live) and the first
    visit of every node (K, N; inf: none). Visits to a node down do nothing."""
    k, n = nodes.shape[0], live.size
    ok = live[nodes]
    hit = (nodes[:, :, None] == np.arange(n)) & ok[:, :, None]
    at = np.where(hit, times[:, :, None], np.inf)
    next_ge = np.minimum.accumulate(at[:, ::-1], axis=1)[:, ::-1]
    deliver = np.concatenate([next_ge[:, 1:], np.full((k, 1, n), np.inf)], axis=1)
    seen = np.maximum.accumulate(np.where(hit, times[:, :, None], -np.inf), axis=1)
    before = np.concatenate([np.full((k, 1, n), -np.inf), seen[:, :-1]], axis=1)
    prev = np.take_along_axis(before, nodes[:, :, None], axis=2)[..., 0]
    return deliver, prev, ok, next_ge[:, 0]


def delivery_costs(
    nodes: np.ndarray,
    times: np.ndarray,
    horizon_s: np.ndarray,
    belief: Belief,
    mean_rates: np.ndarray | None = None,
    relax_s: float | None = None,
) -> np.ndarray:
    """(K,) expected cost to delivery of the messages waiting now, aboard now and generated in
    [0, T_k) (T_k = ``horizon_s[k]``), each delivered at the first visit of its destination
    after its pick-up in plan k (``nodes``, ``times`` (K, S): the visits after now, increasing
    times; the ferry has just made its visit at ``belief.pos``). Rates: the belief's, held
    (``mean_rates`` None) or relaxing to ``mean_rates`` with time constant ``relax_s``. With a
    source's visits v₁ < v₂ < … (v₀ = 0), the messages i → j generated in (v_{m−1}, v_m] ∩
    [0, T) are picked up at v_m and delivered at d_mj: Σ_m ∫ λ_ij(s) (d_mj − s) ds in closed
    form. A message whose destination the plan never reaches after its pick-up (a node down,
    or a plan too short) counts to the plan's last visit: plans must run past T_k until every
    live destination is visited after every pick-up (``InfiniteRollout``'s run 4 laps)."""
    deliver, prev, ok, first = _visits(nodes, times, ~np.asarray(belief.down, dtype=bool))
    t_end = np.asarray(horizon_s, dtype=float)[:, None]
    a = np.minimum(np.maximum(prev, 0.0), t_end)
    v = np.minimum(times, t_end)
    gen = ok & (v > a)
    first_pick = ok & np.isneginf(prev)
    relax = mean_rates is not None and relax_s is not None
    base = np.asarray(mean_rates if relax else belief.rates, dtype=float)
    src, end = nodes, times[:, -1]
    d = np.where(np.isinf(deliver), end[:, None, None], deliver)
    lam_d = np.einsum("ksn,ksn->ks", base[src], d)
    cost = (v - a) * lam_d - (v * v - a * a) / 2.0 * base.sum(axis=1)[src]
    if relax:
        assert relax_s is not None
        delta = np.asarray(belief.rates, dtype=float) - base
        coef_d, coef_1 = _relax_terms(a, v, relax_s)
        cost += coef_d * np.einsum("ksn,ksn->ks", delta[src], d) + coef_1 * delta.sum(axis=1)[src]
    cost = np.where(gen, cost, 0.0)
    cost += np.where(first_pick, np.einsum("ksn,ksn->ks", belief.waiting[src], d), 0.0)
    aboard = np.where(np.isinf(first), end[:, None], first) @ belief.aboard
    return np.asarray(cost.sum(axis=1) + aboard)


class CycleValue:
    """The cycle's steady-state terms of :math:`J_k` by cycle position p (module docstring):
    D̄ (N, N), the mean delay of a message i → j over a lap, and G(τ) (N, N), the delays
    weighted by e^{−u/τ} over u ∈ (0, ∞), u the time since the visit at p. Built per
    position on demand (exact, closed form), cached."""

    def __init__(self, cycle: list[int], legs: np.ndarray, n: int) -> None:
        self.cycle, self.legs, self.n = list(cycle), legs, n
        self._cache: dict[tuple[int, float | None], np.ndarray] = {}

    def coefficients(self, p: int, tau: float | None) -> np.ndarray:
        """(N, N): ∫₀^P D_ij(u) du / P (``tau`` None) or ∫₀^∞ e^{−u/τ} D_ij(u) du."""
        key = (p, tau)
        if key in self._cache:
            return self._cache[key]
        c, el = np.asarray(self.cycle), len(self.cycle)
        pos = (p + 1 + np.arange(3 * el)) % el
        nodes = c[pos][None]
        times = np.cumsum(self.legs[c[(pos - 1) % el], c[pos]])[None]
        period = float(times[0, el - 1])
        deliver, prev, _, _ = _visits(nodes, times, np.ones(self.n, dtype=bool))
        a = np.minimum(np.maximum(prev[0], 0.0), period)
        v = np.minimum(times[0], period)
        keep = v > a
        d, a, v, src = deliver[0][keep], a[keep], v[keep], nodes[0][keep]
        if tau is None:
            per_visit = (v - a)[:, None] * d - ((v * v - a * a) / 2.0)[:, None]
        else:
            coef_d, coef_1 = _relax_terms(a, v, tau)
            per_visit = coef_d[:, None] * d + coef_1[:, None]
        out = np.zeros((self.n, self.n))
        np.add.at(out, src, np.where(np.isinf(d), 0.0, per_visit))
        np.fill_diagonal(out, 0.0)
        out = out / period if tau is None else out / (1.0 - np.exp(-period / tau))
        self._cache[key] = out
        return out


class InfiniteRollout(RolloutController):
    """:class:`~mavferry.planners.online.RolloutController` whose plans are scored by their
    infinite-horizon relative cost :math:`J_k` (module docstring) instead of a window of
    ``horizon_laps`` laps: each plan up to the ferry's next visit at the decision's cycle
    position after its move (T_k), then the cycle for ever. The variant's drain
    (``complete_laps``) is unused; lookahead, estimator, margin and guard are the parent's.
    The margin is a share of ρ̄ · ``horizon_laps`` laps, the steady cost of the window the
    windowed rollout scores (:meth:`adjust` shifts the scores so that the base plan's is
    that: the same shift for every plan, so the same choice)."""

    def __init__(self, cycle: list[int], legs: np.ndarray, **kw: Any) -> None:
        kw.setdefault("name", "rollout-inf")
        super().__init__(cycle, legs, **kw)

    def tables_reach_s(self) -> float:
        """Plan tails of 4 laps: a move, up to a lap back to position p, a lap to deliver."""
        return 4.0 * self.lap_s

    def _set_legs(self, legs: np.ndarray) -> None:
        """The parent's, and the cycle's steady-state terms."""
        super()._set_legs(legs)
        self.value = CycleValue(self.cycle, legs, legs.shape[0])
        self._rho = 0.0

    def score(self, belief: Belief, seqs: np.ndarray, times: np.ndarray) -> np.ndarray:
        """J_k of each plan :meth:`plans` or :meth:`plans2` built (module docstring)."""
        built = self._built
        if built is None or built[0] is not seqs or built[1] is not times:
            raise ValueError("rollout-inf scores the plans it built (the cycle's continuation)")
        _, _, given, occ = built
        el = len(self.cycle)
        m = given + (self._p - occ) % el
        t_end = times[np.arange(len(m)), m]
        relax = self.mean_rates is not None and self.relax_s is not None
        lam_bar = self.mean_rates if relax else belief.rates
        assert lam_bar is not None
        rho = self._rho = float((lam_bar * self.value.coefficients(self._p, None)).sum())
        cost = delivery_costs(seqs, times, t_end, belief, self.mean_rates, self.relax_s)
        j = cost - rho * t_end
        if relax:
            assert self.mean_rates is not None and self.relax_s is not None
            g = self.value.coefficients(self._p, self.relax_s)
            j += float(((belief.rates - self.mean_rates) * g).sum()) * np.exp(-t_end / self.relax_s)
        return np.asarray(j)

    def adjust(
        self,
        belief: Belief,
        candidates: np.ndarray,
        costs: np.ndarray,
        times: np.ndarray,
        base: int,
    ) -> np.ndarray:
        """The scores shifted so that the base plan's is ρ̄ · T (class docstring)."""
        del belief, times
        bi = int(np.flatnonzero(candidates == base)[0])
        return np.asarray(costs - costs[bi] + self._rho * self.horizon_s)


def infinite_controller(scenario: Scenario, route: Any = None, **kw: Any) -> InfiniteRollout:
    """:class:`InfiniteRollout` built as :func:`mavferry.planners.online.rollout_controller`
    builds the windowed rollout (its rates relaxing to the long-run means on on/off traffic)."""
    ctl = rollout_controller(scenario, route, cls=InfiniteRollout, **kw)
    assert isinstance(ctl, InfiniteRollout)
    return ctl


__all__ = ["CycleValue", "InfiniteRollout", "delivery_costs", "infinite_controller"]
