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


def median_ci(
    values: Sequence[float] | np.ndarray, level: float = 0.95
) -> tuple[float, float, float]:
    """Distribution-free confidence interval of a median: (lo, hi, coverage).

    With the n values sorted, x₍ₗ₎ ≤ median ≤ x₍ₙ₋ₗ₊₁₎ holds with probability
    P(l ≤ B ≤ n − l) for B ~ Binomial(n, ½), whatever the distribution (order statistics;
    W. J. Conover, *Practical Nonparametric Statistics*, 3rd ed., 1999, §3.2): l is the
    largest rank whose coverage is still at least ``level``. With too few values for
    ``level`` (n ≤ 5 at 95 %) the interval is the range and ``coverage`` says what it holds."""
    x = np.sort(np.asarray(values, dtype=float))
    n = int(x.size)
    if n == 0:
        raise ValueError("median_ci needs at least one value")
    pmf = [math.comb(n, k) / 2.0**n for k in range(n + 1)]
    best = 1
    for rank in range(1, n // 2 + 1):
        if sum(pmf[rank : n - rank + 1]) >= level:
            best = rank
    coverage = sum(pmf[best : n - best + 1])
    return float(x[best - 1]), float(x[n - best]), float(coverage)


def lower_bound_s(scenario: Scenario) -> float:
    """Σ λ_ij t_ij / F: no message can travel faster than a direct flight (plus a hover)."""
    lam = scenario.rate_matrix
    return float((lam * scenario.leg_time_s).sum() / lam.sum())


def analytic_ad(scenario: Scenario, route: Route) -> float:
    """Steady-state average delay (s) of flying ``route`` forever (design.md, "The model")."""
    return analytic_ad_idx(scenario.leg_time_s, scenario.rate_matrix, route.validate(scenario))


@dataclass(frozen=True)
class ReplayResult:
    """Delays of messages replayed on a visit timeline (a sample of the traffic, maybe thinned)."""

    ad_s: float
    """Mean delay of the counted, delivered messages (s); nan when none was delivered."""
    ci95_s: float
    """Half-width of the 95 % confidence interval of ``ad_s`` (batch means over generation time)."""
    delivery_ratio: float
    """Delivered / generated among the counted messages."""
    generated: int
    delivered: int
    share: float = 1.0
    """Share of the traffic simulated: 1, or less when the expected messages exceeded the
    replay's ``max_messages`` budget (every flow thinned alike: an unbiased sample)."""


#: Up to this many nodes :func:`replay` draws pair by pair, in the order every seeded
#: figure of the bundled networks was measured in; above it, all at once (2N searches
#: instead of 2N²: a 200-node replay of 2 M messages in ~1 s rather than ~10 s).
PAIR_LOOP_MAX_NODES = 60


def sample_share(total_rate: float, span_s: float, max_messages: int | None) -> float:
    """The share of the traffic a replay of ``span_s`` at ``total_rate`` msg/s simulates
    within ``max_messages`` (None: no budget): 1, or budget / expected messages."""
    expected = total_rate * span_s
    if max_messages is None or not expected > max_messages:  # NaN: nothing to thin
        return 1.0
    return max_messages / expected


def visits_per_node(
    visit_nodes: Sequence[int] | np.ndarray, visit_times_s: Sequence[float] | np.ndarray, n: int
) -> list[np.ndarray]:
    """The sorted completion times of each node's visits."""
    nodes = np.asarray(visit_nodes, dtype=np.intp)
    times = np.asarray(visit_times_s, dtype=float)
    order = np.argsort(times, kind="stable")
    nodes, times = nodes[order], times[order]
    return [times[nodes == i] for i in range(n)]


def replay(
    visit_nodes: Sequence[int] | np.ndarray,
    visit_times_s: Sequence[float] | np.ndarray,
    rates: np.ndarray,
    *,
    start_s: float,
    end_s: float,
    rng: np.random.Generator,
    batches: int = 30,
    max_messages: int | None = None,
) -> ReplayResult:
    """Replay seeded Poisson traffic on a timeline of visit completions.

    Messages are generated for every pair (i, j) as Poisson processes over
    ``[start_s, end_s]``; each is picked up at the first visit of i at or after its
    generation and delivered at the first visit of j after the pick-up. Messages
    never delivered on the timeline count against the delivery ratio and are left
    out of the AD. The CI comes from ``batches`` equal slices of generation time.

    ``max_messages`` bounds the work: when more messages are expected, every flow is
    thinned to the same share (:func:`sample_share`, in ``share``): a Poisson process
    thinned independently is Poisson, so the sample's AD estimates the same mean with a
    wider CI. The same ``rng`` state and share give the same messages on any timeline.
    The exact figures need no messages at all: :func:`timeline_ad`.
    """
    n = rates.shape[0]
    per_node = visits_per_node(visit_nodes, visit_times_s, n)
    span = end_s - start_s
    share = sample_share(float(np.sum(rates)), span, max_messages)
    if n > PAIR_LOOP_MAX_NODES:
        gen_t, delays, generated = _draw_by_node(per_node, rates, share, start_s, end_s, rng)
        return _replay_result(gen_t, delays, generated, share, start_s, span, batches)
    gen_all: list[np.ndarray] = []
    delay_all: list[np.ndarray] = []
    generated = 0
    # one pair at a time, in this order: the draws (and so every seeded figure) do not
    # depend on N's vectorisation; the loop body is kept to array methods (hot at N = 200)
    poisson, uniform = rng.poisson, rng.uniform
    expect = (np.asarray(rates, dtype=float) * (share * span)).tolist()
    for i in range(n):
        vi = per_node[i]
        mi = len(vi)
        row = expect[i]
        for j in range(n):
            mean = row[j]
            if i == j or mean <= 0:
                continue
            count = int(poisson(mean))
            if count == 0:
                continue
            generated += count
            gen = uniform(start_s, end_s, size=count)
            if mi == 0:
                continue
            vj = per_node[j]
            pick_pos = vi.searchsorted(gen, side="left")
            ok = pick_pos < mi
            pick = vi[np.minimum(pick_pos, mi - 1)]
            drop_pos = vj.searchsorted(pick, side="right")
            ok &= drop_pos < len(vj)
            if len(vj) == 0:
                continue
            drop = vj[np.minimum(drop_pos, len(vj) - 1)]
            if not ok.all():
                gen, drop = gen[ok], drop[ok]
            gen_all.append(gen)
            delay_all.append(drop - gen)
    gen_t = np.concatenate(gen_all) if gen_all else np.zeros(0)
    delays = np.concatenate(delay_all) if delay_all else np.zeros(0)
    return _replay_result(gen_t, delays, generated, share, start_s, span, batches)


def _draw_by_node(
    per_node: list[np.ndarray],
    rates: np.ndarray,
    share: float,
    start_s: float,
    end_s: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`replay`'s messages drawn all at once (counts of every pair, then every
    generation time) and routed with 2N searches instead of 2N² (above
    :data:`PAIR_LOOP_MAX_NODES` nodes): the same process, another draw order.
    (generation times, delays of the delivered messages, messages generated)."""
    n = rates.shape[0]
    expect = np.asarray(rates, dtype=float) * (share * (end_s - start_s))
    np.fill_diagonal(expect, 0.0)
    counts = rng.poisson(expect).ravel()
    generated = int(counts.sum())
    gen = rng.uniform(start_s, end_s, size=generated)
    dst = np.repeat(np.tile(np.arange(n), n), counts)
    pick = np.full(generated, np.inf)
    bounds = np.concatenate(([0], np.cumsum(counts.reshape(n, n).sum(axis=1))))
    for i in range(n):  # messages are grouped by source
        lo, hi, vi = int(bounds[i]), int(bounds[i + 1]), per_node[i]
        if hi > lo and len(vi):
            pos = vi.searchsorted(gen[lo:hi], side="left")
            ok = pos < len(vi)
            pick[lo:hi][ok] = vi[pos[ok]]
    drop = np.full(generated, np.inf)
    by_dst = np.argsort(dst, kind="stable")
    d_bounds = np.concatenate(([0], np.cumsum(np.bincount(dst, minlength=n))))
    for j in range(n):
        rows = by_dst[int(d_bounds[j]) : int(d_bounds[j + 1])]
        vj = per_node[j]
        if len(rows) and len(vj):
            pos = vj.searchsorted(pick[rows], side="right")
            ok = pos < len(vj)
            drop[rows[ok]] = vj[pos[ok]]
    done = np.isfinite(drop)
    return gen[done], drop[done] - gen[done], generated


def _replay_result(
    gen_t: np.ndarray,
    delays: np.ndarray,
    generated: int,
    share: float,
    start_s: float,
    span: float,
    batches: int,
) -> ReplayResult:
    """AD, batch-means CI and delivery ratio of the delivered messages."""
    if len(delays) == 0:
        return ReplayResult(math.nan, math.nan, 0.0, generated, 0, share)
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
    return ReplayResult(ad, ci, len(delays) / generated, generated, len(delays), share)


@dataclass(frozen=True)
class TimelineAD:
    """The exact expected figures of Poisson traffic on a visit timeline (:func:`timeline_ad`)."""

    ad_s: float
    """Expected delay of the messages delivered on the timeline (s); nan when none can be."""
    delivery_ratio: float
    """Expected share of the messages generated in the window that the timeline delivers."""


def timeline_ad(
    visit_nodes: Sequence[int] | np.ndarray,
    visit_times_s: Sequence[float] | np.ndarray,
    rates: np.ndarray,
    *,
    start_s: float,
    end_s: float,
) -> TimelineAD:
    """The referee's closed form over any timeline of visit completions, planned or flown:
    what :func:`replay` estimates, computed exactly and without messages.

    With the conventions of :func:`replay`, an i→j message generated in the gap
    (T', T] between two visits of i is picked up at T and delivered at D_j(T), the first
    visit of j after T (none: never delivered). Over the window [a, b] = (T', T] ∩
    [start_s, end_s] a Poisson flow of rate λ_ij generates λ_ij (b − a) messages, whose
    delays sum to λ_ij ∫_a^b (D_j(T) − t) dt = λ_ij (b − a)(D_j(T) − (a + b)/2). So::

        AD = Σ_ij λ_ij Σ_T (b − a)(D_j(T) − (a + b)/2) / Σ_ij λ_ij Σ_T (b − a),

    both sums over the gaps whose D_j(T) exists, and the delivery ratio is the denominator
    over Σ_ij λ_ij (end_s − start_s). On a periodic timeline of whole laps this is
    :func:`mavferry.timing.cycles.analytic_ad_cycle` (tests/test_timeline_ad.py). Cost:
    O(N · visits · log visits), no messages.
    """
    n = rates.shape[0]
    per_node = visits_per_node(visit_nodes, visit_times_s, n)
    lo, hi = float(start_s), float(end_s)
    num = 0.0  # Σ λ (b − a)(D − mid) over delivered gaps
    den = 0.0  # Σ λ (b − a) over delivered gaps
    lost = 0.0  # Σ λ × the generation time whose messages the timeline never delivers
    for i in range(n):
        lam = rates[i]
        if not lam.any():
            continue
        vi = per_node[i]
        out = float(lam.sum()) - float(lam[i])
        if not len(vi) or vi[-1] < lo:
            lost += out * (hi - lo)
            continue
        lost += out * max(0.0, hi - float(vi[-1]))  # after the last visit of i: never picked up
        a = np.maximum(np.concatenate(([-np.inf], vi[:-1])), lo)
        b = np.minimum(vi, hi)
        use = b > a
        a, b, t = a[use], b[use], vi[use]
        width = b - a
        mid = (a + b) / 2.0
        for j in np.flatnonzero(lam):
            if j == i:
                continue
            vj = per_node[j]
            pos = np.searchsorted(vj, t, side="right")
            ok = pos < len(vj)
            if not ok.all():
                lost += float(lam[j]) * float(width[~ok].sum())
            if not ok.any():
                continue
            drop = vj[pos[ok]]
            w = width[ok]
            num += float(lam[j]) * float((w * (drop - mid[ok])).sum())
            den += float(lam[j]) * float(w.sum())
    generated = (float(np.sum(rates)) - float(np.trace(rates))) * (hi - lo)
    ratio = 1.0 - lost / generated if generated > 0 else math.nan
    if den <= 0:
        return TimelineAD(math.nan, 0.0 if generated > 0 else math.nan)
    return TimelineAD(num / den, ratio)


def route_timeline(
    scenario: Scenario,
    idx: Sequence[int],
    laps: int,
    leg_durations_s: Sequence[float] | None = None,
) -> tuple[list[int], list[float]]:
    """Visit completions of ``laps`` laps of the cycle ``idx``, the first at t = 0.

    Leg k lasts ``leg_durations_s[k]`` (default: the scenario's ``leg_time_s`` matrix)."""
    nodes, times = _timeline_arrays(scenario, idx, laps, leg_durations_s)
    return nodes.tolist(), times.tolist()


def _timeline_arrays(
    scenario: Scenario,
    idx: Sequence[int],
    laps: int,
    leg_durations_s: Sequence[float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`route_timeline` as arrays (the clock summed leg by leg, as a flight does)."""
    arr = np.asarray(idx, dtype=np.intp)
    if leg_durations_s is None:
        legs = np.asarray(scenario.leg_time_s[arr, np.roll(arr, -1)], dtype=float)
    else:
        legs = np.asarray(leg_durations_s, dtype=float)
    steps = np.tile(legs, laps)
    times = np.concatenate(([0.0], np.cumsum(steps)[:-1])) if len(steps) else np.zeros(0)
    return np.tile(arr, laps), times


@dataclass(frozen=True)
class SimResult:
    """Event-simulated AD of a route flown for many laps (a sampled cross-check of the
    analytic AD, within a message budget)."""

    ad_s: float
    ci95_s: float
    delivery_ratio: float
    """Share of the messages generated during the flight that are delivered by its end:
    exact, the closed form over the flight's visits (:func:`timeline_ad`)."""
    messages: int
    """Messages simulated for the steady-state AD."""
    laps: int
    share: float = 1.0
    """Share of the traffic simulated (< 1: thinned to ``max_messages``, :func:`replay`)."""


def simulate_ad(
    scenario: Scenario,
    route: Route,
    *,
    laps: int = 400,
    seed: int = 0,
    leg_durations_s: Sequence[float] | None = None,
    max_messages: int | None = limits.SIM_MESSAGE_BUDGET,
) -> SimResult:
    """Event-simulated AD of ``route`` with its 95 % CI (seeded, message level).

    The AD counts messages generated from the end of the first lap to the end of
    lap ``laps + 1``, all of which are delivered by lap ``laps + 3`` (a message is
    delivered within two laps), so it estimates the steady state of
    :func:`analytic_ad`. The delivery ratio is that of a flight of ``laps + 1``
    laps, messages generated during it and delivered before it ends, computed exactly
    (:func:`timeline_ad`: no second replay).
    ``leg_durations_s`` (leg k of the route; default the ``leg_time_s`` matrix)
    gives the legs another timing model (:func:`mavferry.timing.legs.cycle_leg_durations_s`).
    The replay simulates at most ``max_messages`` messages (a thinned sample beyond,
    :func:`replay`; ``share`` says how much); the visits are checked
    against :data:`~mavferry.core.limits.MAX_SIM_VISITS` before any work.
    """
    idx = route.validate(scenario)
    lap = route.lap_time_s(scenario) if leg_durations_s is None else float(sum(leg_durations_s))
    check_sim_visits(laps, len(idx))
    nodes, times = _timeline_arrays(scenario, idx, laps + 3, leg_durations_s)
    rng = np.random.default_rng(seed)
    steady = replay(
        nodes, times, scenario.rate_matrix, start_s=lap, end_s=(laps + 1) * lap, rng=rng,
        max_messages=max_messages,
    )  # fmt: skip
    flight_end = (laps + 1) * lap
    cut = int(np.searchsorted(times, flight_end, side="right"))
    flight = timeline_ad(
        nodes[:cut], times[:cut], scenario.rate_matrix, start_s=0.0, end_s=flight_end
    )
    return SimResult(
        steady.ad_s, steady.ci95_s, flight.delivery_ratio, steady.generated, laps, steady.share
    )


def check_sim_visits(laps: int, lap_visits: int) -> None:
    """MavferryError (one line) when ``laps`` laps of ``lap_visits`` visits are more visits
    than :data:`~mavferry.core.limits.MAX_SIM_VISITS` (checked before any simulation)."""
    if (laps + 3) * lap_visits > limits.MAX_SIM_VISITS:
        raise MavferryError(
            f"--sim-laps {laps:,}: simulating {laps:,} laps of {lap_visits} visits is more than "
            f"the {limits.MAX_SIM_VISITS:,} visits supported (fewer laps)"
        )
