"""Issue 26, third round: the rollout with two base policies (the cycle and the cycle
skipping the nodes believed idle, :mod:`mavferry.planners.multibase`)."""

from __future__ import annotations

import numpy as np

from mavferry.dtn.family import two_villages
from mavferry.dtn.online import OnlineSim, run
from mavferry.learners.online import RolloutParams
from mavferry.pipeline.adaptive_family import bench_family
from mavferry.planners.baselines import tsp
from mavferry.planners.multibase import MultiBaseRollout, multibase_controller
from mavferry.planners.online import RolloutController


def test_multibase_scores_never_above_any_base_and_its_twins_are_flyable_plans():
    sc = two_villages().scenario
    tour = tsp(sc).validate(sc)
    mb = multibase_controller(sc, complete_laps=1.5, lookahead=2, others=(tour,))
    sim = OnlineSim(sc, horizon_s=3600.0, seed=3)
    mb.reset(sim)
    twins = lower = 0
    for _ in range(40):
        b = sim.belief()
        cand = np.flatnonzero(~b.down & (np.arange(sc.n) != b.pos))
        _, seqs, times = mb.plans(b.pos, cand)
        got = mb.score(b, seqs, times)
        bases = [RolloutController.score(mb, b, seqs, times)]
        twin = mb.skipping(b, seqs, times)
        if twin is not None:
            twins += 1
            nodes, t = twin
            bases.append(RolloutController.score(mb, b, nodes, t))
            kept = t < 1e17
            for r in range(len(cand)):  # a real plan: the cycle's order, leg by leg, idle left out
                k = int(kept[r].sum())
                assert np.allclose(np.diff(t[r, :k]), mb.legs[nodes[r, : k - 1], nodes[r, 1:k]])
                end = times[r, 0] + mb.skip_laps * mb.lap_s
                want = [int(x) for j, x in enumerate(seqs[r])
                        if j == 0 or not (mb.idle(b)[x] and times[r, j] < end)]  # fmt: skip
                assert nodes[r, :k].tolist() == want
        t_tour = times[:, :1] + mb._other_tails[0][1][seqs[:, 0]]
        bases.append(RolloutController.score(
            mb, b, np.concatenate([seqs[:, :1], mb._other_tails[0][0][seqs[:, 0]]], axis=1),
            np.concatenate([times[:, :1], t_tour], axis=1)))  # fmt: skip
        for base in bases:  # the improvement property's premise: min over the bases
            assert np.all(got <= base * (1 + 1e-12))
        lower += int(np.sum(got < bases[0] * (1 - 1e-9)))  # another base beat the cycle
        sim.step(mb.decide(b))
    assert twins > 5 and lower > 0  # the villages' sources are off most of the time


def test_multibase_is_seeded_and_loses_nothing():
    sc = two_villages().scenario
    a = run(OnlineSim(sc, horizon_s=1800.0, seed=1), multibase_controller(sc, lookahead=2))
    b = run(OnlineSim(sc, horizon_s=1800.0, seed=1), multibase_controller(sc, lookahead=2))
    assert a.ad_s == b.ad_s and a.batch_ad_s == b.batch_ad_s and a.lost == 0
    c = run(OnlineSim(sc, horizon_s=1800.0, seed=2), multibase_controller(sc, lookahead=2))
    assert c.ad_s != a.ad_s


def test_rollout_params_build_the_skipping_rollout():
    p = RolloutParams(1.5, 2, skip=True, guard_laps=4.0)
    assert p.label == "c1.5-L2-gamma-skip-g4"
    ctl = p.controller(two_villages().scenario)
    assert isinstance(ctl, MultiBaseRollout) and ctl.guard_laps == 4.0
    assert not isinstance(RolloutParams().controller(two_villages().scenario), MultiBaseRollout)


def test_family_bench_flies_rollout_mb():
    out = bench_family(count=1, hours=0.4, controllers=("fixed", "rollout-mb"), modes=("full",))
    (row,) = [r for r in out["rows"] if r["controller"] == "rollout-mb"]
    assert row["knowledge"] == "full" and row["lost"] == 0 and 0.5 < row["ratio"] < 1.5
