"""Off-the-shelf RL on mavferry/Ferry-v0 (issue 12, item 4): the env options SB3 needs, and
MaskablePPO / DQN at default hyperparameters learning a route that visits every node."""

from __future__ import annotations

import importlib.util
import json
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mavferry  # noqa: F401  (registers mavferry/Ferry-v0)
from mavferry.cli import main
from mavferry.core.errors import MavferryError
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.wrappers import NoWait, ScaledReward
from mavferry.learners import sb3bench
from mavferry.learners.benchrun import scenario_of


def test_reward_scale_auto_is_eq6_times_the_learners_scale(network1):
    raw, scaled = FerryEnv(network1), FerryEnv(network1, reward_scale="auto")
    c = 1.0 / (network1.total_rate * raw.model.mean_leg_s**2)
    assert scaled.reward_scale == pytest.approx(c) and raw.reward_scale == 1.0
    assert ScaledReward(FerryEnv(network1)).scale == pytest.approx(c)
    raw.reset(seed=4)
    scaled.reset(seed=4)
    rewards = []
    for a in (1, 2, 3, 0, 2, 1, 0, 3) * 10:
        _, r, _, _, info_r = raw.step(a)
        _, s, _, _, info_s = scaled.step(a)
        assert info_r["raw_reward"] == r == info_s["raw_reward"]  # same seed, same messages
        assert s == pytest.approx(r * c)
        rewards.append(s)
    # raw eq. 6 is thousands per step on network1; scaled it is O(1)
    assert min(rewards) > -20.0 and max(rewards) < 0.0 and min(rewards) < -0.5
    assert raw.reward_scale * 1.0 == 1.0
    with pytest.raises(ValueError, match="reward_scale"):
        FerryEnv(network1, reward_scale=0.0)
    with pytest.raises(ValueError, match="reward_scale"):
        FerryEnv(network1, reward_scale="big")  # type: ignore[arg-type]


def _discounted_return(env: FerryEnv, seq: str, gamma: float = 0.99) -> float:
    """SB3's per-step discounted return of flying ``seq`` round and round for an episode."""
    sc = env.scenario
    env.reset(seed=0, options={"start": seq[0]})
    total, g = 0.0, 1.0
    for k in range(env.max_steps):
        _, r, _, _, _ = env.step(sc.index(seq[(k + 1) % len(seq)]))
        total += g * r
        g *= gamma
    return total


def test_reward_rate_is_the_scaled_reward_per_mean_leg(network1):
    env = FerryEnv(network1, reward_scale="auto", reward_rate=True)
    env.reset(seed=1)
    for a in (1, 2, 3, 0, 2, 1):
        _, r, _, _, info = env.step(a)
        assert r == pytest.approx(
            info["raw_reward"] * env.reward_scale * env.model.mean_leg_s / info["t_a"]
        )
    # network2's A-B leg is 9 s (mean 39 s): per step, the A,B loop's discounted return is
    # only 1.5 x the best cycle's on eq. 6, and > 4 x as a rate (a clearer signal for PPO)
    sc = scenario_of("network2")
    eq6 = [_discounted_return(FerryEnv(sc, reward_scale="auto"), s) for s in ("AB", "ABDCB")]
    rate = [
        _discounted_return(FerryEnv(sc, reward_scale="auto", reward_rate=True), s)
        for s in ("AB", "ABDCB")
    ]
    assert eq6[0] / eq6[1] < 2.0 and rate[0] / rate[1] > 4.0


def test_obs_clip_bounds_the_observation_inside_its_space(network1):
    def ping_pong(env: FerryEnv) -> list[np.ndarray]:
        env.reset(seed=0, options={"start": "A"})
        return [env.step(1 if env.pos == 0 else 0)[0] for _ in range(300)]  # C, D neglected

    free = ping_pong(FerryEnv(network1, max_steps=1000))
    assert max(float(o.max()) for o in free) > 10.0  # unbounded without the option
    env = FerryEnv(network1, max_steps=1000, obs_clip=5.0)
    assert env.observation_space.high.max() == 5.0
    clipped = ping_pong(env)
    assert all(env.observation_space.contains(o) for o in clipped)
    assert max(float(o.max()) for o in clipped) == 5.0
    with pytest.raises(ValueError, match="obs_clip"):
        FerryEnv(network1, obs_clip=-1.0)


