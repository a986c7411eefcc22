"""The rollout scored over an infinite horizon (issue 26, fifth round: ``rollout-inf``,
:mod:`mavferry.planners.infinite`): its cost to delivery against a brute force written here,
its relative value invariant to the lap it is cut at, its plan differences equal to those of
the windowed cost over a long horizon (computed by the other module's code), and its
flights."""

from __future__ import annotations

import numpy as np
import pytest

from mavferry.dtn.family import member
from mavferry.dtn.online import Belief, Knowledge, OnlineSim, run
from mavferry.planners.infinite import delivery_costs, infinite_controller
from mavferry.planners.online import CycleTables, fixed_controller, oracle_cycle, rollout_costs


def _brute(nodes, times, horizon, waiting, aboard, rates, live):
    """Expected cost to delivery, visit by visit and pair by pair (stationary rates); what is
    for a node the plan never reaches counts to the plan's last visit."""
    n = len(aboard)
    ok = [live[k] for k in nodes]
    vis = {
        i: [t for k, t, o in zip(nodes, times, ok, strict=True) if k == i and o] for i in range(n)
    }
    total = 0.0
    for j in range(n):
        if aboard[j]:
            total += aboard[j] * (vis[j][0] if vis[j] else times[-1])
    for i in range(n):
        for j in range(n):
            if i == j or not vis[i]:
                continue

            def later(t: float, j: int = j) -> float:
                return min((x for x in vis[j] if x > t), default=times[-1])

            total += waiting[i, j] * later(vis[i][0])
            prev = 0.0
            for v in vis[i]:
                if prev >= horizon:
                    break
                hi = min(v, horizon)
                total += rates[i, j] * ((hi - prev) * later(v) - (hi * hi - prev * prev) / 2)
                prev = v
    return total


def _state(scenario, rng, pos, scale=3.0):
    n = scenario.n
    w = rng.uniform(0, scale, size=(n, n))
    np.fill_diagonal(w, 0.0)
    w[pos] = 0.0
    a = rng.uniform(0, scale, size=n)
    a[pos] = 0.0
    return w, a


@pytest.fixture(scope="module")
def case():
    sc = member(0, 24).scenario  # six nodes, a 10-visit oracle cycle with repeated nodes
    ctl = infinite_controller(sc, oracle_cycle(sc))
    ctl.reset(OnlineSim(sc, horizon_s=3600.0, knowledge=Knowledge(mode="full"), seed=0))
    return sc, ctl


def test_delivery_costs_equal_a_brute_force(case):
    sc, ctl = case
    rng = np.random.default_rng(5)
    tb = ctl.tables
    for p in range(len(ctl.cycle)):
        pos = ctl.cycle[p]
        w, a = _state(sc, rng, pos)
        rates = ctl.mean_rates * rng.uniform(0, 3, size=(sc.n, sc.n))
        down = np.zeros(sc.n, dtype=bool)
        if p % 3 == 2:
            down[ctl.cycle[(p + 2) % len(ctl.cycle)]] = True  # a node down: its visits do nothing
            w[down] = 0.0
            a[down] = 0.0
        bel = Belief(0.0, pos, None, w, a, rates, down)
        seqs, times = tb.ahead[p][None], tb.ahead_s[p][None]
        for laps in (0.5, 1.0, 1.7):
            t = laps * ctl.lap_s
            got = delivery_costs(seqs, times, np.array([t]), bel)[0]
            want = _brute(seqs[0], times[0], t, w, a, rates, ~down)
            assert got == pytest.approx(want, rel=1e-10)


def test_delivery_costs_equal_the_windowed_cost_with_a_long_drain(case):
    """With relaxing rates: :func:`rollout_costs` (the other module's closed form) with a drain
    long enough that no delivery is capped is the same cost."""
    sc, ctl = case
    rng = np.random.default_rng(6)
    p = 4
    pos = ctl.cycle[p]
    w, a = _state(sc, rng, pos)
    rates = ctl.mean_rates * rng.uniform(0, 5, size=(sc.n, sc.n))
    bel = Belief(0.0, pos, None, w, a, rates, np.zeros(sc.n, dtype=bool))
    tb = CycleTables.build(ctl.cycle, ctl.legs, 6 * ctl.lap_s)
    seqs, times = tb.ahead[p][None], tb.ahead_s[p][None]
    t = 1.3 * ctl.lap_s
    got = delivery_costs(seqs, times, np.array([t]), bel, ctl.mean_rates, ctl.relax_s)[0]
    want = rollout_costs(
        ctl.legs, seqs, times, w, a, rates, t, None, ctl.mean_rates, ctl.relax_s,
        drain_s=3.0 * ctl.lap_s,
    )[0]  # fmt: skip
    assert got == pytest.approx(want, rel=1e-10)


