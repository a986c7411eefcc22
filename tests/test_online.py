"""The online ferry (issue 18): the event simulator against the analytic AD, the rate
estimator, knowledge modes, determinism, and outages under every controller."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavferry.core.route import Route
from mavferry.core.scenario import Outage, Traffic, load_scenario
from mavferry.dtn.metrics import analytic_ad
from mavferry.dtn.online import CycleController, Knowledge, OnlineSim, run
from mavferry.learners.online import PolicyController
from mavferry.planners.online import ReplanController, fixed_controller, oracle_cycle

BEST1 = "A,B,C,D,C,B"


def test_fixed_cycle_reproduces_the_analytic_ad(network1):
    """Poisson traffic, a fixed cycle: the simulated AD's CI covers the closed form."""
    route = Route.parse(BEST1)
    sim = OnlineSim(network1, horizon_s=36_000.0, seed=3)
    res = run(sim, CycleController(route.validate(network1)))
    ref = analytic_ad(network1, route)
    assert abs(res.ad_s - ref) <= res.ad_ci95_s, (res.ad_s, res.ad_ci95_s, ref)
    assert res.ad_ci95_s < 0.02 * ref
    assert res.lost == 0 and res.delivery_ratio > 0.99 and res.counted > 30_000


def test_fixed_cycle_with_another_seed_and_route(seed_network):
    route = Route(seed_network.ids)
    res = run(
        OnlineSim(seed_network, horizon_s=20_000.0, seed=11),
        CycleController(route.validate(seed_network)),
    )
    ref = analytic_ad(seed_network, route)
    # 3 half-widths: four scenarios at once must not fail one time in twenty
    assert abs(res.ad_s - ref) <= 3 * res.ad_ci95_s


def test_onoff_with_no_off_time_is_poisson_at_the_on_rate(network1):
    onoff = dataclasses.replace(
        network1, traffic=Traffic(model="onoff", mean_on_s=300.0, mean_off_s=0.0)
    )
    route = Route.parse(BEST1)
    ctl = CycleController(route.validate(network1))
    a = run(OnlineSim(onoff, horizon_s=20_000.0, seed=5, knowledge=Knowledge("beacons")), ctl)
    b = run(OnlineSim(network1, horizon_s=20_000.0, seed=5, knowledge=Knowledge("beacons")), ctl)
    assert a == b
    assert abs(a.ad_s - analytic_ad(network1, route)) <= 3 * a.ad_ci95_s


def test_bursts_make_the_ad_noisier_not_different_for_a_fixed_cycle(missions_dir):
    """A fixed cycle's AD does not depend on when the messages come (they are independent of
    the ferry's phase): on/off traffic with proportional on rates gives the analytic AD."""
    sc = load_scenario(missions_dir / "network1-onoff.toml")
    route = Route.parse(BEST1)
    res = run(OnlineSim(sc, horizon_s=72_000.0, seed=2), CycleController(route.validate(sc)))
    assert abs(res.ad_s - analytic_ad(sc, route)) <= 3 * res.ad_ci95_s


@pytest.mark.parametrize("mode", ["observed", "beacons"])
def test_rate_estimates_converge(network1, mode):
    """With M = ∞ the estimate is (counts + λ₀ s₀) / (exposure + s₀): within 4 Poisson sigmas
    of the true rate plus the prior's pull λ₀ s₀ / T."""
    k = Knowledge(mode, memory_s=math.inf)
    sim = OnlineSim(network1, horizon_s=40_000.0, seed=9, knowledge=k, drain_s=0.0)
    run(sim, CycleController(Route.parse(BEST1).validate(network1)))
    lam_hat, lam = sim.rate_estimates(), network1.rate_matrix
    exposure = sim.est_b
    assert np.all(exposure > 0.95 * sim.t)
    for i in range(4):
        for j in range(4):
            if i != j:
                bound = (
                    4 * math.sqrt(lam[i, j] / exposure[i])
                    + k.prior_s * abs(k.prior_rate - lam[i, j]) / exposure[i]
                )
                assert abs(lam_hat[i, j] - lam[i, j]) <= bound, (i, j, lam_hat[i, j], lam[i, j])


def test_rate_estimates_forget_and_track_a_change(tmp_path, network1):
    """A schedule that multiplies every rate by 4 after 20,000 s: estimates with M = 1,800 s
    follow within 25 % after three time constants."""
    sched = Traffic(model="schedule", day_s=1e9, periods=(
        dataclasses.replace(_period(0.0, 1.0)), _period(20_000.0, 4.0)))  # fmt: skip
    sc = dataclasses.replace(network1, traffic=sched)
    sim = OnlineSim(sc, horizon_s=26_000.0, seed=1, knowledge=Knowledge("observed"), drain_s=0.0)
    run(sim, CycleController(Route.parse(BEST1).validate(sc)))
    ratio = (
        sim.rate_estimates()[~np.eye(4, dtype=bool)] / network1.rate_matrix[~np.eye(4, dtype=bool)]
    )
    assert np.all(np.abs(ratio - 4.0) < 1.0), ratio


