"""The decentralised td0 for K ferries (mavferry.learners.fleet_td0) and train --uavs K."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mavferry.cli import main
from mavferry.core.io import bundled_scenario
from mavferry.core.route import Route
from mavferry.core.scenario import load_scenario
from mavferry.dtn.fleet import fleet_ad
from mavferry.dtn.fleetsim import FleetSim, warm_up
from mavferry.dtn.model import reward_integral
from mavferry.learners.fleet_td0 import (
    FleetTD0Agent,
    FleetTD0Config,
    extract_fleet,
    plan_from_rollout,
    train,
)
from mavferry.planners.baselines import best_cycle
from mavferry.planners.fleet import FLEET_STRATEGIES, shared_route

#: The learned plan's fleet AD may be at most this factor above the best planner strategy.
WITHIN_BEST_PLANNER = 1.02


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    code = exc.value.code
    return (0 if code is None else int(code)), out.out, out.err


@pytest.fixture(scope="module")
def net1():
    return load_scenario(bundled_scenario("network1"))


def best_planner_ad(sc, k):
    best = best_cycle(sc)
    return min(fleet_ad(sc, f(sc, k, best=best)).ad_s for f in FLEET_STRATEGIES.values())


def test_two_ferries_learn_a_covering_plan_near_the_best_planner(net1):
    res = train(FleetTD0Config(episodes=5, seed=0), net1, uavs=2)
    ex = res.extraction
    assert ex.how == "cycles" and all(ex.settled) and not ex.missing
    assert {v for r in res.plan.routes for v in r.nodes} == set(net1.ids)
    assert res.plan.k == 2 and res.plan.strategy.startswith("td0 (learned, ")
    assert math.isfinite(res.ad_s)
    assert res.ad_s == pytest.approx(fleet_ad(net1, res.plan).ad_s)  # the referee's figure
    assert res.ad_s <= WITHIN_BEST_PLANNER * best_planner_ad(net1, 2)
    assert res.warning() is None and res.train_s > 0


def test_same_seed_same_plan(net1):
    ref = shared_route(net1, 2, best_cycle(net1))
    a, b = (
        train(FleetTD0Config(episodes=3, seed=4), net1, uavs=2, reference=ref) for _ in range(2)
    )
    assert a.weights == b.weights and a.plan == b.plan
    c = train(FleetTD0Config(episodes=3, seed=5), net1, uavs=2, reference=ref)
    assert c.weights != a.weights  # the seed drives the traffic and the exploration


@pytest.mark.parametrize(("handover", "rel"), [(False, 5e-3), (True, 2e-2)])
def test_warm_weights_are_the_reference_plans_value(net1, handover, rel):
    """w = (−1, −1, 1, 0) on ψ is the discounted eq. 6 cost of the fleet flying its reference
    from the state, on the expected-count environment: exact up to the 1e-3 horizon when a
    message rides the ferry that picked it up; with hand-overs ψ counts one hand-over per
    message where the environment may make more, so only close."""
    plan = shared_route(net1, 3, best_cycle(net1))
    agent = FleetTD0Agent(net1, plan, beta=0.002, handover=handover)
    sim = FleetSim(net1, agent.refs, None, handover=handover)
    s = sim.reset(plan.offsets_s, 17.0)
    warm_up(sim, s, agent.reference_policy, 300.0, agent.route)
    f, _, _ = sim.advance(s)
    k = agent.reference_policy(s, f)
    value = float(agent.w @ agent.features(s, f, k))
    sim.commit(s, f, k, agent.route(s, f, k))
    total, disc, beta = 0.0, 1.0, agent.beta
    while disc > 1e-7:
        g, dt, n0 = sim.advance(s)
        total -= disc * reward_integral(n0, net1.total_rate, dt, beta) * agent.reward_scale
        disc *= math.exp(-beta * dt)
        k = agent.reference_policy(s, g)
        sim.commit(s, g, k, agent.route(s, g, k))
    assert value == pytest.approx(total, rel=rel)


def visits_of(seq, leg=10.0):
    return [(v, leg * (t + 1)) for t, v in enumerate(seq)]


def test_routes_that_miss_a_node_are_labelled(net1):
    # both ferries shuttle A-B: C and D are never visited
    visits = [visits_of([0, 1] * 30), visits_of([1, 0] * 30)]
    ex = plan_from_rollout(net1, visits)
    assert ex.how == "misses-nodes" and ex.missing == ("C", "D") and math.isinf(ex.ad_s)
    assert ex.shared  # both fly A,B


def test_a_ferry_that_never_settles_is_labelled(net1):
    rng = np.random.default_rng(0)
    seq = [0]
    for _ in range(80):  # a random walk: no period repeats three times at its end
        seq.append(int(rng.choice([u for u in range(4) if u != seq[-1]])))
    visits = [visits_of([0, 1, 2, 3] * 20), visits_of(seq)]
    ex = plan_from_rollout(net1, visits)
    assert ex.settled == (True, False) and ex.how == "unsettled"
    assert ex.plan.routes[0] == Route(("A", "B", "C", "D"))
    assert not ex.shared and ex.plan.strategy == "td0 (learned, routes)"


def test_extraction_of_a_policy_that_misses_nodes(net1):
    plan = shared_route(net1, 2, best_cycle(net1))
    agent = FleetTD0Agent(net1, plan)

    def shuttle(s, f):  # every ferry shuttles between A and B
        return 1 if int(s.target[f]) == 0 else 0

    ex = extract_fleet(net1, agent, starts=2, policy=shuttle)
    assert ex.how == "misses-nodes" and math.isinf(ex.ad_s)


def test_train_uavs_json(missions_dir, capsys):
    net = str(missions_dir / "network1.toml")
    argv = ["train", net, "--uavs", "2", "--episodes", "2", "--sim-laps", "20", "--json"]
    code, out, _ = run(argv, capsys)
    assert code == 0
    doc = json.loads(out)
    for key in ("strategy", "routes", "offsets_s", "ad_s", "lower_bound_s", "vs_lower_bound",
                "vs_best_planner", "train_s", "extraction", "reference_ad_s", "plans"):  # fmt: skip
        assert key in doc
    assert doc["uavs"] == 2 and len(doc["routes"]) == 2 and len(doc["offsets_s"]) == 2
    assert doc["strategy"].startswith("td0 (learned")
    assert doc["plans"][0]["strategy"] == doc["strategy"]
    assert {p["strategy"] for p in doc["plans"][1:]} >= {"shared", "shared-K", "shared-tsp"}
    best = min(p["ad_s"] for p in doc["plans"][1:])
    assert doc["vs_best_planner"] == pytest.approx(doc["ad_s"] / best)
    assert doc["ad_s"] >= doc["lower_bound_s"]


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--uavs", "0"], "at least 1 ferry"),
        (["--uavs", "5"], "more ferries than the 4 nodes"),
        (["--uavs", "2", "--algo", "dqn"], "only --algo td0"),
        (["--uavs", "2", "--polish"], "--polish"),
        (["--uavs", "2", "--kinematics", "multicopter"], "constant model only"),
    ],
)
def test_train_uavs_bad_input(missions_dir, capsys, extra, needle):
    code, _, err = run(["train", str(missions_dir / "network1.toml"), *extra], capsys)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_bench_fleet_has_the_learner_row(capsys):
    argv = ["bench", "fleet", "network3", "--fleet-sizes", "2", "--sim-laps", "10"]
    code, out, _ = run([*argv, "--json"], capsys)
    assert code == 0
    rows = json.loads(out)["results"]
    (learned,) = [r for r in rows if r["strategy"].startswith("td0 (learned")]
    planners = [r for r in rows if "extraction" not in r and r["strategy"] != "(all)"]
    assert learned["extraction"] == "cycles" and learned["train_s"] > 0
    best = min(r["ad_s"] for r in planners)
    assert learned["vs_best_planner"] == pytest.approx(learned["ad_s"] / best)
    code, out, _ = run(argv, capsys)
    assert code == 0 and "td0 (learned" in out and "AD/best_K" in out


def test_train_uavs_1_is_todays_train(missions_dir, capsys):
    argv = ["train", str(missions_dir / "network1.toml"), "--episodes", "2", "--sim-laps", "20"]
    docs = []
    for extra in ([], ["--uavs", "1"]):
        code, out, _ = run([*argv, *extra, "--json"], capsys)
        assert code == 0
        doc = json.loads(out)
        docs.append({k: v for k, v in doc.items() if k not in ("train_s", "peak_rss_mb")})
    assert docs[0] == docs[1] and "route" in docs[0] and "plans" not in docs[0]


def test_train_uavs_table(missions_dir, capsys):
    argv = ["train", str(missions_dir / "network1.toml"), "--uavs", "2", "--episodes", "1"]
    code, out, _ = run([*argv, "--sim-laps", "10"], capsys)
    assert code == 0
    assert "td0 (learned, " in out and "AD/best planner" in out and "partition" in out
    assert "learned plan: cycles; warm start shared" in out
