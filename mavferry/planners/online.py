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

import numpy as np

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.online import Belief, CycleController, OnlineSim
from mavferry.dtn.traffic import mean_scenario
from mavferry.planners.baselines import best_cycle
from mavferry.timing.cycles import analytic_ad_idx
from mavferry.timing.search import search_cycles


@functools.lru_cache(maxsize=32)
def oracle_cycle(scenario: Scenario) -> Route:
    """The best cycle on the true long-run mean rates (outages left out); cached per scenario
    (the search is deterministic and takes about a second)."""
    return best_cycle(mean_scenario(scenario))


def regime_cycle_ad(scenario: Scenario) -> tuple[float, float]:
    """What knowing the on/off state can buy a cyclic ferry, in the fluid limit (``onoff`` only).

    Sources switch independently, so the regime S (the set of sources on) has the stationary
    probability P(S) = Π_{i∈S} p_on Π_{i∉S} (1 − p_on) and the rates λ_ij (1 if i ∈ S else
    off_factor). A clairvoyant ferry flying, in every regime, that regime's best cycle with
    no switching cost delivers the volume-weighted

        AD_regime = Σ_S P(S) F_S AD*(S) / Σ_S P(S) F_S,

    AD*(S) the analytic AD of the best cycle for S (the search of
    :func:`mavferry.planners.baselines.best_cycle`, no random restarts). Returns
    (AD_regime, the oracle cycle's AD under the same weighting) in seconds.
    """
    tr = scenario.traffic
    if tr.model != "onoff":
        raise ValueError(f"{scenario.name}: regimes exist only under onoff traffic")
    base = np.asarray(scenario.rate_matrix)
    oracle = oracle_cycle(scenario).validate(scenario)
    legs = np.asarray(scenario.leg_time_s)
    num = num_fixed = den = 0.0
    for on in itertools.product((False, True), repeat=scenario.n):
        mask = np.array(on)
        p = float(np.prod(np.where(mask, tr.p_on, 1.0 - tr.p_on)))
        rates = base * np.where(mask, 1.0, tr.off_factor)[:, None]
        volume = float(rates.sum())
        if p == 0.0 or volume == 0.0:
            continue
        sc = dataclasses.replace(scenario, rates=tuple(tuple(float(x) for x in r) for r in rates))
        best = best_cycle(sc, restarts=0, exhaustive_limit=5000).validate(sc)
        num += p * volume * analytic_ad_idx(legs, rates, best)
        num_fixed += p * volume * analytic_ad_idx(legs, rates, oracle)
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


__all__ = ["ReplanController", "fixed_controller", "oracle_cycle", "regime_cycle_ad"]
