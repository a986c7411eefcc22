"""Issue 26, second round: the rollout's cost to delivery (``drain_s``), the two-step
lookahead, the on/off posterior of the ``onoff`` estimator, and the flown costs the learned
terminal value is fitted on."""

from __future__ import annotations

import numpy as np
import pytest
from test_rollout import _expected_cost_by_steps

from mavferry.core.scenario import resolve_scenario
from mavferry.dtn.family import member, two_villages
from mavferry.dtn.online import Knowledge, OnlineSim, onoff_quiet_posterior, run
from mavferry.learners.online import ROLLOUT_GRID, RolloutParams, search_rollout_policy
from mavferry.planners.online import rollout_controller, rollout_costs


def _drained_cost_by_steps(seq, times, waiting, aboard, rates, gen_end, until, dt=0.05):
    """Independent reference: test_rollout's explicit Euler on the expected buffers, with
    generation stopping at ``gen_end``, ∫ N dt up to ``until`` (every message present or
    generated before ``gen_end``, to its delivery or to ``until``)."""
    zero = np.zeros_like(rates)
    return _expected_cost_by_steps(
        seq, times, waiting, aboard, rates, until, dt=dt,
        rate_at=lambda t: rates if t < gen_end else zero,
    )  # fmt: skip


def test_rollout_costs_to_delivery_match_an_independent_integration():
    rng = np.random.default_rng(4)
    n = 4
    rates = rng.uniform(0.0, 0.2, size=(n, n))
    np.fill_diagonal(rates, 0.0)
    waiting = rng.integers(0, 5, size=(n, n)).astype(float)
    np.fill_diagonal(waiting, 0.0)
    waiting[0] = 0.0
    aboard = rng.integers(0, 4, size=n).astype(float)
    seqs = np.array([[1, 2, 3, 0] * 4, [2, 1, 3, 0] * 4])
    times = np.cumsum(rng.uniform(20.0, 50.0, size=seqs.shape), axis=1)
    horizon, drain = 200.0, 150.0
    got = rollout_costs(np.zeros((n, n)), seqs, times, waiting, aboard, rates, horizon,
                        drain_s=drain)  # fmt: skip
    for r in range(2):
        ref = _drained_cost_by_steps(seqs[r], times[r], waiting, aboard, rates, horizon,
                                     horizon + drain)  # fmt: skip
        assert got[r] == pytest.approx(ref, rel=1e-3)  # Euler at 0.05 s: generation cut at T
    plain = rollout_costs(np.zeros((n, n)), seqs, times, waiting, aboard, rates, horizon)
    assert (got > plain).all()
    assert rollout_costs(np.zeros((n, n)), seqs, times, waiting, aboard, rates, horizon,
                         drain_s=0.0) == pytest.approx(plain, rel=1e-12)  # fmt: skip


def test_two_step_lookahead_scores_no_more_than_one_step():
    sc = two_villages().scenario
    one = rollout_controller(sc, complete_laps=1.5)
    two = rollout_controller(sc, complete_laps=1.5, lookahead=2)
    sim1 = OnlineSim(sc, horizon_s=1200.0, seed=2)
    sim2 = OnlineSim(sc, horizon_s=1200.0, seed=2)
    one.reset(sim1)
    two.reset(sim2)
    for _ in range(6):  # the same states: both fly the one-step choice
        b = sim1.belief()
        a1 = one.decide(b)
        two.decide(sim2.belief())
        assert one.last is not None and two.last is not None
        assert np.all(two.last[1] <= one.last[1] * (1 + 1e-12))
        two._p = one._p
        sim1.step(a1)
        sim2.step(a1)
    res = run(OnlineSim(sc, horizon_s=900.0, seed=0), rollout_controller(sc, lookahead=2))
    assert res.lost == 0 and res.counted > 0
    with pytest.raises(ValueError, match="lookahead"):
        rollout_controller(sc, lookahead=3)


def test_onoff_quiet_posterior_matches_a_stepped_filter():
    """The closed form against the forward filter stepped in small time steps."""
    to_off, to_on, lam_off, lam_on = 1 / 400.0, 1 / 2000.0, 0.1, 2.0
    for p0, gap in ((0.9, 3.0), (0.5, 40.0), (1.0, 400.0)):
        v = np.array([1.0 - p0, p0])
        q = np.array([[-to_on, to_on], [to_off, -to_off]])
        a = q - np.diag([lam_off, lam_on])
        steps = 20000
        step = np.eye(2) + a * (gap / steps)
        for _ in range(steps):
            v = v @ step
            v /= v.sum()
        got = onoff_quiet_posterior(p0, gap, to_off, to_on, lam_off, lam_on)
        assert got == pytest.approx(v[1], abs=2e-3)
    assert onoff_quiet_posterior(0.3, 0.0, to_off, to_on, lam_off, lam_on) == pytest.approx(0.3)
    # a long silence from a source silent when off: it is off
    assert onoff_quiet_posterior(0.9, 60.0, to_off, to_on, 0.0, lam_on) < 1e-3  # to_on / λ_on


