"""The learners on the multicopter step durations (issue 7, item 3): env, model, td0, CLI."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from mavferry.cli import main
from mavferry.core.route import Route
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.model import FerryModel, matched_beta
from mavferry.learners.td0 import TD0Agent, TD0Config, train
from mavferry.planners.extract import extract_route, rollout
from mavferry.timing.flight import MulticopterFlight, scenario_flight
from mavferry.timing.search import best_cycle_under


def corner_aware(times, prev: int | None, pos: int, nxt: int) -> float:
    """The step "at pos, came from prev, fly to nxt" written out from the leg tensors."""
    straight, head, tail = times.leg_tensors()
    if prev is None:
        return float(times.start_tensor()[pos, nxt] + straight[pos, nxt])
    return float(tail[prev, pos, nxt] + straight[pos, nxt] + head[prev, pos, nxt])


def test_step_t_a_is_the_corner_aware_duration(network1):
    env = FerryEnv(network1, flight=scenario_flight(network1, "multicopter"), max_steps=100)
    times = MulticopterFlight(network1.vehicle).cycles(network1)
    env.reset(seed=0, options={"start": 0})
    assert env.prev is None
    rng = np.random.default_rng(1)
    for _ in range(30):
        prev, pos = env.prev, env.pos
        a = (pos + int(rng.integers(1, network1.n))) % network1.n
        _, _, _, _, info = env.step(a)
        assert info["t_a"] == pytest.approx(corner_aware(times, prev, pos, a), rel=1e-12)
        assert env.prev == pos and env.pos == a
    # the first step starts from hover: S0 on top of d/v_eff, nothing for a corner
    straight, _, _ = times.leg_tensors()
    env.reset(seed=0, options={"start": "B"})
    _, _, _, _, info = env.step(2)
    p = network1.vehicle
    v = p.cruise_m_s(network1.uav.speed_m_s, float(network1.distance_m[1, 2]))
    assert info["t_a"] == pytest.approx(straight[1, 2] + p.start_s(v))


@pytest.mark.parametrize(
    ("name", "route"),
    [("network1", "A,B,C,D,C,B"), ("network1", "A,C,D,B"), ("network4", "A,F,E,D,F,B,C,B")],
)
def test_steps_over_a_cycle_sum_to_the_lap(missions_dir, name, route):
    from mavferry.core.scenario import load_scenario

    sc = load_scenario(missions_dir / f"{name}.toml")
    idx = Route.parse(route).validate(sc)
    times = MulticopterFlight(sc.vehicle).cycles(sc)
    env = FerryEnv(sc, flight=scenario_flight(sc, "multicopter"), max_steps=1000)
    env.reset(seed=0, options={"start": idx[0]})
    seq = idx[1:] + idx * 3
    t = [env.step(a)[4]["t_a"] for a in seq]
    m = len(idx)
    for lap in range(1, 3):  # every full lap after the first (start from hover) step
        assert sum(t[lap * m - 1 : (lap + 1) * m - 1]) == pytest.approx(times.lap_s(idx), rel=1e-12)


def test_steps_sum_to_the_lap_with_a_hover(network1):
    sc = dataclasses.replace(network1, uav=dataclasses.replace(network1.uav, hover_s=5.0))
    idx = Route.parse("A,B,C,D,C,B").validate(sc)
    model = FerryModel.of(sc, flight=scenario_flight(sc, "multicopter"))
    prev, pos, total = idx[-1], idx[0], 0.0
    for k in range(len(idx)):
        nxt = idx[(k + 1) % len(idx)]
        total += model.duration_s(pos, nxt, prev)
        prev, pos = pos, nxt
    assert total == pytest.approx(MulticopterFlight(sc.vehicle).cycles(sc).lap_s(idx), rel=1e-12)


def test_check_env_and_observation(network1):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "Box high is infinity"
        check_env(
            FerryEnv(network1, flight=scenario_flight(network1, "multicopter"), render_mode="ansi")
        )
    n = network1.n
    env = FerryEnv(network1, flight=scenario_flight(network1, "multicopter"))
    obs, _ = env.reset(seed=0, options={"start": 0})
    assert obs.shape == (n * n + 3 * n,) == env.observation_space.shape
    assert obs[-n:].sum() == 0  # no previous node after a reset
    obs, *_ = env.step(2)
    assert obs[n * n + n : n * n + 2 * n].tolist() == [0, 0, 1, 0]  # at C
    assert obs[-n:].tolist() == [1, 0, 0, 0]  # came from A
    obs, *_ = env.step(2)  # the masked action waits and keeps the previous node
    assert obs[-n:].tolist() == [1, 0, 0, 0]


def test_constant_is_unchanged(network1):
    const = FerryModel.of(network1)
    assert const == FerryModel.of(network1, flight=scenario_flight(network1, "constant"))
    assert const.obs_size == network1.n**2 + 2 * network1.n
    w, a = np.ones((4, 4)), np.ones(4)
    plain = const.expected_next(w, a, 1)
    with_prev = const.expected_next(w, a, 1, 0)  # prev is ignored under constant
    assert all(np.array_equal(x, y) for x, y in zip(plain, with_prev, strict=True))
    assert const.duration_s(1, 2, 0) == network1.leg_time_s[1, 2]
    assert np.array_equal(const.observe(w, a, 1, 3), const.observe(w, a, 1))
    with pytest.raises(ValueError, match="kinematics"):
        FerryEnv(network1, flight=scenario_flight(network1, "warp"))


def test_expected_next_takes_the_previous_node(network1):
    model = FerryModel.of(network1, flight=scenario_flight(network1, "multicopter"))
    times = MulticopterFlight(network1.vehicle).cycles(network1)
    w, a = np.zeros((4, 4)), np.zeros(4)
    _, _, _, dur = model.expected_next(w, a, 1, 0)
    for k in (0, 2, 3):
        assert dur[k] == pytest.approx(corner_aware(times, 0, 1, k))
    assert dur[1] == model.wait_s
    _, _, _, first = model.expected_next(w, a, 1)
    assert first[2] == pytest.approx(corner_aware(times, None, 1, 2))
    assert dur[0] > dur[2]  # B→A after A→B is a reversal, B→C goes on straight-ish


def test_rollout_passes_the_previous_node(network1):
    model = FerryModel.of(network1, flight=scenario_flight(network1, "multicopter"))
    seen: list[int | None] = []

    def policy(waiting, aboard, pos, prev):
        seen.append(prev)
        return (pos + 1) % 4

    assert rollout(model, policy, start=0, steps=5) == [0, 1, 2, 3, 0, 1]
    assert seen == [None, 0, 1, 2, 3]


@pytest.fixture(scope="module")
def mc_trained(network1):
    return train(
        TD0Config(episodes=10, seed=0),
        FerryEnv(network1, flight=scenario_flight(network1, "multicopter")),
    )


def test_td0_under_multicopter_near_best_cycle(mc_trained, network1):
    times = MulticopterFlight(network1.vehicle).cycles(network1)
    best = times.ad(
        best_cycle_under(network1, MulticopterFlight(network1.vehicle)).validate(network1)
    )
    ad = times.ad(mc_trained.route.validate(network1))
    assert mc_trained.extraction.ad_s == pytest.approx(ad)
    assert ad <= 1.02 * best
    assert mc_trained.agent.model.kinematics == "multicopter"
    assert mc_trained.agent.w_base.shape == (network1.n**2 + 3 * network1.n + 1,)


def test_td0_multicopter_same_seed_same_route_and_reload(mc_trained, network1, tmp_path):
    again = train(
        TD0Config(episodes=10, seed=0),
        FerryEnv(network1, flight=scenario_flight(network1, "multicopter")),
    )
    assert again.route == mc_trained.route
    assert np.array_equal(again.agent.w_base, mc_trained.agent.w_base)
    path = mc_trained.agent.save(tmp_path)
    agent = TD0Agent.load(path, network1)
    assert agent.model == mc_trained.agent.model
    ex = extract_route(network1, agent.model, agent.policy)
    assert ex.route == mc_trained.route and ex.ad_s == mc_trained.extraction.ad_s


@pytest.mark.slow
def test_train_cli_multicopter_and_load(missions_dir, network1, tmp_path, capsys):
    out_dir = tmp_path / "mc"
    argv = ["train", str(missions_dir / "network1.toml"), "--episodes", "5", "--sim-laps", "20"]
    argv += ["--kinematics", "multicopter", "--wpnav-radius-m", "5", "--json"]
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--out", str(out_dir)])
    assert exc.value.code in (0, None)
    doc = json.loads(capsys.readouterr().out)
    assert doc["kinematics"] == "multicopter"
    names = [r["name"] for r in doc["routes"]]
    assert names[0] == "td0" and "best-cycle-mc" in names
    profile = dataclasses.replace(network1.vehicle, radius_m=5.0)
    times = MulticopterFlight(profile).cycles(network1)
    assert doc["ad_s"] == pytest.approx(times.ad(Route(tuple(doc["route"])).validate(network1)))
    assert json.loads((out_dir / "route.json").read_text())["kinematics"] == "multicopter"
    beta = json.loads((out_dir / "metrics.json").read_text())["config"]["beta"]
    assert beta == pytest.approx(
        matched_beta(network1, 0.01, MulticopterFlight(profile, network1.wind))
    )
    # --from re-extracts under the recorded model (kinematics and profile)
    with pytest.raises(SystemExit):
        main(["train", "--from", str(out_dir), "--json", "--sim-laps", "20"])
    again = json.loads(capsys.readouterr().out)
    assert again["kinematics"] == "multicopter"
    assert again["route"] == doc["route"] and again["ad_s"] == pytest.approx(doc["ad_s"])


def test_matched_beta_keeps_the_discount_per_action(network1):
    assert matched_beta(network1, 0.01) == 0.01
    flight = scenario_flight(network1, "multicopter")
    beta = matched_beta(network1, 0.01, flight)
    const = FerryModel.of(network1)
    mc = FerryModel.of(network1, beta=beta, flight=flight)
    assert beta * mc.mean_leg_s == pytest.approx(0.01 * const.mean_leg_s)
    assert 0.004 < beta < 0.006  # the cap roughly doubles every step


def test_make_by_id_multicopter(network1):
    import gymnasium

    import mavferry  # noqa: F401  (registers mavferry/Ferry-v0)

    env = gymnasium.make(
        "mavferry/Ferry-v0", scenario=network1, flight=scenario_flight(network1, "multicopter")
    )
    obs, _ = env.reset(seed=0)
    assert obs.shape == (network1.n**2 + 3 * network1.n,)
    assert env.unwrapped.model.kinematics == "multicopter"