def test_action_masks_mark_exactly_the_current_node(network1):
    env = FerryEnv(network1, reward_scale="auto")
    _, info = env.reset(seed=1)
    for a in (2, 0, 3, 1, 3, 0):
        mask = env.action_masks()
        assert (mask == info["action_mask"]).all()
        assert mask.sum() == network1.n - 1 and not mask[env.pos]
        _, _, _, _, info = env.step(a)
    # through gym.make's wrappers, where sb3-contrib looks for it
    made = gymnasium.make("mavferry/Ferry-v0", scenario=network1, reward_scale="auto")
    made.reset(seed=0)
    pos = made.unwrapped.pos  # type: ignore[attr-defined]
    assert not made.get_wrapper_attr("action_masks")()[pos]


def test_wait_action_false_never_waits_and_reaches_every_other_node(network1):
    env = FerryEnv(network1, wait_action=False)
    env.reset(seed=2)
    n = network1.n
    assert env.action_space.n == n - 1 and env.action_masks().shape == (n - 1,)
    assert env.action_masks().all()
    for k in range(30):
        pos = env.pos
        assert {env.node_of(a) for a in range(n - 1)} == set(range(n)) - {pos}
        _, _, _, _, info = env.step(k % (n - 1))
        assert not info["waited"] and env.pos != pos
    with pytest.raises(ValueError, match="outside"):
        env.step(n - 1)
    with pytest.raises(ValueError, match="wait_action=False"):
        NoWait(env)


@pytest.mark.parametrize(
    "opts",
    [
        {"reward_scale": "auto"},
        {"reward_scale": "auto", "wait_action": False},
        {"reward_scale": 0.01, "obs_clip": 8.0, "reward_rate": True},
    ],
)
def test_check_env_passes_with_the_options(network1, opts):
    check_env(FerryEnv(network1, **opts))
    check_env(gymnasium.make("mavferry/Ferry-v0", scenario=network1, **opts).unwrapped)


def test_the_default_env_is_unchanged_for_our_learners(network1):
    """td0 and dqn read eq. 6 raw from FerryEnv(...) and scale it themselves."""
    env = FerryEnv(network1)
    env.reset(seed=0)
    n0 = int(env.waiting.sum() + env.aboard.sum())
    pos = env.pos
    _, r, _, _, info = env.step((pos + 1) % network1.n)
    assert r == env.model.reward(n0, info["t_a"])
    assert env.action_space.n == network1.n and env.observation_space.high.max() == np.inf