def test_onoff_estimator_tracks_the_sources_state():
    """Observed pick-ups only: the posterior P(on) at the ferry's visits is closer to the
    true on/off state than the stationary share p_on, and the onoff estimator needs on/off
    traffic."""
    sc = member(0, 2).scenario
    sim = OnlineSim(sc, horizon_s=5400.0, seed=3,
                    knowledge=Knowledge(mode="observed", estimator="onoff"))  # fmt: skip
    ctl = rollout_controller(sc)
    ctl.reset(sim)
    err, err0 = [], []
    p_on = sc.traffic.p_on
    while sim.t < 5400.0:
        sim.step(ctl.decide(sim.belief()))
        i = sim.pos
        on = sim.real.segments[i].at(sim.t) == 1.0
        err.append(abs(sim.on_post[i] - on))
        err0.append(abs(p_on - on))
    assert float(np.mean(err)) < 0.75 * float(np.mean(err0)), (np.mean(err), np.mean(err0))
    with pytest.raises(ValueError, match="onoff estimator needs on/off traffic"):
        OnlineSim(resolve_scenario("network1"), horizon_s=60.0,
                  knowledge=Knowledge(mode="observed", estimator="onoff"))  # fmt: skip


def test_policy_search_keeps_a_choice_only_if_it_validates():
    """The search picks the training's best point; the guard keeps it only if its median
    on the validation networks beats the plain rollout's (the grid's first point)."""
    grid = ROLLOUT_GRID[:3]
    train = {grid[0].label: [1.0, 0.98], grid[1].label: [0.9, 0.95], grid[2].label: [0.99]}
    good = search_rollout_policy(
        grid, lambda p: train[p.label], lambda p: [0.97] if p == grid[1] else [0.99]
    )
    assert good.accepted and good.params == grid[1] and good.train_median[grid[1].label] == 0.925
    bad = search_rollout_policy(grid, lambda p: train[p.label], lambda p: [0.99])
    assert not bad.accepted and bad.params == grid[0] and bad.best == grid[1]
    assert bad.to_json()["params"] == "c0-L1-gamma"
    wide = RolloutParams(1.5, 2, expand=8)  # the number of first moves two steps expand
    assert wide.label == "c1.5-L2-gamma-e8" and RolloutParams(1.5, 2).label == "c1.5-L2-gamma"
    assert wide.controller_kwargs()["expand"] == 8
    with pytest.raises(ValueError):
        RolloutParams(expand=0)


def test_rollout_flies_the_family_choice_by_mode():
    """``rollout`` flies the variant the family search chose per knowledge mode (the flight
    is the explicitly parametrised one's, estimator included); ``rollout-plain`` the plain
    one; the ``onoff`` estimator only where it applies, and the result says which flew."""
    from mavferry.planners.online import ROLLOUT_DEFAULTS

    sc = member(0, 3).scenario
    want = {"full": "c0-L1-sim", "observed": "c0-L1-onoff", "beacons": "c1.5-L2-gamma"}
    for mode, label in want.items():
        know = Knowledge(mode=mode)  # type: ignore[arg-type]
        ctl = rollout_controller(sc)
        res = run(OnlineSim(sc, horizon_s=1800.0, knowledge=know, seed=0), ctl)
        assert ctl.variant.label == label and ctl.name == "rollout"
        assert res.estimator == ("onoff" if mode == "observed" else "gamma")
        v = ROLLOUT_DEFAULTS[mode]
        est = "onoff" if mode == "observed" else "gamma"
        by_hand = run(OnlineSim(sc, horizon_s=1800.0, seed=0,
                                knowledge=Knowledge(mode=mode, estimator=est)),  # type: ignore[arg-type]
                      rollout_controller(sc, complete_laps=v.complete_laps, lookahead=v.lookahead))  # fmt: skip
        assert res == by_hand
    plain = rollout_controller(sc, plain=True)
    res = run(OnlineSim(sc, horizon_s=1800.0, knowledge=Knowledge(mode="observed"), seed=0), plain)
    assert plain.name == "rollout-plain" and plain.variant.label == "c0-L1-gamma"
    assert res.estimator == "gamma" and res.to_json()["estimator"] == "gamma"
    # stationary traffic: no on/off model, the sim's estimator is kept (and said)
    poisson = resolve_scenario("network1")
    ctl = rollout_controller(poisson)
    res = run(OnlineSim(poisson, horizon_s=600.0, knowledge=Knowledge(mode="observed")), ctl)
    assert ctl.variant.label == "c0-L1-gamma" and res.estimator == "gamma"
    sim = OnlineSim(sc, horizon_s=600.0, knowledge=Knowledge(mode="beacons"), seed=0)
    sim.step(1)
    with pytest.raises(ValueError, match="before the first step"):
        sim.use_estimator("onoff")
