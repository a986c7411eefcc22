"""Deep Q-Learning: it visits every node, is deterministic, saves and loads."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from mavferry.dtn.metrics import analytic_ad  # noqa: E402
from mavferry.learners.dqn import DQNAgent, DQNConfig, train  # noqa: E402
from mavferry.learners.registry import load_agent  # noqa: E402
from mavferry.planners.baselines import round_robin  # noqa: E402
from mavferry.planners.extract import extract_route  # noqa: E402

SHORT = {"episodes": 12, "learning_starts": 400, "device": "cpu"}


@pytest.fixture(scope="module")
def trained(network1):
    return train(DQNConfig(**SHORT, seed=0), network1)


@pytest.mark.slow
def test_trained_dqn_visits_every_node(trained, network1):
    ex = trained.extraction
    assert ex.settled, ex.rollout
    assert set(ex.route.nodes) == set(network1.ids)
    # the seed's DQN (IV-C) flew one action forever; this one also beats round robin
    assert ex.ad_s < analytic_ad(network1, round_robin(network1))
    visited = set(ex.rollout[len(ex.rollout) // 2 :])
    assert visited == set(range(network1.n))


@pytest.mark.slow
def test_same_seed_same_route(trained, network1):
    again = train(DQNConfig(**SHORT, seed=0), network1)
    assert again.route == trained.route
    assert again.curve.returns == trained.curve.returns


@pytest.mark.slow
def test_save_load_round_trip(trained, network1, tmp_path):
    path = trained.agent.save(tmp_path)
    assert path.name == "dqn.pt"
    state = torch.load(path, weights_only=True)
    assert isinstance(state, dict) and all(torch.is_tensor(v) for v in state.values())
    agent = load_agent(tmp_path, network1)
    assert isinstance(agent, DQNAgent)
    assert extract_route(network1, agent.model, agent.policy).route == trained.route


def test_masked_action_never_chosen(trained, network1):
    import numpy as np

    n = network1.n
    for pos in range(n):
        q = trained.agent.q_values(np.zeros((n, n)), np.zeros(n), pos)
        assert q[pos] == -np.inf
        assert trained.agent.policy(np.zeros((n, n)), np.zeros(n), pos) != pos


def test_config_validation():
    with pytest.raises(ValueError):
        DQNConfig(episodes=0)
    with pytest.raises(ValueError):
        DQNConfig(epsilon_start=0.1, epsilon_end=0.5)


def test_dueling_head_round_trip(network1, tmp_path):
    res = train(DQNConfig(episodes=1, learning_starts=100, dueling=True, device="cpu"), network1)
    res.agent.save(tmp_path)
    agent = DQNAgent.load(tmp_path / "dqn.pt", network1)
    assert agent.dueling
    n = network1.n
    import numpy as np

    w, a = np.zeros((n, n)), np.zeros(n)
    assert np.allclose(agent.q_values(w, a, 0)[1:], res.agent.q_values(w, a, 0)[1:])


def test_n_step_returns_train_and_are_deterministic(network1):
    cfg = DQNConfig(episodes=3, learning_starts=200, n_step=4, device="cpu", seed=2)
    a, b = train(cfg, network1), train(cfg, network1)
    assert a.route == b.route
    assert a.steps == 3 * cfg.max_steps


def test_load_rejects_other_scenario_of_same_size(network1, tmp_path):
    from mavferry.core.io import bundled_scenario
    from mavferry.core.scenario import load_scenario

    res = train(DQNConfig(episodes=1, learning_starts=100, device="cpu"), network1)
    path = res.agent.save(tmp_path)
    network2 = load_scenario(bundled_scenario("network2"))
    assert network2.n == network1.n
    with pytest.raises(ValueError, match="trained on scenario 'network1'"):
        DQNAgent.load(path, network2)


def test_curve_records_the_loss(network1):
    """td_step's loss reaches the learning curve (and metrics.json) instead of being dropped."""
    import math

    res = train(DQNConfig(episodes=2, learning_starts=100, device="cpu"), network1)
    assert len(res.curve.loss) == 2 and all(math.isfinite(x) and x >= 0 for x in res.curve.loss)
    assert res.curve.as_dict()["loss"] == res.curve.loss


def test_n_step_returns_are_the_discounted_sums_bootstrapped_with_the_product():
    import numpy as np

    from mavferry.learners.dqn import NStepReturns

    ns = NStepReturns(3)
    x = [np.full(2, float(i)) for i in range(4)]
    rewards, discs = [1.0, 2.0, 4.0, 8.0], [0.5, 0.25, 0.5, 0.75]
    out = []
    for i in range(4):
        ns.push(x[i], i, rewards[i], discs[i])
        out += list(ns.ready(flush=i == 3))
    assert [a for _, a, _, _ in out] == [0, 1, 2, 3]
    # G = r0 + g0 r1 + g0 g1 r2, Γ = g0 g1 g2 (n = 3); at the end of the episode the
    # pending actions are flushed with shorter sums
    assert out[0][2:] == (1.0 + 0.5 * 2.0 + 0.5 * 0.25 * 4.0, 0.5 * 0.25 * 0.5)
    assert out[1][2:] == (2.0 + 0.25 * 4.0 + 0.25 * 0.5 * 8.0, 0.25 * 0.5 * 0.75)
    assert out[2][2:] == (4.0 + 0.5 * 8.0, 0.5 * 0.75)
    assert out[3][2:] == (8.0, 0.75)
    assert np.array_equal(out[2][0], x[2])


def test_replay_buffer_overwrites_the_oldest_and_pads_the_next_inputs():
    import numpy as np

    from mavferry.learners.dqn import ReplayBuffer

    buf = ReplayBuffer(3, (2,), (4, 2), 4)
    for i in range(5):  # 5 into 3 slots: 3 and 4 overwrite 0 and 1
        k = 1 + i % 4
        buf.add(np.full(2, i), i, float(i), 0.5, np.ones((k, 2)), np.ones(k, bool))
    assert buf.size == 3 and buf.ptr == 2
    assert buf.act.tolist() == [3, 4, 2]
    assert buf.mask[0].tolist() == [True, True, True, True] and buf.mask[1].tolist() == [
        True,
        False,
        False,
        False,
    ]
    assert buf.nxt[1, 1:].sum() == 0.0  # the padding of a shorter next input is zero
    b = buf.sample(np.random.default_rng(0), 64, torch.device("cpu"))
    assert (
        set(b.act.tolist()) <= {2, 3, 4}
        and b.nxt.shape == (64, 4, 2)
        and b.mask.dtype == torch.bool
    )
