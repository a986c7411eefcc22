"""FerryEnv: Gymnasium compliance, determinism, the reward, and agreement with the referee."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mavferry  # noqa: F401  (registers mavferry/Ferry-v0)
from mavferry.core.route import Route
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.metrics import analytic_ad, t975
from mavferry.dtn.model import FerryModel, reward_integral


def test_check_env(network1):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "Box high is infinity": counts are unbounded
        check_env(FerryEnv(network1, render_mode="ansi"), skip_render_check=False)


def test_make_by_id(missions_dir, network1):
    env = gymnasium.make("mavferry/Ferry-v0", scenario=str(missions_dir / "network1.toml"))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4 * 4 + 2 * 4,) and obs.dtype == np.float32
    assert env.unwrapped.scenario == network1
    env2 = gymnasium.make("mavferry/Ferry-v0", scenario=network1, max_steps=3)
    env2.reset(seed=0, options={"start": "C"})
    assert env2.unwrapped.pos == 2
    for k in range(3):
        _, _, term, trunc, _ = env2.step(k)
    assert trunc and not term


def rollout(env: FerryEnv, seed: int, actions: list[int]):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, _, _, info = env.step(a)
        out.extend([obs, np.array([r, info["delivered"], info["delay_sum_s"]])])
    return out


def test_same_seed_same_rollout(network1):
    actions = [1, 2, 3, 2, 1, 0] * 20
    a = rollout(FerryEnv(network1, max_steps=500), 7, actions)
    b = rollout(FerryEnv(network1, max_steps=500), 7, actions)
    c = rollout(FerryEnv(network1, max_steps=500), 8, actions)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_masked_action_waits(network1):
    env = FerryEnv(network1, wait_s=7.5)
    _, info = env.reset(seed=0, options={"start": 0})
    assert info["action_mask"].tolist() == [False, True, True, True]
    assert env.action_masks().tolist() == [False, True, True, True]
    _, r, _, _, info = env.step(0)
    assert info["waited"] and info["t_a"] == 7.5 and env.pos == 0 and env.time_s == 7.5
    assert r == pytest.approx(-reward_integral(0, network1.total_rate, 7.5, 0.01))
    default = FerryEnv(network1).model.wait_s
    legs = network1.leg_time_s[~np.eye(4, dtype=bool)]
    assert default == pytest.approx(legs.min()) and default > 0
    with pytest.raises(ValueError):
        env.step(4)


def test_reward_closed_form_matches_quadrature():
    for n0, f, t, beta in [(10, 1.2, 25.0, 0.01), (0, 3.0, 300.0, 0.05), (5, 0.5, 40.0, 1e-7)]:
        grid = np.linspace(0, t, 200_001)
        y = (f * grid + n0) * np.exp(-beta * grid)
        quad = float(np.sum((y[1:] + y[:-1]) / 2 * np.diff(grid)))
        assert reward_integral(n0, f, t, beta) == pytest.approx(quad, rel=1e-8)
    assert reward_integral(4, 2.0, 10.0, 0.0) == pytest.approx(4 * 10 + 2.0 * 100 / 2)


def test_step_info_and_conservation(network1):
    env = FerryEnv(network1, max_steps=10_000)
    env.reset(seed=3, options={"start": "A"})
    delivered = 0
    for k in range(300):
        _, r, _, _, info = env.step([1, 2, 3, 0][k % 4])
        assert info["discount"] == pytest.approx(math.exp(-0.01 * info["t_a"]))
        assert (info["delay_sum_s"] > 0) == (info["delivered"] > 0) and r < 0
        delivered += info["delivered"]
    held = int(env.waiting.sum() + env.aboard.sum())
    # the mean generation time of what is held lies in (0, now]
    gen = float(env.waiting_gen_s.sum() + env.aboard_gen_s.sum())
    assert 0 < gen / held <= env.time_s
    total = delivered + held
    expect = network1.total_rate * env.time_s
    assert abs(total - expect) < 5 * math.sqrt(expect)


class PerMessageEnv(FerryEnv):
    """The env as it was before issue 28: every message's generation time stored (a
    reference for the aggregated bookkeeping; same draws from the same generator)."""

    def _reset_state(self, start):
        super()._reset_state(start)
        n = self.scenario.n
        self.msgs = {(i, j): [] for i in range(n) for j in range(n)}
        self.ride = {j: [] for j in range(n)}

    def _generate(self, duration_s):
        state = self.np_random.bit_generator.state
        super()._generate(duration_s)
        after = self.np_random.bit_generator.state
        self.np_random.bit_generator.state = state
        rng, n = self.np_random, self.scenario.n
        counts = rng.poisson(self._rates_flat * duration_s)
        if counts.sum():
            times = self.time_s + rng.uniform(0.0, duration_s, size=int(counts.sum()))
            for p, t in zip(np.repeat(np.arange(n * n), counts), times, strict=True):
                self.msgs[divmod(int(p), n)].append(t)
        assert self.np_random.bit_generator.state == after  # the same draws

    def _exchange(self, k):
        out = super()._exchange(k)
        delays = [self.time_s - t for t in self.ride[k]]
        self.ride[k] = []
        for j in range(self.scenario.n):
            self.ride[j].extend(self.msgs[(k, j)])
            self.msgs[(k, j)] = []
        self.per_message = delays
        return out


def test_aggregated_delays_equal_per_message(network1):
    """Σ delays from the per-pair sums equals the per-message bookkeeping's; nothing held
    grows with the backlog (a route that skips D lets it grow for 400 steps)."""
    env = PerMessageEnv(network1, max_steps=10_000)
    env.reset(seed=5, options={"start": "A"})
    for k in range(400):
        _, _, _, _, info = env.step([1, 2, 1, 0][k % 4] if k < 300 else [1, 2, 3, 0][k % 4])
        assert info["delivered"] == len(env.per_message)
        assert info["delay_sum_s"] == pytest.approx(sum(env.per_message), rel=1e-9, abs=1e-6)
    assert env.waiting_gen_s.shape == (4, 4) and env.aboard_gen_s.shape == (4,)
    assert int(env.waiting.sum()) == sum(len(v) for v in env.msgs.values())


def test_expected_next_matches_simulated_mean(network1):
    """The model is affine in the state, so two expected steps give the mean of two real ones."""
    env = FerryEnv(network1)
    n = network1.n
    sums_w = np.zeros((n, n))
    sums_a = np.zeros(n)
    trials = 3000
    for seed in range(trials):
        env.reset(seed=seed, options={"start": 0})
        env.step(1)  # A → B, then B → C
        env.step(2)
        sums_w += env.waiting
        sums_a += env.aboard
    w_next, a_next, _, _ = env.model.expected_next(np.zeros((n, n)), np.zeros(n), 0)
    w2, a2, _, dur = env.model.expected_next(w_next[1], a_next[1], 1)
    assert np.allclose(sums_w / trials, w2[2], atol=0.15)
    assert np.allclose(sums_a / trials, a2[2], atol=0.15)
    assert dur[2] == pytest.approx(network1.leg_time_s[1, 2])


def test_fixed_route_delay_agrees_with_analytic(network1):
    route = Route.parse("A,B,C,D,C,B")
    idx = route.validate(network1)
    env = FerryEnv(network1, max_steps=10**9)
    env.reset(seed=11, options={"start": idx[0]})
    batch_means = []
    k = 1
    for _ in range(30):
        delays = []
        for _ in range(len(idx) * 40):
            _, _, _, _, info = env.step(idx[k % len(idx)])
            k += 1
            if env.time_s > 1000:
                delays.append((info["delivered"], info["delay_sum_s"]))
        batch_means.append(sum(s for _, s in delays) / sum(c for c, _ in delays))
    m = np.array(batch_means)
    ci = t975(len(m) - 1) * m.std(ddof=1) / math.sqrt(len(m))
    ad = analytic_ad(network1, route)
    assert abs(m.mean() - ad) < max(2 * ci, 0.01 * ad), (m.mean(), ci, ad)


def test_observation_is_scaled(network1):
    env = FerryEnv(network1, max_steps=10**9)
    obs, _ = env.reset(seed=0, options={"start": 0})
    peak = 0.0
    for k in range(400):
        obs, *_ = env.step([1, 2, 3, 0][k % 4])
        peak = max(peak, float(obs[:-4].max()))
    assert 0.3 < peak < 10.0
    assert obs[-4:].tolist() == [1.0, 0.0, 0.0, 0.0]
    assert FerryModel.of(network1).obs_size == obs.size


def test_render_ansi(network1):
    env = FerryEnv(network1, render_mode="ansi")
    env.reset(seed=0, options={"start": "B"})
    env.step(0)
    text = env.render()
    assert text is not None and "at A" in text and "aboard" in text
