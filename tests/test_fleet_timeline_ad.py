"""The fleet referee's closed form over a finite timeline of visits, planned or flown
(issue 28): exact, no messages.

Held to account against independent computations: every exchange's earliest arrivals and
deliverers equal the forward label scan the event replay routes with; on a periodic
hand-over plan it is the fleet referee's steady state; on an irregular ("flown") timeline
the seeded replay agrees within its CI; integrated by brute force over generation times
where some messages are never delivered; and the replay's message budget thins alike."""

from __future__ import annotations

import numpy as np
import pytest

from mavferry.core.route import Route
from mavferry.dtn.fleet import (
    FleetPlan,
    _forward,
    _groups,
    earliest_arrivals_by,
    fleet_ad,
    fleet_figures,
    fleet_timeline,
    fleet_timeline_ad,
    plan_legs_s,
    replay_fleet,
)
from mavferry.timing.flight import flight_or_constant


def _hand_over(network1) -> FleetPlan:
    """Two ferries sharing B and C (hand-overs pay), a third on the whole tour."""
    routes = (Route.parse("A,B,C,B"), Route.parse("B,C,D,C"), Route.parse("A,B,C,D,C,B"))
    return FleetPlan(routes, (0.0, 37.0, 90.0))


def _timeline(network1, plan: FleetPlan, laps: int, jitter: float, seed: int):
    """The plan's visits over ``laps`` longest laps, every gap of each ferry stretched by up
    to ``jitter`` (a 'flown' timeline); (ferries, nodes, times, longest lap)."""
    legs = plan_legs_s(network1, plan, flight_or_constant(network1, None))
    top = max(float(leg.sum()) for leg in legs)
    f, v, t = fleet_timeline(plan.indices(network1), legs, plan.offsets_s, 0.0, laps * top)
    rng = np.random.default_rng(seed)
    for k in range(plan.k):
        own = np.flatnonzero(f == k)
        gaps = np.diff(t[own]) * rng.uniform(1.0, 1.0 + jitter, size=len(own) - 1)
        t[own] = t[own[0]] + np.concatenate(([0.0], np.cumsum(gaps)))
    return f, v, t, top


def test_every_exchange_matches_the_forward_scan(network1):
    f, v, t, _ = _timeline(network1, _hand_over(network1), 6, 0.3, seed=2)
    order = np.lexsort((v, t))
    f, v, t = f[order], v[order], t[order]
    _, ea, by = earliest_arrivals_by(network1.n, 3, f, v, t)
    groups = _groups(v, t)
    g_node = np.array([v[s] for s, _ in groups])
    g_time = np.array([t[s] for s, _ in groups])
    g_ferries = [{int(x) for x in f[s:e]} for s, e in groups]
    handed = 0
    for g in range(len(groups)):
        arrive, who = _forward(g, network1.n, g_node, g_time, g_ferries)
        assert np.array_equal(ea[g], arrive)
        done = np.isfinite(arrive)
        assert np.array_equal(by[g][done], who[done])
        handed += int(np.isfinite(arrive).sum())
    assert handed > 0 and np.isinf(ea).any()  # journeys, and some cut off by the end


def test_periodic_plan_is_the_fleet_referee(network1):
    plan = _hand_over(network1)
    f, v, t, top = _timeline(network1, plan, 60, 0.0, seed=0)
    ref = fleet_ad(network1, plan, horizon_laps=400)
    got = fleet_timeline_ad(f, v, t, network1.rate_matrix, start_s=5 * top, end_s=45 * top)
    assert got.ad_s == pytest.approx(ref.ad_s, rel=2 * ref.spread_s / ref.ad_s + 1e-9)
    assert got.delivery_ratio == pytest.approx(1.0)
    assert sum(got.ferry_share) == pytest.approx(1.0)


def test_flown_timeline_matches_the_replay_within_its_ci(network1):
    f, v, t, top = _timeline(network1, _hand_over(network1), 200, 0.3, seed=4)
    end = t.max() - 4 * top
    exact = fleet_timeline_ad(f, v, t, network1.rate_matrix, start_s=top, end_s=end)
    sim = replay_fleet((f, v, t), network1.rate_matrix, start_s=top, end_s=end,
                       rng=np.random.default_rng(1))  # fmt: skip
    assert abs(sim.ad_s - exact.ad_s) <= 2.5 * sim.ci95_s
    share = np.array(sim.ferry_delivered) / sim.delivered
    assert np.abs(share - np.array(exact.ferry_share)).max() < 0.02
    both = fleet_figures((f, v, t), network1.rate_matrix, start_s=top, end_s=end,
                         rng=np.random.default_rng(1))  # fmt: skip
    assert both.exact and both.ad_s == exact.ad_s and both.sim_ad_s == sim.ad_s
    assert both.ci95_s == sim.ci95_s and both.delivery_ratio == exact.delivery_ratio


def test_equals_brute_force_with_undelivered_messages(network1):
    """A short timeline: late messages never arrive. Midpoint rule over generation times,
    each message routed by the forward scan from its pick-up."""
    f, v, t, _ = _timeline(network1, _hand_over(network1), 2, 0.3, seed=6)
    order = np.lexsort((v, t))
    f, v, t = f[order], v[order], t[order]
    groups = _groups(v, t)
    g_node = np.array([v[s] for s, _ in groups])
    g_time = np.array([t[s] for s, _ in groups])
    g_ferries = [{int(x) for x in f[s:e]} for s, e in groups]
    lam = network1.rate_matrix
    lo, hi, steps = 0.0, float(t.max()), 3000
    num = den = gen = 0.0
    dt = (hi - lo) / steps
    for s in range(steps):
        at = lo + (s + 0.5) * dt
        for i in range(network1.n):
            later = [g for g in range(len(groups)) if g_node[g] == i and g_time[g] >= at]
            arrive = _forward(later[0], network1.n, g_node, g_time, g_ferries)[0] if later else None
            for j in range(network1.n):
                if i == j or lam[i, j] <= 0:
                    continue
                gen += lam[i, j] * dt
                if arrive is not None and np.isfinite(arrive[j]):
                    num += lam[i, j] * dt * (arrive[j] - at)
                    den += lam[i, j] * dt
    got = fleet_timeline_ad(f, v, t, lam, start_s=lo, end_s=hi)
    assert 0.2 < got.delivery_ratio < 0.95
    assert got.delivery_ratio == pytest.approx(den / gen, abs=2e-3)
    assert got.ad_s == pytest.approx(num / den, rel=2e-3)


def test_replay_budget_thins_every_flow(network1):
    f, v, t, top = _timeline(network1, _hand_over(network1), 100, 0.3, seed=8)
    end = t.max() - 4 * top
    expected = float(network1.rate_matrix.sum()) * (end - top)
    full = replay_fleet((f, v, t), network1.rate_matrix, start_s=top, end_s=end,
                        rng=np.random.default_rng(3))  # fmt: skip
    thin = replay_fleet((f, v, t), network1.rate_matrix, start_s=top, end_s=end,
                        rng=np.random.default_rng(3), max_messages=int(expected / 4))  # fmt: skip
    assert full.share == 1.0 and thin.share == pytest.approx(0.25, rel=1e-3)
    assert thin.messages == pytest.approx(full.messages / 4, rel=0.05)
    exact = fleet_timeline_ad(f, v, t, network1.rate_matrix, start_s=top, end_s=end).ad_s
    assert abs(thin.ad_s - exact) <= 2.5 * thin.ci95_s and thin.ci95_s > full.ci95_s
