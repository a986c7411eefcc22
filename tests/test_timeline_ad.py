"""The referee's closed form over a timeline of visits (issue 28): exact figures of any
timeline, planned or flown, without messages.

Held to account three ways: on a periodic timeline it is the cycle's analytic AD; on an
irregular ("flown") timeline it agrees with the seeded event replay within the replay's
CI; and it equals an independent brute-force computation (every message's delay by a
scan of the visits, integrated numerically over a fine grid of generation times)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavferry.core.route import Route
from mavferry.dtn.metrics import replay, route_timeline, sample_share, timeline_ad
from mavferry.dtn.timelines import Visit, compare_timelines
from mavferry.timing.cycles import analytic_ad_cycle


def _jittered(network1, laps: int, seed: int) -> tuple[list[int], list[float]]:
    """A 'flown' timeline: network1's A,B,C,D,C,B with every leg stretched by 0-30 %."""
    idx = Route(("A", "B", "C", "D", "C", "B")).validate(network1)
    nodes, times = route_timeline(network1, idx, laps)
    rng = np.random.default_rng(seed)
    legs = np.diff(times) * rng.uniform(1.0, 1.3, size=len(times) - 1)
    return nodes, [0.0, *np.cumsum(legs).tolist()]


def test_periodic_timeline_is_the_cycles_analytic_ad(network1):
    idx = Route(("A", "B", "C", "D", "C", "B")).validate(network1)
    legs = network1.leg_time_s[idx, np.roll(idx, -1)]
    lap = float(legs.sum())
    nodes, times = route_timeline(network1, idx, 40)
    # a window of whole laps, far from both ends: the steady state
    res = timeline_ad(nodes, times, network1.rate_matrix, start_s=5 * lap, end_s=30 * lap)
    assert res.ad_s == pytest.approx(analytic_ad_cycle(legs, network1.rate_matrix, idx), rel=1e-9)
    assert res.delivery_ratio == pytest.approx(1.0)


def test_irregular_timeline_matches_the_event_replay_within_its_ci(network1):
    nodes, times = _jittered(network1, 300, seed=3)
    end = times[-1] - 3 * (times[-1] / 300)  # every message of the window delivered
    exact = timeline_ad(nodes, times, network1.rate_matrix, start_s=0.0, end_s=end)
    sim = replay(nodes, times, network1.rate_matrix, start_s=0.0, end_s=end,
                 rng=np.random.default_rng(0))  # fmt: skip
    assert abs(sim.ad_s - exact.ad_s) <= 2 * sim.ci95_s
    assert sim.delivery_ratio == pytest.approx(1.0) and exact.delivery_ratio == pytest.approx(1.0)


def _brute_force(nodes, times, rates, start_s, end_s, steps):
    """Independent: midpoint rule over generation times, each delay by a plain scan."""
    visits = sorted(zip(times, nodes, strict=True))
    n = rates.shape[0]
    num = den = gen = 0.0
    dt = (end_s - start_s) / steps
    for s in range(steps):
        t = start_s + (s + 0.5) * dt
        for i in range(n):
            pick = next((tv for tv, v in visits if v == i and tv >= t), None)
            for j in range(n):
                if rates[i, j] <= 0:
                    continue
                gen += rates[i, j] * dt
                if pick is None:
                    continue
                drop = next((tv for tv, v in visits if v == j and tv > pick), None)
                if drop is None:
                    continue
                num += rates[i, j] * dt * (drop - t)
                den += rates[i, j] * dt
    return num / den, den / gen


def test_equals_an_independent_computation_with_undelivered_messages(network1):
    """A short timeline whose last messages are never delivered: the AD counts the
    delivered ones and the delivery ratio the rest, as the brute force does."""
    nodes, times = _jittered(network1, 2, seed=5)
    end = times[-1]
    exact = timeline_ad(nodes, times, network1.rate_matrix, start_s=0.0, end_s=end)
    ad, ratio = _brute_force(nodes, times, network1.rate_matrix, 0.0, end, 4000)
    assert exact.ad_s == pytest.approx(ad, rel=2e-3)
    assert exact.delivery_ratio == pytest.approx(ratio, rel=2e-3)
    assert exact.delivery_ratio < 0.9


def test_a_thinned_replay_is_a_stated_unbiased_sample(network1):
    nodes, times = _jittered(network1, 300, seed=3)
    end = times[-1] - 3 * (times[-1] / 300)
    exact = timeline_ad(nodes, times, network1.rate_matrix, start_s=0.0, end_s=end)
    budget = 5_000
    share = sample_share(network1.total_rate, end, budget)
    assert 0 < share < 1
    sim = replay(nodes, times, network1.rate_matrix, start_s=0.0, end_s=end,
                 rng=np.random.default_rng(1), max_messages=budget)  # fmt: skip
    assert sim.share == pytest.approx(share)
    assert sim.generated < 1.2 * budget
    assert abs(sim.ad_s - exact.ad_s) <= 2 * sim.ci95_s


def test_compare_timelines_scores_both_exactly(network1):
    p_nodes, p_times = _jittered(network1, 40, seed=0)
    planned = [Visit(v, t) for v, t in zip(p_nodes, p_times, strict=True)]
    shifted = [Visit(v, t + 7.0) for v, t in zip(p_nodes, p_times, strict=True)]
    assert compare_timelines(network1, planned, shifted, lap_visits=6).relative_gap == (
        pytest.approx(0.0, abs=1e-12)
    )  # the same timeline on another clock: no noise at all
    flown = [Visit(v, 1.02 * t + 7.0) for v, t in zip(p_nodes, p_times, strict=True)]
    cmp = compare_timelines(network1, planned, flown, lap_visits=6, seed=0)
    # 2 % slower legs: about 2 % more delay (the window's edges move a little)
    assert cmp.relative_gap == pytest.approx(0.02, abs=0.004)
    assert cmp.sim_share == 1.0 and cmp.sim_messages > 0
    assert math.isfinite(cmp.flown.ci95_s)


def test_a_large_network_replays_all_at_once_and_still_estimates_the_exact_ad():
    """Above PAIR_LOOP_MAX_NODES the replay draws every message at once (another draw
    order, the same process): within its CI of the closed form, and seeded."""
    from mavferry.dtn.metrics import PAIR_LOOP_MAX_NODES
    from mavferry.learners.scale_layouts import scale_scenario

    sc = scale_scenario(PAIR_LOOP_MAX_NODES + 20, "clusters")
    idx = list(range(sc.n))
    nodes, times = route_timeline(sc, idx, 12)
    lap = times[sc.n]
    rng = np.random.default_rng(0)
    flown = (np.asarray(times) * rng.uniform(1.0, 1.01, size=len(times))).tolist()
    flown.sort()
    exact = timeline_ad(nodes, flown, sc.rate_matrix, start_s=lap, end_s=9 * lap)
    kw = {"start_s": lap, "end_s": 9 * lap, "max_messages": 300_000}
    sim = replay(nodes, flown, sc.rate_matrix, rng=np.random.default_rng(2), **kw)
    again = replay(nodes, flown, sc.rate_matrix, rng=np.random.default_rng(2), **kw)
    assert sim == again and sim.share < 1 and sim.generated < 1.1 * 300_000
    assert abs(sim.ad_s - exact.ad_s) <= 2 * sim.ci95_s
    assert sim.delivery_ratio == pytest.approx(exact.delivery_ratio, abs=0.01)
