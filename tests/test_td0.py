"""TD(0) with linear value approximation: it learns, it is deterministic, it saves."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mavferry.core.scenario import network_fingerprint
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
    """Every other seed network is refused, including network2 (also 4 nodes), and so
    is network1 with one rate changed; network1 itself loads."""
    path = train(TD0Config(episodes=1), network1).agent.save(tmp_path)
    if seed_network == network1:
        assert TD0Agent.load(path, seed_network).model.scenario == network1
        rates = [list(r) for r in network1.rates]
        rates[0][1] += 0.01
        other = replace(network1, rates=tuple(tuple(r) for r in rates))
    else:
        other = seed_network
    with pytest.raises(ValueError, match="trained on scenario 'network1'") as exc:
        TD0Agent.load(path, other)
    assert "fingerprint" in str(exc.value) and "\n" not in str(exc.value)


def test_load_refuses_model_without_fingerprint(network1, tmp_path):
    import json

    path = train(TD0Config(episodes=1), network1).agent.save(tmp_path)
    with np.load(path) as data:
        arrays = dict(data)
    meta = json.loads(str(arrays["meta"]))
    del meta["network_fingerprint"]
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match="without a scenario fingerprint"):
        TD0Agent.load(path, network1)


def test_network_fingerprint_is_nodes_and_rates(network1):
    assert network_fingerprint(network1) == network_fingerprint(replace(network1, name="renamed"))
    moved = replace(
        network1, nodes=(replace(network1.nodes[0], lat_deg=41.31), *network1.nodes[1:])
    )
    assert network_fingerprint(moved) != network_fingerprint(network1)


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