def test_missing_sb3_names_the_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "sb3_contrib", None)
    with pytest.raises(MavferryError, match=r"pip install -e '\.\[rl\]'"):
        sb3bench.check_sb3("maskable-ppo")
    with pytest.raises(MavferryError, match=r"pip install -e '\.\[rl\]'"):
        sb3bench.require_sb3("maskable-ppo")
    with pytest.raises(SystemExit) as exc:
        main(["bench", "sb3", "--algos", "maskable-ppo", "--steps", "10"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install -e '.[rl]'" in err[0]


def test_bench_refuses_unknown_algos_and_networks(capsys):
    bad = (["--reference", "best"], ["--shaping-gamma", "0.99"])
    for argv in (["--algos", "ppo"], ["network9"], ["random:x:0"], *bad):
        with pytest.raises(SystemExit) as exc:
            main(["bench", "sb3", "--steps", "10", *argv])
        assert exc.value.code == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


needs_sb3 = pytest.mark.skipif(
    importlib.util.find_spec("sb3_contrib") is None, reason="pip install -e '.[rl]'"
)


@needs_sb3
@pytest.mark.slow
def test_dqn_learns_a_covering_route_on_network1(network1):
    """SB3's DQN at default hyperparameters on :data:`sb3bench.ENV_OPTIONS` (the wait removed,
    eq. 6 scaled, as a rate)."""
    res = sb3bench.run(network1, "dqn", steps=4096, seed=0)
    assert res.covers and res.how == "cycle", res
    assert res.ad_s < res.tsp_ad_s  # better than the TSP tour (network1's best is a revisit)


@needs_sb3
@pytest.mark.slow
@pytest.mark.timeout(900)  # measured: 215 s at load 8 on 2 cores, 7.5 s at load 1
def test_maskable_ppo_learns_a_covering_route_on_network1(network1):
    """sb3-contrib's MaskablePPO on :data:`sb3bench.ENV_OPTIONS` (eq. 6 scaled, as a rate), SB3's
    default hyperparameters but for n_steps = 512 (16 updates in the small budget instead of 4).
    Measured (docs/learners.md): seeds 0-3 all settle on a cycle visiting every node (0.79-1.02
    x TSP); on eq. 6 scaled but not a rate, seed 1 loops on B,C and the others end 1.14-1.32 x
    TSP; on the raw eq. 6, 20k default steps loop on B,C."""
    res = sb3bench.run(network1, "maskable-ppo", steps=8192, seed=0, hyperparams={"n_steps": 512})
    assert res.covers and res.how == "cycle", res
    assert np.isfinite(res.ad_s) and "reward_rate=True" in res.env_options


@needs_sb3
@pytest.mark.slow
def test_bench_sb3_json_row(capsys):
    """The CLI path: one fresh worker process, its row in the JSON (a tiny budget: the row is
    reported whatever the route, with covers saying whether it visits every node)."""
    with pytest.raises(SystemExit) as exc:
        main(["bench", "sb3", "--algos", "dqn", "--steps", "300", "network1",
              "--json"])  # fmt: skip
    assert exc.value.code in (0, None)
    doc = json.loads(capsys.readouterr().out)
    (row,) = doc["results"]
    assert row["scenario"] == "network1" and row["algo"] == "dqn" and row["steps"] == 300
    assert row["env_options"] == "reward_scale='auto', wait_action=False"
    assert row["best_ad_s"] == pytest.approx(96.203, abs=1e-3)
    assert row["covers"] == (row["ad_s"] is not None) and row["train_s"] > 0


@needs_sb3
@pytest.mark.slow
def test_maskable_ppo_runs_on_the_reference_spaces(network1):
    """The bench's path on ``reference="search"`` (issue 28) in a tiny budget: it trains,
    extracts (the phase of ρ kept) and records ρ; whether it learns is measured in
    docs/learners.md (``mavferry bench sb3 --reference search``), not here. Slow: 6 s at
    load 1, 20 s at load 8 (torch, the searches)."""
    res = sb3bench.run(
        network1, "maskable-ppo", steps=256, seed=0,
        hyperparams={"n_steps": 128, "batch_size": 64, "n_epochs": 1},
        env_options={"reference": "search"},
    )  # fmt: skip
    assert res.reference and res.reference_ad_s == pytest.approx(res.best_ad_s)
    assert "reference='search'" in res.env_options
    if res.covers:
        assert res.ad_s >= res.best_ad_s * (1 - 1e-9)


@needs_sb3
@pytest.mark.parametrize("algo", ["dqn", "maskable-ppo"])
def test_training_writes_nothing_to_the_temp_folder(network1, algo, tmp_path, monkeypatch):
    """SB3's default logger creates an empty ``tempdir/SB3-<date>`` folder on every ``learn``;
    ours has no outputs, so training leaves the temporary folder as it was."""
    import tempfile

    if algo == "maskable-ppo" and importlib.util.find_spec("sb3_contrib") is None:
        pytest.skip("sb3-contrib is not installed")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    hyper = None if algo == "dqn" else {"n_steps": 32}
    sb3bench.train(network1, algo, steps=64, seed=0, hyperparams=hyper)
    # (torch may keep its own compile cache there, torchinductor_<user>: not ours to move)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3-")] == []
