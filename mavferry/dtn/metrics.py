"""The AD referee: analytic steady-state average delay of a route, an event
simulation with a confidence interval, a timeline replay, and the lower bound.

Conventions (shared with :mod:`mavferry.dtn.env`): a visit *completes* when the
UAV has flown to the node and hovered ``hover_s`` there; at that instant it
delivers every message aboard for the node and picks up everything the node
holds. A message generated at node i for node j waits for the next visit of i,
then rides to the next visit of j after that.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavferry.core import limits
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.timing.cycles import analytic_ad_idx

#: Two-sided 97.5 % Student t quantiles by degrees of freedom (for batch-means CIs).
_T975 = {
    1: 12.706,
    2: 4.303,
    3: 3.182,
    4: 2.776,
    5: 2.571,
    6: 2.447,
    7: 2.365,
    8: 2.306,
    9: 2.262,
    10: 2.228,
    14: 2.145,
    19: 2.093,
    24: 2.064,
    29: 2.045,
    39: 2.023,
}


def t975(df: int) -> float:
    """97.5 % quantile of Student's t with ``df`` degrees of freedom.

    Tabulated values are exact; between them the next *smaller* tabulated df is
    used, whose quantile is larger: the interval is never too narrow.
    """
    if df <= 0:
        return math.inf
    if df > 39:
        return 1.96 + 2.4 / df  # within 0.5 % of the exact value beyond 40
    return _T975[max(k for k in _T975 if k <= df)]


def lower_bound_s(scenario: Scenario) -> float:
    """Σ λ_ij t_ij / F: no message can travel faster than a direct flight (plus a hover)."""
    lam = scenario.rate_matrix
    return float((lam * scenario.leg_time_s).sum() / lam.sum())


def analytic_ad(scenario: Scenario, route: Route) -> float:
    """Steady-state average delay (s) of flying ``route`` forever (design.md, "The model")."""
    return analytic_ad_idx(scenario.leg_time_s, scenario.rate_matrix, route.validate(scenario))


@dataclass(frozen=True)
class ReplayResult:
    """Delays of messages replayed on a visit timeline."""

    ad_s: float
    """Mean delay of the counted, delivered messages (s); nan when none was delivered."""
    ci95_s: float
    """Half-width of the 95 % confidence interval of ``ad_s`` (batch means over generation time)."""
    delivery_ratio: float
    """Delivered / generated among the counted messages."""
    generated: int
    delivered: int


def check_message_count(total_rate: float, span_s: float) -> None:
    """MavferryError (one line) when replaying ``total_rate`` msg/s over ``span_s`` would
    generate more than :data:`~mavferry.core.limits.MAX_REPLAY_MESSAGES` messages."""
    expected = total_rate * span_s
    if not expected <= limits.MAX_REPLAY_MESSAGES:  # NaN too
        raise MavferryError(
            f"replaying the traffic over {span_s:,.0f} s would generate ~{expected:,.0f} "
            f"messages, more than the {limits.MAX_REPLAY_MESSAGES:,} supported (fewer laps, "
            "lower rates or shorter legs)"
        )


def replay(
    visit_nodes: Sequence[int],
    visit_times_s: Sequence[float],
    rates: np.ndarray,
    *,
    start_s: float,
    end_s: float,
    rng: np.random.Generator,
    batches: int = 30,
) -> ReplayResult:
    """Replay seeded Poisson traffic on a timeline of visit completions.

    Messages are generated for every pair (i, j) as Poisson processes over
    ``[start_s, end_s]``; each is picked up at the first visit of i at or after its
    generation and delivered at the first visit of j after the pick-up. Messages
    never delivered on the timeline count against the delivery ratio and are left
    out of the AD. The CI comes from ``batches`` equal slices of generation time.
    """
    nodes = np.asarray(visit_nodes, dtype=np.intp)
    times = np.asarray(visit_times_s, dtype=float)
    order = np.argsort(times, kind="stable")
    nodes, times = nodes[order], times[order]
    n = rates.shape[0]
    per_node = [times[nodes == i] for i in range(n)]
    span = end_s - start_s
    check_message_count(float(np.sum(rates)), span)
    gen_all: list[np.ndarray] = []
    delay_all: list[np.ndarray] = []
    generated = 0
    for i in range(n):
        vi = per_node[i]
        for j in range(n):
            lam = rates[i, j]
            if i == j or lam <= 0:
                continue
            count = int(rng.poisson(lam * span))
            if count == 0:
                continue
            generated += count
            gen = rng.uniform(start_s, end_s, size=count)
            vj = per_node[j]
            pick_pos = np.searchsorted(vi, gen, side="left")
            ok = pick_pos < len(vi)
            pick = vi[np.minimum(pick_pos, len(vi) - 1)] if len(vi) else np.full(count, np.inf)
            drop_pos = np.searchsorted(vj, pick, side="right")
            ok &= drop_pos < len(vj)
            if not ok.any():
                continue
            drop = vj[np.minimum(drop_pos, len(vj) - 1)]
            gen_all.append(gen[ok])
            delay_all.append(drop[ok] - gen[ok])
    if not delay_all:
        return ReplayResult(math.nan, math.nan, 0.0, generated, 0)
    gen_t = np.concatenate(gen_all)
    delays = np.concatenate(delay_all)
    ad = float(delays.mean())
    slot = np.minimum(((gen_t - start_s) / span * batches).astype(int), batches - 1)
    sums = np.bincount(slot, weights=delays, minlength=batches)
    counts = np.bincount(slot, minlength=batches)
    means = sums[counts > 0] / counts[counts > 0]
    ci = (
        t975(len(means) - 1) * float(means.std(ddof=1)) / math.sqrt(len(means))
        if len(means) > 1
        else math.inf
    )
    return ReplayResult(ad, ci, len(delays) / generated, generated, len(delays))


def route_timeline(
    scenario: Scenario,
    idx: Sequence[int],
    laps: int,
    leg_durations_s: Sequence[float] | None = None,
) -> tuple[list[int], list[float]]:
    """Visit completions of ``laps`` laps of the cycle ``idx``, the first at t = 0.

    Leg k lasts ``leg_durations_s[k]`` (default: the scenario's ``leg_time_s`` matrix)."""
    arr = list(idx)
    if leg_durations_s is None:
        legs = [
            float(scenario.leg_time_s[arr[k], arr[(k + 1) % len(arr)]]) for k in range(len(arr))
        ]
    else:
        legs = [float(x) for x in leg_durations_s]
    nodes: list[int] = []
    times: list[float] = []
    t = 0.0
    for _ in range(laps):
        for k, node in enumerate(arr):
            nodes.append(node)
            times.append(t)
            t += legs[k]
    return nodes, times


@dataclass(frozen=True)
class SimResult:
    """Event-simulated AD of a route flown for many laps."""

    ad_s: float
    ci95_s: float
    delivery_ratio: float
    """Share of the messages generated during the flight that were delivered by its end."""
    messages: int
    laps: int


def simulate_ad(
    scenario: Scenario,
    route: Route,
    *,
    laps: int = 400,
    seed: int = 0,
    leg_durations_s: Sequence[float] | None = None,
) -> SimResult:
    """Event-simulated AD of ``route`` with its 95 % CI (seeded, message level).

    The AD counts messages generated from the end of the first lap to the end of
    lap ``laps + 1``, all of which are delivered by lap ``laps + 3`` (a message is
    delivered within two laps), so it estimates the steady state of
    :func:`analytic_ad`. The delivery ratio is that of a flight of ``laps + 1``
    laps: messages generated during it and delivered before it ends.
    ``leg_durations_s`` (leg k of the route; default the ``leg_time_s`` matrix)
    gives the legs another timing model (:func:`mavferry.timing.legs.cycle_leg_durations_s`).
    """
    idx = route.validate(scenario)
    lap = route.lap_time_s(scenario) if leg_durations_s is None else float(sum(leg_durations_s))
    if (laps + 3) * len(idx) > limits.MAX_REPLAY_MESSAGES:
        raise MavferryError(
            f"simulating {laps:,} laps of {len(idx)} visits is more than the "
            f"{limits.MAX_REPLAY_MESSAGES:,} visits supported (fewer laps)"
        )
    check_message_count(scenario.total_rate, (laps + 1) * lap)
    nodes, times = route_timeline(scenario, idx, laps + 3, leg_durations_s)
    rng = np.random.default_rng(seed)
    steady = replay(
        nodes, times, scenario.rate_matrix, start_s=lap, end_s=(laps + 1) * lap, rng=rng
    )
    flight_end = (laps + 1) * lap
    cut = [k for k, t in enumerate(times) if t <= flight_end]
    flight = replay(
        [nodes[k] for k in cut],
        [times[k] for k in cut],
        scenario.rate_matrix,
        start_s=0.0,
        end_s=flight_end,
        rng=rng,
    )
    return SimResult(steady.ad_s, steady.ci95_s, flight.delivery_ratio, steady.generated, laps)
