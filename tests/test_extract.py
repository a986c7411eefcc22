"""Route extraction (Algorithm 4): repeating cycle, fallback, determinism."""

from __future__ import annotations

import numpy as np

from mavferry.core.route import Route
from mavferry.dtn.model import FerryModel
from mavferry.planners.extract import extract_route, rollout


def cyclic_policy(order: list[int]):
    def policy(waiting: np.ndarray, aboard: np.ndarray, pos: int) -> int:
        if pos not in order:
            return order[0]
        return order[(order.index(pos) + 1) % len(order)]

    return policy


def test_fixed_cycle_is_found_in_canonical_rotation(network1):
    model = FerryModel.of(network1)
    ex = extract_route(network1, model, cyclic_policy([2, 3, 0, 1]), start=3)
    assert ex.settled and ex.how == "cycle"
    assert ex.route == Route(("A", "B", "C", "D"))
    assert ex.rollout[0] == 3


def test_cycle_with_revisits(network1):
    model = FerryModel.of(network1)
    seq = [0, 1, 2, 3, 2, 1]

    state = {"k": 0}

    def policy(waiting, aboard, pos):
        state["k"] += 1
        return seq[state["k"] % len(seq)]

    ex = extract_route(network1, model, policy, start=0)
    assert ex.settled
    assert ex.route == Route(("A", "B", "C", "D", "C", "B"))
    assert abs(ex.ad_s - 96.2) < 0.05


def test_never_settles_falls_back_to_best_window(network1):
    model = FerryModel.of(network1)
    rng = np.random.default_rng(0)

    def policy(waiting, aboard, pos):
        return int((pos + rng.integers(1, 4)) % 4)

    ex = extract_route(network1, model, policy, steps=120)
    assert not ex.settled and ex.how == "best-window"
    assert set(ex.route.nodes) == {"A", "B", "C", "D"}
    assert np.isfinite(ex.ad_s)


def test_policy_that_misses_a_node_is_reported(network1):
    model = FerryModel.of(network1)
    ex = extract_route(network1, model, cyclic_policy([0, 1, 2]))
    assert not ex.settled
    assert ex.ad_s == float("inf")


def test_rollout_rejects_invalid_action(network1):
    import pytest

    model = FerryModel.of(network1)
    with pytest.raises(ValueError, match="not a valid next node"):
        rollout(model, lambda w, a, p: p, steps=3)


def test_a_policy_that_never_visits_every_node_is_labelled_not_silently_returned():
    from mavferry.core.io import bundled_scenario
    from mavferry.core.scenario import load_scenario

    sc = load_scenario(bundled_scenario("network1"))
    model = FerryModel.of(sc)

    def ping_pong(waiting, aboard, pos, prev=None):
        return 1 if pos == 0 else 0

    ex = extract_route(sc, model, ping_pong, starts=[0, 1])
    assert not ex.covers and ex.how == "misses-nodes" and ex.ad_s == float("inf")
    assert set(ex.route.nodes) == {"A", "B"}
