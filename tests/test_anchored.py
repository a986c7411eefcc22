"""td0 with anchored features (issue 12): exact warm value, training, persistence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavferry.dtn.model import FerryModel
from mavferry.learners import td0
from mavferry.learners.anchored import AnchoredAgent
from mavferry.learners.benchrun import issue_scenario, scenario_of
from mavferry.planners.baselines import tsp


def test_warm_weights_are_the_exact_value_of_flying_the_reference() -> None:
    sc = issue_scenario(6, seed=1, kind="hot")
    model = FerryModel.of(sc, beta=0.002)
    ref = tsp(sc).indices(sc)
    agent = AnchoredAgent(model, ref)
    n, m = sc.n, len(ref)
    waiting, aboard = np.zeros((n, n)), np.zeros(n)
    p = 0
    for _ in range(2 * m + 3):  # fly the reference a while from empty buffers
        w2, a2, _, _ = model.expected_next(waiting, aboard, ref[p])
        p = (p + 1) % m
        waiting, aboard = w2[ref[p]], a2[ref[p]]
    pos = ref[p]
    v = agent.value(waiting, aboard, pos)
    total, disc = 0.0, 1.0
    while disc > 1e-9:  # the same flight, rewards summed directly (eq. 6, semi-MDP)
        k = ref[(p + 1) % m]
        w2, a2, rew, dur = model.expected_next(waiting, aboard, ref[p])
        total += disc * rew[k] * agent.reward_scale
        disc *= math.exp(-model.beta * dur[k])
        waiting, aboard, p = w2[k], a2[k], (p + 1) % m
    assert v == pytest.approx(total, rel=1e-6)


def test_auto_features_train_anchored_beyond_twelve_nodes_and_the_route_covers() -> None:
    sc = issue_scenario(14, seed=0, kind="cluster")
    cfg = td0.TD0Config(episodes=2, max_steps=30, anchor="tsp", seed=3)
    res = td0.train(cfg, sc)
    assert res.config["features"] == "anchored" and res.config["episodes"] == 2
    assert res.extraction.covers and set(res.route.nodes) == set(sc.ids)
    # one learner per β (anchor_beta and more_betas): 2 × 2 episodes of 30 steps
    assert math.isfinite(res.extraction.ad_s) and res.steps == 120
    assert len(res.curve.returns) == 2


def test_small_networks_keep_the_seed_position_features() -> None:
    cfg = td0.TD0Config(episodes=1, max_steps=5).resolved(4)
    assert cfg.features == "position" and cfg.episodes == 1
    assert td0.TD0Config().resolved(4).episodes == 100
    assert td0.TD0Config().resolved(20, multicopter=True).features == "position"


def test_anchored_save_and_load_give_the_same_policy(tmp_path) -> None:
    sc = scenario_of("uniform:13:2")
    model = FerryModel.of(sc, beta=0.001)
    agent = AnchoredAgent(model, tsp(sc).indices(sc), w=np.array([-0.9, -0.8, 1.1, 0.01]))
    agent.save(tmp_path)
    back = td0.TD0Agent.load(tmp_path / "td0.npz", sc)
    assert isinstance(back, AnchoredAgent)
    rng = np.random.default_rng(0)
    waiting, aboard = rng.uniform(0, 3, (13, 13)), rng.uniform(0, 3, 13)
    np.fill_diagonal(waiting, 0.0)
    for pos in range(13):
        assert back.policy(waiting, aboard, pos) == agent.policy(waiting, aboard, pos)
    np.testing.assert_allclose(
        back.q_values(waiting, aboard, 5), agent.q_values(waiting, aboard, 5)
    )


def test_issue_scenarios_are_seeded_and_shaped() -> None:
    a, b = issue_scenario(20, seed=1, kind="hot"), issue_scenario(20, seed=1, kind="hot")
    assert a == b and a.n == 20
    hot = np.flatnonzero(a.rate_matrix.sum(axis=1) > 0.2)
    assert len(hot) == 3
    u = issue_scenario(20, seed=1, kind="uniform").rate_matrix
    assert np.allclose(u[~np.eye(20, dtype=bool)], 0.01)
    with pytest.raises(ValueError):
        issue_scenario(5, kind="ring")