def _period(start, factor):
    from mavferry.core.scenario import Period

    return Period(start_s=start, factors=(factor,) * 4)


def test_beacons_know_the_buffers_better_than_observation(missions_dir):
    sc = load_scenario(missions_dir / "network1-onoff.toml")
    errs = {}
    for mode in ("observed", "beacons", "full"):
        sim = OnlineSim(
            sc, horizon_s=6_000.0, seed=4, knowledge=Knowledge(mode, beacon_period_s=30.0)
        )
        ctl = CycleController(Route.parse(BEST1).validate(sc))
        ctl.reset(sim)
        err = []
        while sim.t < 6_000.0:
            b = sim.belief()
            err.append(float(np.abs(b.waiting - sim.true_waiting()).sum()))
            sim.step(ctl.decide(b))
        errs[mode] = np.mean(err)
    assert errs["full"] == 0.0
    assert errs["beacons"] < 0.5 * errs["observed"], errs


def test_same_seed_same_result(missions_dir):
    sc = load_scenario(missions_dir / "network2-onoff.toml")
    init = Route.parse("A,B,C,D,B").validate(sc)
    res = [run(OnlineSim(sc, horizon_s=3_000.0, seed=s, knowledge=Knowledge("beacons")), ReplanController(init))
           for s in (1, 1, 2)]  # fmt: skip
    assert res[0] == res[1]
    assert res[0] != res[2]


