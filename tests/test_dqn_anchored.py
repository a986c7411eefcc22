"""dqn with anchored candidate features (issue 12): trains, covers, saves and loads."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mavferry.dtn.model import FerryModel  # noqa: E402
from mavferry.learners import dqn  # noqa: E402
from mavferry.learners.anchored import AnchoredAgent  # noqa: E402
from mavferry.learners.benchrun import issue_scenario  # noqa: E402
from mavferry.learners.registry import load_agent  # noqa: E402
from mavferry.planners.baselines import tsp  # noqa: E402


def test_anchored_dqn_trains_covers_and_round_trips(tmp_path) -> None:
    sc = issue_scenario(13, seed=1, kind="hot")
    cfg = dqn.DQNConfig(
        episodes=2, max_steps=40, anchor="tsp", learning_starts=20, batch_size=16, seed=2
    )
    res = dqn.train(cfg, sc)
    assert res.config["features"] == "anchored" and res.steps == 80
    assert res.extraction.covers and math.isfinite(res.extraction.ad_s)
    assert all(math.isfinite(x) and x >= 0 for x in res.curve.loss)  # the one loop's loss
    res.agent.save(tmp_path)
    back = load_agent(tmp_path, sc)
    assert isinstance(back, dqn.AnchoredDQNAgent)
    rng = np.random.default_rng(0)
    waiting, aboard = rng.uniform(0, 2, (13, 13)), rng.uniform(0, 2, 13)
    np.fill_diagonal(waiting, 0.0)
    np.testing.assert_allclose(
        back.q_values(waiting, aboard, 4), res.agent.q_values(waiting, aboard, 4), rtol=1e-6
    )


def test_warm_candidate_network_starts_at_the_anchored_td0_values() -> None:
    sc = issue_scenario(14, seed=0, kind="uniform")
    helper = AnchoredAgent(FerryModel.of(sc, beta=0.001), tsp(sc).indices(sc))
    agent = dqn.AnchoredDQNAgent(
        helper, dqn.CandidateQ(16, helper.w), hidden=16, device=torch.device("cpu")
    )
    waiting, aboard = np.full((14, 14), 0.5), np.full(14, 0.3)
    np.fill_diagonal(waiting, 0.0)
    np.testing.assert_allclose(
        agent.q_values(waiting, aboard, 3), helper.q_values(waiting, aboard, 3), rtol=1e-5
    )