@pytest.mark.parametrize("relaxing", [False, True])
def test_the_relative_value_does_not_depend_on_the_lap_it_is_cut_at(case, relaxing):
    sc, ctl = case
    rng = np.random.default_rng(7)
    el = len(ctl.cycle)
    for p in range(el):
        pos = ctl.cycle[p]
        w, a = _state(sc, rng, pos)
        rates = ctl.mean_rates * (rng.uniform(0, 3, size=(sc.n, sc.n)) if relaxing else 1.0)
        bel = Belief(0.0, pos, None, w, a, rates, np.zeros(sc.n, dtype=bool))
        seqs, times = ctl.tables.ahead[p][None], ctl.tables.ahead_s[p][None]
        rho = float((ctl.mean_rates * ctl.value.coefficients(p, None)).sum())
        g = float(((rates - ctl.mean_rates) * ctl.value.coefficients(p, ctl.relax_s)).sum())
        values = []
        for laps in (1, 2):  # the visits at position p one and two laps on
            t = times[0, laps * el - 1]
            c = delivery_costs(seqs, times, np.array([t]), bel, ctl.mean_rates, ctl.relax_s)[0]
            values.append(c - rho * t + g * np.exp(-t / ctl.relax_s))
        assert values[1] == pytest.approx(values[0], rel=1e-9)


def test_plan_differences_equal_the_long_horizon_cost(case):
    """J_k − J_base against the cost to delivery of the messages generated over a long window
    (8 laps, averaged over where one lap of window ends: the plans end it at different
    phases), computed by :func:`rollout_costs` on the same plans: within 0.5 %."""
    sc, ctl = case
    rng = np.random.default_rng(8)
    el = len(ctl.cycle)
    for p in (1, 3, 6):
        ctl._p = p
        pos = ctl.cycle[p]
        w, a = _state(sc, rng, pos)
        rates = ctl.mean_rates * rng.uniform(0, 3, size=(sc.n, sc.n))
        bel = Belief(0.0, pos, None, w, a, rates, np.zeros(sc.n, dtype=bool))
        live = np.ones(sc.n, dtype=bool)
        live[pos] = False
        cand = np.flatnonzero(live)
        occ, seqs, times = ctl.plans(pos, cand)
        j = ctl.score(bel, seqs, times)
        bi = int(np.flatnonzero(cand == ctl.cycle[(p + 1) % el])[0])
        big = CycleTables.build(ctl.cycle, ctl.legs, 14 * ctl.lap_s)
        first = ctl.legs[pos, cand][:, None]
        s2 = np.concatenate([cand[:, None], big.ahead[occ]], axis=1)
        t2 = np.concatenate([first, first + big.ahead_s[occ]], axis=1)
        ends = (8 + np.arange(40) / 40) * ctl.lap_s
        long = np.mean(
            [rollout_costs(ctl.legs, s2, t2, w, a, rates, x, None, ctl.mean_rates, ctl.relax_s,
                           drain_s=3 * ctl.lap_s) for x in ends],
            axis=0,
        )  # fmt: skip
        want, got = long - long[bi], j - j[bi]
        assert np.abs(got - want).max() <= 0.005 * np.abs(want).max()


def test_flights_are_seeded_and_lose_nothing():
    sc = member(0, 0).scenario  # the two villages and a relay
    oracle = oracle_cycle(sc)
    fixed = run(OnlineSim(sc, horizon_s=3600.0, seed=3), fixed_controller(sc, oracle))
    for mode in ("full", "observed", "beacons"):
        ads = []
        for _ in range(2):
            sim = OnlineSim(sc, horizon_s=3600.0, knowledge=Knowledge(mode=mode), seed=3)
            res = run(sim, infinite_controller(sc, oracle))
            assert res.lost == 0 and res.controller == "rollout-inf"
            ads.append(res.ad_s)
        assert ads[0] == ads[1]
        assert ads[0] < 1.1 * fixed.ad_s
