"""Ferry-v0's spaces relative to a reference cycle (issue 28): N-independent, Gymnasium-valid,
action 0 flies the reference, and the value behind the features is exact."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mavferry  # noqa: F401  (registers mavferry/Ferry-v0)
from mavferry.core.route import Route
from mavferry.core.wind import Wind
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.metrics import analytic_ad
from mavferry.dtn.reference import ReferenceFrame
from mavferry.learners.benchrun import scenario_of
from mavferry.timing.flight import ConstantFlight, scenario_flight

BEST1 = "A,B,C,D,C,B"  # network1's best cycle (docs/learners.md)


def _check(env: FerryEnv) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the Box is unbounded: check_env warns, not fails
        check_env(env)


@pytest.mark.parametrize("reference", ["search", "tour", BEST1.split(",")])
def test_check_env_relative_to_a_reference(network1, reference):
    env = FerryEnv(network1, reference=reference, reward_scale="auto", reward_rate=True)
    _check(env)
    made = gymnasium.make("mavferry/Ferry-v0", scenario=network1, reference=reference)
    _check(made.unwrapped)
    assert env.action_space.n == 8 and env.observation_space.shape == (33,)


def test_spaces_do_not_grow_with_n():
    sizes = set()
    for spec in ("random:6:0", "hot:12:1", "hot:30:0"):
        env = FerryEnv(scenario_of(spec), reference="tour", slots=5)
        obs, info = env.reset(seed=0)
        sizes.add((env.action_space.n, obs.shape))
        nodes = env.slot_nodes()
        assert info["action_mask"].tolist() == (nodes >= 0).tolist()
        assert len(set(nodes[nodes >= 0].tolist())) == int((nodes >= 0).sum())  # distinct
        assert env.pos not in nodes.tolist()
    assert sizes == {(5, (21,))}


def test_action_zero_flies_the_reference(network1):
    """Always action 0 from ρ's first node visits ρ in order (the phase read off noisy
    counts: B and C are visited twice in ρ), and masked slots (4 nodes, 8 slots) fly ρ too."""
    ref = Route.parse(BEST1).validate(network1)
    env = FerryEnv(network1, reference=ref, max_steps=10_000)
    env.reset(seed=2, options={"start": ref[0]})
    seen = [env.pos]
    for k in range(6 * 30):
        _, _, _, _, info = env.step(0 if k % 2 else 7)  # slot 7 is masked here
        seen.append(env.pos)
    assert seen == [ref[i % len(ref)] for i in range(len(seen))]
    assert info["action_mask"].tolist() == [True] * 3 + [False] * 5


def test_value_behind_the_features_is_exact(network1):
    """V^ρ(s, q) (Φ in closed form) = the discounted sum of eq. 6 rewards of flying ρ for ever
    from s on the expected-count model, at the features' β, scaled."""
    env = FerryEnv(network1, reference=BEST1.split(","), reference_beta=0.002)
    fr = env.frame
    assert isinstance(fr, ReferenceFrame)
    model = env.model
    rng = np.random.default_rng(0)
    n = network1.n
    for q in (0, 2, 5):
        w = rng.uniform(0, 30, (n, n)) * (1 - np.eye(n))
        pos = int(fr.ref[q])
        w[pos] = 0.0
        a = rng.uniform(0, 30, n)
        a[pos] = 0.0
        total, disc, p, ww, aa = 0.0, 1.0, q, w.copy(), a.copy()
        while disc > 1e-12:
            u = int(fr.ref[(p + 1) % fr.m])
            t = float(network1.leg_time_s[int(fr.ref[p]), u])
            n0 = float(ww.sum() + aa.sum())
            f = network1.total_rate
            x = fr.beta * t
            total -= disc * (
                n0 * -math.expm1(-x) / fr.beta + f * (1 - math.exp(-x) * (1 + x)) / fr.beta**2
            )
            disc *= math.exp(-x)
            ww = ww + t * network1.rate_matrix
            aa[u] = 0.0
            aa += ww[u]
            ww[u] = 0.0
            p = (p + 1) % fr.m
        assert fr.value(w, a, q) == pytest.approx(total * fr.c, rel=1e-9)
    assert fr.ad_s == pytest.approx(analytic_ad(network1, Route.parse(BEST1)))
    assert model.multicopter is False


def test_reference_and_flight_arguments_are_checked(network1):
    with pytest.raises(ValueError, match="every node"):
        FerryEnv(network1, reference=["A", "B", "C"])
    with pytest.raises(ValueError, match="reference"):
        FerryEnv(network1, reference="best")
    with pytest.raises(ValueError, match="node-indexed"):
        FerryEnv(network1, reference="tour", wait_action=False)
    with pytest.raises(ValueError, match="constant-velocity"):
        FerryEnv(network1, reference="tour", flight=scenario_flight(network1, "multicopter"))
    with pytest.raises(ValueError, match="wind"):
        FerryEnv(network1, flight=ConstantFlight(network1.vehicle, Wind(5.0, 90.0)))
    same = FerryEnv(network1, flight=scenario_flight(network1, "constant"))
    assert same.model == FerryEnv(network1).model


class _AlwaysSlot:
    """A stand-in for a trained SB3 model: ``predict`` always returns one action."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(self, obs, deterministic=True, action_masks=None):
        assert obs.shape == (33,) and (action_masks is None or action_masks[self.action])
        return np.int64(self.action), None


def test_extraction_keeps_the_phase_so_slot_zero_is_the_reference(network1):
    """sb3bench's extractor tracks ρ's phase along each rollout: a policy that always takes
    action 0 extracts ρ itself (B and C are visited twice in ρ), from every start."""
    from mavferry.learners import sb3bench

    env = FerryEnv(network1, reference=BEST1.split(","))
    ex = sb3bench.extract(_AlwaysSlot(0), env, "maskable-ppo")
    assert ex.covers and ex.how == "cycle"
    assert ex.ad_s == pytest.approx(env.frame.ad_s)
    near = sb3bench.extract(_AlwaysSlot(1), env, "maskable-ppo")  # always the nearest node
    assert near.ad_s > ex.ad_s


def test_shaping_is_potential_based(network1):
    """With ``shaping_gamma`` the discounted sum of shaped rewards is the unshaped one plus
    γ^T Ψ(s_T) − Ψ(s_0) (telescoping), whatever the actions: the optimal policies of the
    γ-discounted problem are unchanged."""
    g = 0.97
    env = FerryEnv(
        network1, reference="search", reward_scale="auto", reward_rate=True, shaping_gamma=g
    )
    _check(env)
    env.reset(seed=4)
    psi0 = env.potential()
    shaped = unshaped = 0.0
    rng = np.random.default_rng(1)
    for k in range(60):
        _, r, _, _, info = env.step(int(rng.integers(3)))
        shaped += g**k * r
        unshaped += g**k * info["unshaped_reward"]
    assert psi0 < 0 and shaped == pytest.approx(unshaped + g**60 * env.potential() - psi0)
    with pytest.raises(ValueError, match="reference"):
        FerryEnv(network1, shaping_gamma=0.99)
    with pytest.raises(ValueError, match="shaping_gamma"):
        FerryEnv(network1, reference="tour", shaping_gamma=1.0)
