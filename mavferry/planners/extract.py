"""Route extraction from a trained policy (the seed's Algorithm 4, done properly).

The seed rolls its greedy policy out for 20 actions and "searches for a
repetitive pattern" by eye. Here the greedy policy is rolled out on the
*expected-count* model (:meth:`FerryModel.expected_next`: backlogs grow by λ·t
in expectation, deliveries and pick-ups on arrival), which is deterministic, so
the same policy always gives the same route. The shortest period that repeats
at the end of the rollout (:func:`mavferry.core.route.find_period`) is the route, in
canonical rotation. By default every reset state (each start node) is rolled
out and the best of the policy's own cycles is kept. If the policy never settles into a cycle that visits every
node, the fallback is the best window of the rollout's second half scored by the
analytic AD (:func:`mavferry.core.route.best_window`); :attr:`Extraction.settled`
says which happened.

Under a multicopter model (``model.kinematics == "multicopter"``) the rollout
tracks the previous node too (the policy is called as ``policy(waiting, aboard,
pos, prev)``, the durations are the model's corner-aware steps) and routes are
scored by :meth:`mavferry.timing.legs.CycleTimes.ad` under the same model and profile.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mavferry.core.route import Route, best_window, find_period
from mavferry.core.scenario import Scenario
from mavferry.dtn.metrics import analytic_ad_idx
from mavferry.dtn.model import FerryModel

#: A greedy policy: (waiting N×N, aboard N, position) → next node index (≠ position);
#: under a multicopter model it is called with the previous node (or None) as a 4th argument.
Policy = Callable[..., int]


@dataclass(frozen=True)
class Extraction:
    """The route a policy flies and how it was found."""

    route: Route
    """Canonical rotation of the cycle."""
    settled: bool
    """True: the rollout ends in a repeating cycle visiting every node (repeated ≥ 3 times).
    False: it never did, and ``route`` is the best window cut from the rollout."""
    rollout: tuple[int, ...]
    """The node indices visited by the greedy rollout (start included)."""
    ad_s: float
    """Analytic AD of ``route`` (under the model's kinematics)."""
    covers: bool = True
    """False: the policy never visits some node, ``route`` misses it and ``ad_s`` is inf."""

    @property
    def start(self) -> int:
        """Index of the node the rollout started from."""
        return self.rollout[0]

    @property
    def how(self) -> str:
        """``"cycle"``, ``"best-window"`` or ``"misses-nodes"`` (a route that does not visit
        every node: never to be compiled or flown; for tables and JSON)."""
        if not self.covers:
            return "misses-nodes"
        return "cycle" if self.settled else "best-window"


def rollout(
    model: FerryModel, policy: Policy, *, start: int = 0, steps: int | None = None
) -> list[int]:
    """Greedy rollout on the expected-count model from empty buffers at ``start``
    (multicopter: with no previous node, as after a reset)."""
    n = model.n
    steps = steps or max(60, 30 * n)
    waiting = np.zeros((n, n))
    aboard = np.zeros(n)
    pos = start
    prev: int | None = None
    seq = [pos]
    for _ in range(steps):
        if model.multicopter:
            k = int(policy(waiting, aboard, pos, prev))
        else:
            k = int(policy(waiting, aboard, pos))
        if k == pos or not 0 <= k < n:
            raise ValueError(f"policy chose {k} at node {pos}: not a valid next node")
        w_next, a_next, _, _ = model.expected_next(waiting, aboard, pos, prev)
        waiting, aboard, prev, pos = w_next[k], a_next[k], pos, k
        seq.append(pos)
    return seq


def extract_route(
    scenario: Scenario,
    model: FerryModel,
    policy: Policy,
    *,
    start: int | None = None,
    steps: int | None = None,
    starts: Sequence[int] | None = None,
) -> Extraction:
    """Algorithm 4: roll out ``policy`` greedily and return its repeating cycle as a Route.

    ``start=None`` rolls out from every reset state (empty buffers, UAV at each
    node in turn: the environment's random start) and keeps the cycle with the
    lowest analytic AD, a settled one before any fallback window (``starts``: only
    from those nodes). Every candidate is a cycle the policy itself flies; nothing
    is optimised here.
    """
    if start is not None:
        return _extract_one(scenario, model, policy, start=start, steps=steps)
    from_ = range(scenario.n) if starts is None else starts
    cands = [_extract_one(scenario, model, policy, start=k, steps=steps) for k in from_]
    return min(cands, key=lambda e: (not e.settled, e.ad_s))


def _extract_one(
    scenario: Scenario, model: FerryModel, policy: Policy, *, start: int, steps: int | None
) -> Extraction:
    n = scenario.n
    seq = rollout(model, policy, start=start, steps=steps)
    legs, rates = scenario.leg_time_s, scenario.rate_matrix
    times = model.flight.cycles(scenario) if model.multicopter else None

    def score(idx: list[int]) -> float:
        if times is not None:
            return times.ad(idx)
        return analytic_ad_idx(legs, rates, idx)

    cycle = find_period(seq, min_repeats=3)
    settled = cycle is not None and len(set(cycle)) == n
    if not settled:
        tail = seq[len(seq) // 2 :]
        # the best window visiting every node; if the policy never visits them all,
        # the best window over what it does visit (its analytic AD is then inf)
        cycle = best_window(tail, n, score) or cycle or best_window(tail, len(set(tail)), score)
    if cycle is None:
        cycle = list(range(n))
    route = Route.from_indices(scenario, cycle).canonical()
    return Extraction(
        route=route,
        settled=settled,
        rollout=tuple(seq),
        ad_s=score(route.indices(scenario)),
        covers=len(set(cycle)) == n,
    )
