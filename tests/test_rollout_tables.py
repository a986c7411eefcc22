"""Issue 26, decision time: the rollout scores its plans through the base cycle's tables
(``PlanCosts`` with a continuation); here against the same plans scored as explicit visit
lists (``rollout_costs``, itself checked against an Euler integration in test_rollout.py),
and the flights against those recorded before the tables existed."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from mavferry.core.scenario import resolve_scenario
from mavferry.dtn.family import two_villages
from mavferry.dtn.online import Belief, Knowledge, OnlineSim
from mavferry.planners.online import RolloutController, rollout_controller, rollout_costs


class _Explicit(RolloutController):
    """The rollout with every plan scored as an explicit visit list (no tables)."""

    def score(self, belief: Belief, seqs: np.ndarray, times: np.ndarray) -> np.ndarray:
        return rollout_costs(self.legs, seqs, times, belief.waiting, belief.aboard,
                             belief.rates, self.horizon_s, belief.down, self.mean_rates,
                             self.relax_s, self.drain_s)  # fmt: skip


def _fly(ctl: RolloutController, sim: OnlineSim) -> tuple[list[int], list[np.ndarray]]:
    ctl.reset(sim)
    nodes, costs = [], []
    while not sim.done:
        nodes.append(ctl.decide(sim.belief()))
        costs.append(ctl.last[1].copy() if ctl.last is not None else np.zeros(0))
        sim.step(nodes[-1])
    return nodes, costs


def test_table_scores_equal_explicit_ones_on_random_plans():
    """A cycle with a node visited twice and one never, nodes down, prefixes that come
    back on the cycle; one- and two-step plans; with and without the drain and relaxing
    rates: the same costs as the explicit visit lists."""
    rng = np.random.default_rng(26)
    n = 6
    legs = rng.uniform(20.0, 90.0, size=(n, n))
    np.fill_diagonal(legs, 0.0)
    cycle = [0, 1, 2, 1, 3, 4]  # node 5 is not on it
    on_cycle = np.arange(n) != 5
    for trial in range(24):
        rates = rng.uniform(0.0, 0.2, size=(n, n))
        np.fill_diagonal(rates, 0.0)
        waiting = rng.integers(0, 6, size=(n, n)).astype(float)
        relax = {"mean_rates": rates * rng.uniform(0.2, 2.0), "relax_s": 150.0} if trial % 2 else {}
        ctl = RolloutController(cycle, legs, horizon_laps=float(rng.uniform(1.0, 3.0)),
                                complete_laps=float(rng.choice([0.0, 0.4, 1.5])), **relax)  # fmt: skip
        ctl._p = int(rng.integers(len(cycle)))
        down = rng.random(n) < 0.25
        b = Belief(0.0, int(cycle[ctl._p]), None, waiting, rng.integers(0, 5, n).astype(float),
                   rates, down)  # fmt: skip
        cand = np.flatnonzero(np.arange(n) != b.pos)
        on = cand[cand != 5]  # the candidates on the cycle (node 5 is read one visit later)
        for firsts, live in (
            (cand, None),
            (on, None),
            (cand[:3], ~down),
            (on[:3], ~down & on_cycle),
        ):
            _, s, t = ctl.plans(b.pos, firsts) if live is None else ctl.plans2(b.pos, firsts, live)
            assert ctl._built is not None and ctl._built[0] is s  # scored through the tables
            fast = ctl.score(b, s, t)
            np.testing.assert_allclose(fast, ctl.score(b, s.copy(), t.copy()), rtol=1e-12)


@pytest.mark.parametrize("mode", ["full", "observed", "beacons"])
def test_rollout_flies_as_with_explicit_plans(mode):
    """The same decisions, the scores equal to 1e-9, on the two villages (on/off traffic,
    two steps and the drain under beacons) and through an outage (nodes down)."""
    for sc, hours in ((two_villages().scenario, 0.6), (resolve_scenario("network1-outage"), 2.2)):
        fast = rollout_controller(sc)
        slow = _Explicit(fast.cycle, fast.legs, fast.settings)
        know = Knowledge(mode=mode)  # type: ignore[arg-type]
        got = _fly(fast, OnlineSim(sc, horizon_s=3600 * hours, knowledge=know, seed=0))
        want = _fly(slow, OnlineSim(sc, horizon_s=3600 * hours, knowledge=know, seed=0))
        assert got[0] == want[0]
        for a, b in zip(got[1], want[1], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9)


#: Recorded with the rollout before the tables (commit 7ad4388): seed 0, the rollout's
#: defaults by mode; (sha1 of the decisions' repr, decisions, deviations, AD s).
RECORDED = {
    ("two_villages", "full"): ("16f774a004dc", 104, 24, 313.7104223233583),
    ("two_villages", "observed"): ("2622b47cc30d", 118, 10, 316.30310187961106),
    ("two_villages", "beacons"): ("6a7be3c8426b", 110, 32, 316.7425655079592),
    ("network1-outage", "full"): ("c5bf21b6273e", 443, 44, 320.6227002817382),
    ("network1-outage", "observed"): ("86e224b98e03", 444, 6, 338.3376148630544),
    ("network1-outage", "beacons"): ("c0b2d9fe2fa6", 439, 23, 322.8551600447125),
}


def test_rollout_flies_the_recorded_flights():
    scenarios = {"two_villages": (two_villages().scenario, 1.0),
                 "network1-outage": (resolve_scenario("network1-outage"), 2.5)}  # fmt: skip
    for (name, mode), (digest, count, deviations, ad_s) in RECORDED.items():
        sc, hours = scenarios[name]
        ctl = rollout_controller(sc)
        sim = OnlineSim(sc, horizon_s=3600 * hours, knowledge=Knowledge(mode=mode), seed=0)  # type: ignore[arg-type]
        nodes, _ = _fly(ctl, sim)
        got = (hashlib.sha1(repr(nodes).encode()).hexdigest()[:12], len(nodes), ctl.deviations)
        assert got == (digest, count, deviations), (name, mode)
        assert sim.result(ctl.name, []).ad_s == pytest.approx(ad_s, rel=1e-12)
