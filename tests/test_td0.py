"""TD(0) with linear value approximation: it learns, it is deterministic, it saves."""

from __future__ import annotations

import numpy as np
import pytest

from mavferry.dtn.metrics import analytic_ad
from mavferry.dtn.model import FerryModel
from mavferry.learners.td0 import TD0Agent, TD0Config, train
from mavferry.planners.baselines import round_robin
from mavferry.planners.extract import extract_route


def test_learning_beats_round_robin_and_untrained(network1):
    untrained = TD0Agent(FerryModel.of(network1))
    before = extract_route(network1, untrained.model, untrained.policy)
    res = train(TD0Config(episodes=10), network1)
    rr = analytic_ad(network1, round_robin(network1))
    assert res.extraction.ad_s == pytest.approx(analytic_ad(network1, res.route))
    assert res.extraction.ad_s < 0.85 * rr  # 96.2 s vs 128.7 s
    assert before.ad_s > res.extraction.ad_s  # zero weights ping-pong between neighbours
    assert len(res.curve.returns) == 10
    assert np.all(np.isfinite(res.agent.w_base))


def test_same_seed_same_route(network1):
    a = train(TD0Config(episodes=5, seed=3), network1)
    b = train(TD0Config(episodes=5, seed=3), network1)
    assert a.route == b.route
    assert np.array_equal(a.agent.w_base, b.agent.w_base)


@pytest.mark.parametrize("features", ["seed", "position"])
def test_save_load_round_trip(network1, tmp_path, features):
    res = train(TD0Config(episodes=3, features=features), network1)
    path = res.agent.save(tmp_path)
    agent = TD0Agent.load(path, network1)
    assert agent.features == features
    again = extract_route(network1, agent.model, agent.policy)
    assert again.route == res.route


def test_load_rejects_other_scenario(network1, seed_network, tmp_path):
    path = train(TD0Config(episodes=1), network1).agent.save(tmp_path)
    if seed_network.n != network1.n:
        with pytest.raises(ValueError, match="not td0"):
            TD0Agent.load(path, seed_network)


def test_weights_stay_bounded_with_seed_step_size(network1):
    """α = 0.3 (Table I) with the normalised step: no divergence."""
    res = train(TD0Config(episodes=20, alpha=0.3, epsilon=0.3), network1)
    assert np.abs(res.agent.w_base).max() < 1e4


def test_config_validation():
    with pytest.raises(ValueError):
        TD0Config(episodes=0)
    with pytest.raises(ValueError):
        TD0Config(features="bogus")  # type: ignore[arg-type]


@pytest.mark.parametrize("beta", [0.0, 1e-7, 0.01, 0.1])
def test_vectorised_reward_matches_scalar(beta):
    from mavferry.dtn.model import reward_integral, reward_integrals

    d = np.array([0.0, 1e-3, 5.0, 34.0, 100.0])
    expect = [reward_integral(3.0, 1.2, float(x), beta) for x in d]
    assert np.allclose(reward_integrals(3.0, 1.2, d, beta), expect, rtol=1e-12, atol=0)