def test_knowledge_and_sim_arguments_are_checked(network1):
    with pytest.raises(ValueError, match="knowledge 'psychic'"):
        Knowledge("psychic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="beacon_period_s"):
        Knowledge("beacons", beacon_period_s=0.0)
    with pytest.raises(ValueError, match="warmup_s"):
        OnlineSim(network1, horizon_s=100.0, warmup_s=100.0)
    sim = OnlineSim(network1, horizon_s=100.0)
    with pytest.raises(ValueError, match="not a node index"):
        sim.step(4)


# ---- outages ------------------------------------------------------------------------------

DOWN, BACK = 3600.0, 7200.0


@pytest.fixture(scope="module")
def outage1(missions_dir):
    sc = load_scenario(missions_dir / "network1-outage.toml")
    assert sc.traffic.outages == (Outage(node=3, start_s=DOWN, end_s=BACK),)
    return sc


@pytest.fixture(scope="module")
def td0_agent(outage1):
    from mavferry.dtn.env import FerryEnv
    from mavferry.learners import td0

    return td0.train(td0.TD0Config(episodes=30, seed=0), FerryEnv(outage1)).agent


def _controllers(sc, agent):
    init = Route.parse(BEST1).validate(sc)
    return {
        "fixed": lambda: fixed_controller(sc, Route.parse(BEST1)),
        "replan": lambda: ReplanController(init),
        "td0": lambda: PolicyController(agent),
    }


@pytest.mark.parametrize(
    ("name", "mode"),
    [
        ("fixed", "full"),
        *((c, m) for c in ("replan", "td0") for m in ("full", "observed", "beacons")),
    ],
)
def test_outage_loses_nothing_and_adaptive_ferries_skip_the_dead_node(
    outage1, td0_agent, mode, name
):
    know = Knowledge(mode, probe_s=600.0)
    sim = OnlineSim(outage1, horizon_s=9_000.0, seed=1, knowledge=know)
    res = run(sim, _controllers(outage1, td0_agent)[name]())
    assert res.lost == 0 and res.delivery_ratio > 0.98
    nodes, times = np.array(res.visit_nodes), np.array(res.visit_times_s)
    at_d = times[nodes == 3]
    lap = Route.parse(BEST1).lap_time_s(outage1)
    # every message for D generated before the outage and still aboard was delivered after it
    assert np.any(at_d >= BACK) and np.min(
        at_d[at_d >= BACK]
    ) - BACK <= 2 * lap + know.beacon_period_s + know.probe_s * (mode == "observed")
    down_visits = int(np.sum((at_d >= DOWN) & (at_d < BACK)))
    if name == "fixed":
        assert down_visits >= (BACK - DOWN) / lap - 1  # the oracle fixed cycle keeps going
    elif mode == "observed":  # finds it down, then probes it every probe_s
        assert down_visits <= (BACK - DOWN) / know.probe_s + 1
    else:  # stops within one lap of the outage (beacons: of the first missed report)
        first_known = DOWN + (
            know.beacon_period_s + know.beacon_delay_s if mode == "beacons" else 0.0
        )
        assert np.all(at_d[(at_d >= first_known + lap) & (at_d < BACK)].size == 0)
        # ... and comes back within one lap of its return (beacons: of its first report)
        back_known = BACK + (
            know.beacon_period_s + know.beacon_delay_s if mode == "beacons" else 0.0
        )
        assert np.min(at_d[at_d >= BACK]) <= back_known + lap


def test_starvation_guard_bounds_the_gaps(missions_dir, td0_agent):
    """With the guard a node with traffic is never left for much longer than ``max_gap_s``
    (plus the flights to the other due nodes first)."""
    sc = load_scenario(missions_dir / "network4-onoff.toml")
    from mavferry.dtn.env import FerryEnv
    from mavferry.dtn.traffic import mean_scenario
    from mavferry.learners import td0

    agent = td0.train(td0.TD0Config(episodes=30, seed=0), FerryEnv(mean_scenario(sc))).agent
    guard = 1200.0
    res = run(OnlineSim(sc, horizon_s=20_000.0, seed=0), PolicyController(agent, max_gap_s=guard))
    nodes, times = np.array(res.visit_nodes), np.array(res.visit_times_s)
    slack = sc.n * float(np.max(sc.leg_time_s))
    for i in range(sc.n):
        gaps = np.diff(times[nodes == i])
        assert gaps.max() <= guard + slack, (i, gaps.max())
    assert res.lost == 0


def test_regime_cycle_ad_bounds_what_the_on_off_state_can_buy():
    """Per-regime best cycles never lose to the oracle cycle; with off = on they are it."""
    from mavferry.core.scenario import random_scenario
    from mavferry.planners.online import regime_cycle_ad

    base = random_scenario(3, seed=3)
    bursty = dataclasses.replace(
        base, traffic=Traffic(model="onoff", mean_on_s=300.0, mean_off_s=900.0)
    )
    regime, fixed = regime_cycle_ad(bursty)
    assert regime <= fixed + 1e-9
    assert math.isclose(fixed, analytic_ad(base, oracle_cycle(bursty)), rel_tol=1e-9)
    flat = dataclasses.replace(bursty, traffic=dataclasses.replace(bursty.traffic, off_factor=1.0))
    regime, fixed = regime_cycle_ad(flat)
    assert math.isclose(regime, fixed, rel_tol=1e-9)
    with pytest.raises(ValueError, match="only under onoff"):
        regime_cycle_ad(base)


def test_regime_cycle_ad_sampled_converges_to_the_enumeration():
    """With ``samples``, regimes drawn from P(S): the Monte Carlo estimate of both sums, within
    a few standard errors of the exact enumeration on six nodes (64 regimes), closer with
    more samples; seeded."""
    from mavferry.core.scenario import random_scenario
    from mavferry.planners.online import regime_cycle_ad

    sc = dataclasses.replace(
        random_scenario(6, seed=5), traffic=Traffic(model="onoff", mean_on_s=300.0,
                                                    mean_off_s=900.0)
    )  # fmt: skip
    regime, fixed = regime_cycle_ad(sc)
    assert regime < fixed * 0.999  # bursts that some regime's cycle serves better
    errors = []
    for n in (50, 800):
        r, f = regime_cycle_ad(sc, samples=n, seed=1)
        assert (r, f) == regime_cycle_ad(sc, samples=n, seed=1)  # seeded
        errors.append(abs(r / f - regime / fixed))
    assert errors[1] < 0.01 * (regime / fixed) and errors[1] <= errors[0] + 1e-3
    with pytest.raises(ValueError, match="samples"):
        regime_cycle_ad(sc, samples=0)


def test_the_oracle_on_the_scenarios_own_legs_is_its_oracle(network1):
    """``oracle_cycle(scenario, legs)`` with the scenario's own legs (a constant-timing run's
    stop-to-stop legs) is the cached oracle, not a second search; other legs are searched."""
    import numpy as np

    sc = dataclasses.replace(
        network1, traffic=Traffic(model="onoff", mean_on_s=300.0, mean_off_s=900.0)
    )
    assert oracle_cycle(sc, np.array(sc.leg_time_s)) is oracle_cycle(sc)
    longer = np.array(sc.leg_time_s) * 1.5
    assert oracle_cycle(sc, longer) is not oracle_cycle(sc)
    assert oracle_cycle(sc, longer) is oracle_cycle(sc, longer.copy())  # cached by value
