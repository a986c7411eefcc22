"""The AD referee for a fleet: K ferries, each flying its own cycle from its own phase.

Model (an extension of :mod:`mavferry.dtn.metrics` to K ferries). Ferry f flies the
cycle ``routes[f]`` forever, its first visit completing at ``offsets_s[f]`` (and, in
steady state, it has been flying since t = -∞: visit k of lap m completes at
``φ_f + c_k + m L_f``, with c_k the completion time of visit k within a lap). The
nodes are stores: at a visit, messages may move between the node and the ferry in
both directions, and a ferry delivers what it carries for the node.

**Routing: earliest arrival.** The schedule is the plan, known to every ferry,
so each message follows the earliest-arrival journey through the time-expanded
graph of visits: it waits at its source for a ferry, rides, and may be left at
any node that another ferry visits later (a hand-over) when that reaches its
destination sooner; a further hand-over is allowed. With one ferry, or with K
ferries that never share a node, no journey beats staying aboard, and the rule
is exactly the single-ferry referee's.

**The closed form for any schedule.** Every message generated at node i in the
gap (T', T] between two consecutive visits of i (by any ferries) has the same
earliest journey: it leaves i at T, and arrives at j at EA_j(i, T). With
generation uniform in time, over a window [W0, W1] of generation time::

    AD = Σ_ij λ_ij Σ_{visits T of i} |(a, b]| · (EA_j(i, T) − (a + b)/2) / (F (W1 − W0)),
    (a, b] = (T', T] ∩ [W0, W1]

For a periodic schedule (every ferry's lap equal, e.g. K ferries on one route)
a window of one period makes this the *exact* steady state, and with a single
ferry it is term by term the one-ferry formula
``D_ij = Σ_k (g_k / L)(g_k / 2 + r_kj)`` of :func:`mavferry.timing.cycles.analytic_ad_cycle`.
When the laps differ the schedule is not periodic; the same sum over a long
window (``horizon_laps`` of the longest lap) is the exact average delay of the
messages generated in that window, which converges to the steady state as the
window grows (the estimate of the truncation error is ``spread_s``).

EA is computed by one backward sweep over the visits (a profile search): at a
visit of node v at T by ferries F, every state there (the node's store and the
ferries aboard) takes the best of their continuations, and arrival at v is T.
:func:`simulate_fleet_ad` checks it independently: seeded Poisson messages, each
routed by a *forward* label scan from its pick-up.

**Lower bound for K ferries** (:func:`fleet_lower_bound_s`): a message's delay is
its wait at the source plus a ride of at least the direct flight t_ij. A node i
visited n_i times per period P has mean wait Σ g²/(2P) ≥ P/(2 n_i) (Cauchy-Schwarz),
and every visit of i follows a leg of at least m_i = min_u t_ui, so the fleet's
visits obey Σ_i n_i m_i ≤ K P. Minimising Σ_i w_i P/(2 n_i) (w_i = Σ_j λ_ij / F)
under that constraint (Lagrange) gives::

    LB_K = Σ λ_ij t_ij / F + (Σ_i √(w_i m_i))² / (2K)

The first term is the single-ferry :func:`mavferry.dtn.metrics.lower_bound_s`;
the waiting term falls as 1/K.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from mavferry.core import limits
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.metrics import sample_share, t975
from mavferry.timing.flight import FlightModel, flight_or_constant

#: Visits of one node closer in time than this are simultaneous (one exchange).
SIMULTANEOUS_S = 1e-9
#: Laps that agree to this relative tolerance make a periodic schedule.
PERIODIC_RTOL = 1e-12
#: Laps whose ratio to the longest is an integer to this relative tolerance make a schedule
#: periodic with the longest lap (a drift of 1e-9 of a period per period: nil over one).
COMMENSURATE_RTOL = 1e-9


def commensurate(laps_s: Sequence[float]) -> bool:
    """True when the longest lap is a whole multiple of every lap (to COMMENSURATE_RTOL)."""
    top = max(laps_s)
    return all(
        abs(top / lap - round(top / lap)) <= COMMENSURATE_RTOL * (top / lap) for lap in laps_s
    )


class FleetError(MavferryError):
    """A fleet plan that does not fit its scenario (unknown nodes, nodes nobody visits, ...)."""


@dataclass(frozen=True)
class FleetPlan:
    """K routes and the completion time of each ferry's first visit.

    ``offsets_s[f]`` is ferry f's phase: its visit of ``routes[f].nodes[0]``
    completes at that time (mod its lap). ``strategy`` names the planner.
    ``speeds_m_s[f]``, when given, is ferry f's commanded cruise speed (default: the
    scenario's ``speed_m_s`` for every ferry): a route slowed so that the laps of K
    routes are commensurate (``planners.fleet.lock_periods``).
    """

    routes: tuple[Route, ...]
    offsets_s: tuple[float, ...]
    strategy: str = "given"
    speeds_m_s: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.routes:
            raise FleetError("a fleet plan needs at least one route")
        if len(self.offsets_s) != len(self.routes):
            raise FleetError(
                f"fleet plan: {len(self.routes)} routes but {len(self.offsets_s)} offsets"
            )
        for f, off in enumerate(self.offsets_s):
            if not math.isfinite(off):
                raise FleetError(f"fleet plan: offsets_s[{f}] = {off} is not finite")
        if self.speeds_m_s and len(self.speeds_m_s) != len(self.routes):
            raise FleetError(
                f"fleet plan: {len(self.routes)} routes but {len(self.speeds_m_s)} speeds"
            )
        for f, v in enumerate(self.speeds_m_s):
            if not (math.isfinite(v) and v > 0):
                raise FleetError(f"fleet plan: speeds_m_s[{f}] = {v} must be > 0")

    @property
    def k(self) -> int:
        """Number of ferries."""
        return len(self.routes)

    def indices(self, scenario: Scenario) -> list[list[int]]:
        """Each route's node indices; FleetError when the routes together miss a node."""
        idx = [r.indices(scenario) for r in self.routes]
        seen = {i for route in idx for i in route}
        missing = [node.id for k, node in enumerate(scenario.nodes) if k not in seen]
        if missing:
            raise FleetError(f"fleet plan: no ferry visits {', '.join(missing)}")
        return idx

    def speed_of(self, scenario: Scenario, f: int) -> float:
        """Ferry f's cruise speed (m/s)."""
        return self.speeds_m_s[f] if self.speeds_m_s else scenario.uav.speed_m_s

    def to_json(self) -> dict[str, object]:
        """``routes`` (lists of node ids), ``offsets_s``, ``strategy`` (and ``speeds_m_s``
        when the plan sets them)."""
        out: dict[str, object] = {
            "strategy": self.strategy,
            "routes": [list(r.nodes) for r in self.routes],
            "offsets_s": list(self.offsets_s),
        }
        if self.speeds_m_s:
            out["speeds_m_s"] = list(self.speeds_m_s)
        return out


def at_speed(scenario: Scenario, speed_m_s: float) -> Scenario:
    """``scenario`` with its ferry's cruise speed set to ``speed_m_s`` (itself when equal)."""
    if speed_m_s == scenario.uav.speed_m_s:
        return scenario
    return replace(scenario, uav=replace(scenario.uav, speed_m_s=speed_m_s))


def plan_legs_s(scenario: Scenario, plan: FleetPlan, flight: FlightModel) -> list[np.ndarray]:
    """Each route's leg durations under ``flight``, at that ferry's speed."""
    idx = plan.indices(scenario)
    return [
        np.asarray(flight.durations_s(at_speed(scenario, plan.speed_of(scenario, f)), route))
        for f, route in enumerate(idx)
    ]


@dataclass(frozen=True)
class FleetAD:
    """The referee's figures for a fleet plan."""

    ad_s: float
    """Steady-state AD (s); inf when some traffic has no journey (disconnected routes)."""
    periodic: bool
    """True when every lap is equal: ``ad_s`` is the exact steady state over one period."""
    window_s: float
    """Generation time averaged over (one period, or ``horizon_laps`` longest laps)."""
    spread_s: float
    """Non-periodic: |AD of the window's first half − second half| (truncation estimate); 0
    when periodic."""
    per_pair_s: np.ndarray
    """(N, N) mean delay of i→j messages (nan where λ_ij = 0)."""


#: A fleet's visits: (ferry, node, time) arrays of equal length.
FleetVisits = tuple[np.ndarray, np.ndarray, np.ndarray]


def fleet_timeline(
    idx: Sequence[Sequence[int]],
    legs: Sequence[np.ndarray],
    offsets_s: Sequence[float],
    start_s: float,
    end_s: float,
) -> FleetVisits:
    """Every visit completion in [start_s, end_s] of ferries flying since -∞:
    (ferry, node, time) arrays sorted by time, then node."""
    ferries, nodes, times = [], [], []
    for f, (route, leg) in enumerate(zip(idx, legs, strict=True)):
        lap = float(leg.sum())
        within = offsets_s[f] + np.concatenate(([0.0], np.cumsum(leg)[:-1]))
        m_lo = math.floor((start_s - offsets_s[f]) / lap) - 1
        m_hi = math.ceil((end_s - offsets_s[f]) / lap) + 1
        laps = np.arange(m_lo, m_hi + 1, dtype=float)[:, None] * lap
        t = (within[None, :] + laps).ravel()
        v = np.tile(np.asarray(route, dtype=np.intp), len(laps))
        keep = (t >= start_s) & (t <= end_s)
        times.append(t[keep])
        nodes.append(v[keep])
        ferries.append(np.full(int(keep.sum()), f, dtype=np.intp))
    t_all, v_all, f_all = np.concatenate(times), np.concatenate(nodes), np.concatenate(ferries)
    order = np.lexsort((v_all, t_all))
    return f_all[order], v_all[order], t_all[order]


def _groups(nodes: np.ndarray, times: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of the sorted visits that are one exchange (same node, same time).

    Visits of one node within SIMULTANEOUS_S are merged; sorted by (time, node), a run
    of such visits may be interleaved with other nodes' visits at the same instant, so
    runs are collected per node."""
    out: list[tuple[int, int]] = []
    k = 0
    m = len(times)
    while k < m:
        stop = k + 1
        while stop < m and times[stop] - times[k] <= SIMULTANEOUS_S:
            stop += 1
        if stop == k + 1:
            out.append((k, stop))
        else:  # several visits at one instant: group them by node (sorted by node already)
            s = k
            for p in range(k + 1, stop + 1):
                if p == stop or nodes[p] != nodes[s]:
                    out.append((s, p))
                    s = p
        k = stop
    return out


def unreachable_pairs(scenario: Scenario, idx: Sequence[Sequence[int]]) -> list[tuple[int, int]]:
    """Pairs (i, j) with traffic that no chain of routes sharing nodes joins."""
    n = scenario.n
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for route in idx:
        for v in route[1:]:
            parent[find(v)] = find(route[0])
    lam = scenario.rate_matrix
    return [
        (i, j)
        for i in range(n)
        for j in range(n)
        if i != j and lam[i, j] > 0 and find(i) != find(j)
    ]


def check_connected(scenario: Scenario, plan: FleetPlan) -> None:
    """FleetError naming a pair of nodes whose traffic has no journey (the routes of the
    plan fall apart into groups that share no node)."""
    bad = unreachable_pairs(scenario, plan.indices(scenario))
    if bad:
        i, j = bad[0]
        ids = scenario.ids
        raise FleetError(
            f"fleet plan: no chain of routes sharing a node joins {ids[i]} and {ids[j]} "
            f"({len(bad)} pairs with traffic have no journey)"
        )


def earliest_arrivals(
    n_nodes: int, k: int, ferries: np.ndarray, nodes: np.ndarray, times: np.ndarray
) -> np.ndarray:
    """EA[p, j]: the earliest completion of a visit of j reachable by a message at node
    ``nodes[p]`` at ``times[p]`` (it may board any ferry there at that instant); inf when
    none on the timeline. One backward sweep; rows of one exchange share their value."""
    node_ea = np.full((n_nodes, n_nodes), np.inf)
    ferry_ea = np.full((k, n_nodes), np.inf)
    out = np.empty((len(times), n_nodes))
    for start, stop in reversed(_groups(nodes, times)):
        v = int(nodes[start])
        fs = ferries[start:stop]
        comb = np.minimum(node_ea[v], ferry_ea[fs].min(axis=0))
        comb[v] = times[start]
        node_ea[v] = comb
        ferry_ea[fs] = comb
        out[start:stop] = comb
    return out


def fleet_ad(
    scenario: Scenario,
    plan: FleetPlan,
    *,
    leg_durations_s: Sequence[Sequence[float]] | None = None,
    horizon_laps: int = 400,
    flight: FlightModel | None = None,
) -> FleetAD:
    """Steady-state AD of the fleet plan under earliest-arrival routing (module docstring).

    ``leg_durations_s[f][k]``: leg k of route f, given (default: route f's legs under
    ``flight`` (default constant) at ferry f's speed, :func:`plan_legs_s`). Periodic
    schedules (equal laps, or laps that divide the longest: :func:`commensurate`) are exact
    over one period; otherwise the window is ``horizon_laps`` of the longest lap.
    """
    idx = plan.indices(scenario)
    legs = (
        [np.asarray(leg_durations_s[f], dtype=float) for f in range(len(idx))]
        if leg_durations_s is not None
        else plan_legs_s(scenario, plan, flight_or_constant(scenario, flight))
    )
    return timelines_ad(scenario, idx, legs, plan.offsets_s, horizon_laps=horizon_laps)


def timelines_ad(
    scenario: Scenario,
    idx: Sequence[Sequence[int]],
    legs: Sequence[np.ndarray],
    offsets_s: Sequence[float],
    *,
    horizon_laps: int = 400,
) -> FleetAD:
    """The referee of :func:`fleet_ad` on K periodic visit timelines: ferry f visits
    ``idx[f][k]`` (node indices, repeats allowed: several laps, sorties with the time on
    the ground in a leg), leg k lasting ``legs[f][k]``, its visit 0 completing at
    ``offsets_s[f]`` (mod its period ``sum(legs[f])``)."""
    n, k = scenario.n, len(idx)
    lam = scenario.rate_matrix
    laps = [float(leg.sum()) for leg in legs]
    if unreachable_pairs(scenario, idx):
        nan = np.full((n, n), np.nan)
        return FleetAD(math.inf, False, 0.0, math.inf, nan)
    l_max = max(laps)
    periodic = all(abs(lap - laps[0]) <= PERIODIC_RTOL * laps[0] for lap in laps)
    window = laps[0] if periodic else horizon_laps * l_max
    if not periodic and commensurate(laps):  # every lap divides the longest: period l_max
        periodic, window = True, l_max
    w0, w1 = 0.0, window
    # journeys need at most one lap of each ferry on a chain of K ferries after leaving
    tail = (k + 1) * l_max + l_max
    ferries, nodes, times = fleet_timeline(idx, legs, offsets_s, -2 * l_max, w1 + tail)
    ea = earliest_arrivals(n, k, ferries, nodes, times)
    # one pick-up per exchange: the first row of each (node, instant) group
    firsts = np.array([s for s, _ in _groups(nodes, times)], dtype=np.intp)
    total = float(lam.sum())

    def window_sums(lo: float, hi: float) -> np.ndarray:
        """Σ over visits T of i of ∫_{(T', T] ∩ [lo, hi]} (EA_j(i, T) − t) dt, per (i, j)."""
        acc = np.zeros((n, n))
        for v in range(n):
            rows = firsts[nodes[firsts] == v]
            t = times[rows]
            a = np.maximum(np.concatenate(([-np.inf], t[:-1])), lo)
            b = np.minimum(t, hi)
            use = b > a
            # ∫_a^b (EA_j − t) dt = (b − a)(EA_j − (a + b)/2)
            mids = ((a + b) / 2)[use, None]
            acc[v] = ((b - a)[use, None] * (ea[rows[use]] - mids)).sum(axis=0)
        return np.where(lam > 0, acc, 0.0)

    sums = window_sums(w0, w1)
    per_pair = np.where(lam > 0, sums / window, np.nan)
    ad = float((lam * sums).sum() / (total * window))
    spread = 0.0
    if not periodic:
        mid = (w0 + w1) / 2
        h = [
            float((lam * window_sums(lo, hi)).sum()) / (total * window / 2)
            for lo, hi in ((w0, mid), (mid, w1))
        ]
        spread = abs(h[0] - h[1])
    return FleetAD(ad, periodic, window, spread, per_pair)


def fleet_lower_bound_s(scenario: Scenario, k: int) -> float:
    """LB_K = Σ λ_ij t_ij / F + (Σ_i √(w_i m_i))² / (2K) (module docstring): no fleet of
    K ferries delivers a lower steady-state AD."""
    if k < 1:
        raise FleetError(f"a fleet needs at least 1 ferry, got {k}")
    lam = scenario.rate_matrix
    legs = np.asarray(scenario.leg_time_s, dtype=float)
    total = float(lam.sum())
    ride = float((lam * legs).sum() / total)
    w = lam.sum(axis=1) / total
    off = legs + np.diag(np.full(scenario.n, np.inf))
    m = off.min(axis=0)  # shortest leg into each node
    wait = float(np.sqrt(w * m).sum()) ** 2 / (2 * k)
    return ride + wait


@dataclass(frozen=True)
class FleetSimResult:
    """Event-simulated AD of a fleet plan."""

    ad_s: float
    ci95_s: float
    messages: int
    delivered: int
    ferry_ad_s: tuple[float, ...] = ()
    """Per ferry: the mean delay of the messages it delivered (nan: it delivered none)."""
    ferry_delivered: tuple[int, ...] = ()
    """Per ferry: how many messages it delivered (the ferry aboard at the first reached visit
    of the destination; the lowest-numbered one when several are)."""
    share: float = 1.0
    """Share of the traffic the replay simulated (< 1: every flow thinned alike to the
    message budget, :func:`replay_fleet`)."""
    exact: bool = False
    """True (:func:`fleet_figures`): ``ad_s``, ``ferry_ad_s`` and :attr:`delivery_ratio` are
    the closed form over the visits (:func:`fleet_timeline_ad`); ``sim_ad_s``, ``ci95_s``,
    ``messages`` and the delivered counts are the sampled replay's."""
    sim_ad_s: float = math.nan
    """With ``exact``: the replay's sample mean (its CI is ``ci95_s``); else ``ad_s`` is it."""
    exact_delivery_ratio: float = math.nan
    """With ``exact``: the expected share of the window's messages the timeline delivers."""

    @property
    def delivery_ratio(self) -> float:
        """Delivered / generated (exact with ``exact``, else the replay's)."""
        if self.exact:
            return self.exact_delivery_ratio
        return self.delivered / self.messages if self.messages else math.nan


def simulate_fleet_ad(
    scenario: Scenario,
    plan: FleetPlan,
    *,
    laps: int = 200,
    seed: int = 0,
    leg_durations_s: Sequence[Sequence[float]] | None = None,
    batches: int = 30,
    flight: FlightModel | None = None,
) -> FleetSimResult:
    """Seeded Poisson messages over ``laps`` longest laps, each routed by a forward scan
    (legs as in :func:`fleet_ad`).

    Independent of :func:`fleet_ad`'s backward sweep: for each visit that picks up
    messages, the journeys are found forward in time (label setting: a node store or
    ferry is *reached* once a reached state meets it at a visit), and each message's
    delay is the first reached visit of its destination minus its generation time.
    """
    idx = plan.indices(scenario)
    legs = (
        [np.asarray(leg_durations_s[f], dtype=float) for f in range(len(idx))]
        if leg_durations_s is not None
        else plan_legs_s(scenario, plan, flight_or_constant(scenario, flight))
    )
    l_max = max(float(leg.sum()) for leg in legs)
    w1 = laps * l_max
    tail = (plan.k + 2) * l_max
    visits = fleet_timeline(idx, legs, plan.offsets_s, -2 * l_max, w1 + tail)
    rng = np.random.default_rng(seed)
    return replay_fleet(
        visits, scenario.rate_matrix, start_s=0.0, end_s=w1, rng=rng, batches=batches
    )


def replay_fleet(
    visits: FleetVisits,
    rates: np.ndarray,
    *,
    start_s: float,
    end_s: float,
    rng: np.random.Generator,
    batches: int = 30,
    k: int | None = None,
    max_messages: int | None = limits.SIM_MESSAGE_BUDGET,
) -> FleetSimResult:
    """Replay seeded Poisson traffic generated over [start_s, end_s] on a fleet's visit
    timeline (ferry, node, time: any order), each message on its earliest-arrival
    journey (a forward label scan from the visit that picks it up). Messages with no
    journey on the timeline count as undelivered. The same ``rng`` state gives the
    same messages on any timeline (draws do not depend on it): planned vs flown.
    ``k`` ferries are reported per ferry (default: the highest ferry number + 1).

    Bounded: at most ``max_messages`` are expected (beyond, every flow is thinned to the same
    ``share``, a thinned Poisson process being Poisson: the same mean, a wider CI). The
    messages are drawn pair by pair (the draw order of every seeded figure) and looked up
    in one forward scan per exchange that picks some up (no loop per message). The exact
    figures need no messages: :func:`fleet_timeline_ad`."""
    ferries, nodes, times = visits
    order = np.lexsort((nodes, times))
    ferries, nodes, times = ferries[order], nodes[order], times[order]
    n = rates.shape[0]
    groups = _groups(nodes, times)
    g_node = np.array([nodes[s] for s, _ in groups], dtype=np.intp)
    g_time = np.array([times[s] for s, _ in groups])
    g_ferries = [set(int(f) for f in ferries[s:e]) for s, e in groups]
    n_ferries = k if k is not None else (int(ferries.max()) + 1 if len(ferries) else 0)
    span = end_s - start_s
    share = sample_share(float(np.sum(rates)) - float(np.trace(rates)), span, max_messages)
    gen_all, delay_all, by_all = [], [], []
    generated = 0
    for i in range(n):
        own = np.flatnonzero(g_node == i)
        src_t: list[np.ndarray] = []
        src_j: list[np.ndarray] = []
        for j in range(n):
            if i == j or rates[i, j] <= 0:
                continue
            count = int(rng.poisson(rates[i, j] * share * span))
            generated += count
            src_t.append(rng.uniform(start_s, end_s, size=count))
            src_j.append(np.full(count, j, dtype=np.intp))
        if not src_t:
            continue
        gen = np.concatenate(src_t)
        dst = np.concatenate(src_j)
        pos = np.searchsorted(g_time[own], gen - SIMULTANEOUS_S / 2, side="left")
        picked = pos < len(own)
        gen, dst, pos = gen[picked], dst[picked], pos[picked]
        if not len(gen):
            continue
        need, back = np.unique(pos, return_inverse=True)
        scans = [_forward(int(own[p]), n, g_node, g_time, g_ferries) for p in need]
        arrive = np.stack([a for a, _ in scans])[back, dst]
        by = np.stack([b for _, b in scans])[back, dst]
        ok = np.isfinite(arrive)
        gen_all.append(gen[ok])
        delay_all.append(arrive[ok] - gen[ok])
        by_all.append(by[ok])
    gen_t = np.concatenate(gen_all) if gen_all else np.zeros(0)
    delays = np.concatenate(delay_all) if delay_all else np.zeros(0)
    by_t = np.concatenate(by_all) if by_all else np.zeros(0, dtype=np.intp)
    return _replay_result(
        gen_t, delays, by_t, (start_s, span, batches), n_ferries, generated, share
    )


def _replay_result(
    gen_t: np.ndarray,
    delays: np.ndarray,
    by_t: np.ndarray,
    window: tuple[float, float, int],
    n_ferries: int,
    generated: int,
    share: float,
) -> FleetSimResult:
    """The replay's figures from its delivered messages (generation time, delay, the ferry
    that delivered): the CI over ``batches`` batches of the window (start, span, batches)
    by generation time."""
    start_s, span, batches = window
    per_n = tuple(int((by_t == f).sum()) for f in range(n_ferries))
    per_ad = tuple(
        float(delays[by_t == f].mean()) if per_n[f] else math.nan for f in range(n_ferries)
    )
    if len(delays) == 0:
        return FleetSimResult(math.nan, math.nan, generated, 0, per_ad, per_n, share)
    slot = np.minimum(((gen_t - start_s) / span * batches).astype(int), batches - 1)
    counts = np.bincount(slot, minlength=batches)
    means = np.bincount(slot, weights=delays, minlength=batches)[counts > 0] / counts[counts > 0]
    ci = (
        t975(len(means) - 1) * float(means.std(ddof=1)) / math.sqrt(len(means))
        if len(means) > 1
        else math.inf
    )
    return FleetSimResult(float(delays.mean()), ci, generated, len(delays), per_ad, per_n, share)


@dataclass(frozen=True)
class FleetTimelineAD:
    """The exact expected figures of Poisson traffic on a finite fleet timeline
    (:func:`fleet_timeline_ad`)."""

    ad_s: float
    """Expected delay of the messages the timeline delivers (s); nan when none can be."""
    delivery_ratio: float
    """Expected share of the window's messages that the timeline delivers."""
    ferry_ad_s: tuple[float, ...]
    """Per ferry: expected delay of the messages it delivers (nan: none)."""
    ferry_share: tuple[float, ...]
    """Per ferry: expected share of the delivered messages it delivers."""


def earliest_arrivals_by(
    n_nodes: int, k: int, ferries: np.ndarray, nodes: np.ndarray, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`earliest_arrivals` per exchange, with the ferry that delivers: (first row of each
    exchange, EA[g, j], BY[g, j]) for a message at exchange g's node at its instant. BY is the
    lowest-numbered ferry that ends an earliest journey to j (-1 at the source or with no
    journey), the ferry :func:`replay_fleet`'s forward scan names. One backward sweep over
    the (sorted) visits; journeys compare by (arrival, deliverer)."""
    groups = _groups(nodes, times)
    node_ea = np.full((n_nodes, n_nodes), np.inf)
    node_by = np.full((n_nodes, n_nodes), -1, dtype=np.intp)
    ferry_ea = np.full((k, n_nodes), np.inf)
    ferry_by = np.full((k, n_nodes), -1, dtype=np.intp)
    ea = np.empty((len(groups), n_nodes))
    by = np.empty((len(groups), n_nodes), dtype=np.intp)
    big = np.iinfo(np.intp).max
    for g in range(len(groups) - 1, -1, -1):
        start, stop = groups[g]
        v = int(nodes[start])
        fs = np.unique(ferries[start:stop])
        cand_ea = np.vstack([node_ea[v][None, :], ferry_ea[fs]])
        cand_by = np.vstack([node_by[v][None, :], ferry_by[fs]])
        comb = cand_ea.min(axis=0)
        comb_by = np.where(cand_ea == comb, np.where(cand_by < 0, big, cand_by), big).min(axis=0)
        comb_by = np.where(comb_by == big, -1, comb_by)
        comb[v] = times[start]
        comb_by[v] = -1
        node_ea[v], node_by[v] = comb, comb_by
        ferry_ea[fs] = comb
        ferry_by[fs] = comb_by
        ferry_by[fs, v] = fs  # each ferry here delivers what it carries for v itself
        ea[g], by[g] = comb, comb_by
    firsts = np.array([s for s, _ in groups], dtype=np.intp)
    return firsts, ea, by


def fleet_timeline_ad(
    ferries: np.ndarray,
    nodes: np.ndarray,
    times: np.ndarray,
    rates: np.ndarray,
    *,
    start_s: float,
    end_s: float,
    k: int | None = None,
) -> FleetTimelineAD:
    """The closed form of the module docstring over a *finite* fleet timeline (ferry, node,
    time: any order), planned or flown: what :func:`replay_fleet` estimates, exactly and
    without messages. An i→j message generated in the gap (T', T] between two exchanges at
    i is picked up at T and arrives at EA_j(i, T) (none on the timeline: undelivered);
    over [a, b] = (T', T] ∩ [start_s, end_s] its flow generates λ_ij (b − a) messages whose
    delays sum to λ_ij (b − a)(EA − (a + b)/2)::

        AD = Σ_ij λ_ij Σ_T (b − a)(EA_j(i, T) − (a + b)/2) / Σ_ij λ_ij Σ_T (b − a)

    over the delivered gaps; per ferry, the same sums over the (T, j) it delivers
    (:func:`earliest_arrivals_by`). Cost O(exchanges · N), no messages."""
    order = np.lexsort((nodes, times))
    ferries, nodes, times = ferries[order], nodes[order], times[order]
    n = rates.shape[0]
    n_ferries = k if k is not None else (int(ferries.max()) + 1 if len(ferries) else 0)
    lam = np.array(rates, dtype=float)
    np.fill_diagonal(lam, 0.0)
    lo, hi = float(start_s), float(end_s)
    generated = float(lam.sum()) * (hi - lo)
    if len(times) == 0:
        nan = (math.nan,) * n_ferries
        return FleetTimelineAD(math.nan, 0.0 if generated > 0 else math.nan, nan, nan)
    firsts, ea, by = earliest_arrivals_by(n, max(n_ferries, 1), ferries, nodes, times)
    g_node = nodes[firsts]
    g_time = times[firsts]
    num = np.zeros(n_ferries + 1)  # per deliverer (index n_ferries: none, unused)
    den = np.zeros(n_ferries + 1)
    for i in np.flatnonzero(lam.sum(axis=1) > 0):
        rows = np.flatnonzero(g_node == i)
        t = g_time[rows]
        a = np.maximum(np.concatenate(([-np.inf], t[:-1])), lo)
        b = np.minimum(t, hi)
        use = b > a
        if not use.any():
            continue
        rows, a, b = rows[use], a[use], b[use]
        w = (b - a)[:, None] * lam[i][None, :]  # messages generated per (gap, j)
        arr = ea[rows]
        ok = np.isfinite(arr) & (w > 0)
        d = np.where(ok, arr - ((a + b) / 2)[:, None], 0.0)
        who = np.where(ok & (by[rows] >= 0), by[rows], n_ferries)
        num += np.bincount(who[ok], weights=(w * d)[ok], minlength=n_ferries + 1)
        den += np.bincount(who[ok], weights=w[ok], minlength=n_ferries + 1)
    total_den = float(den.sum())
    ratio = total_den / generated if generated > 0 else math.nan
    per_ad = tuple(float(num[f] / den[f]) if den[f] > 0 else math.nan for f in range(n_ferries))
    per_share = tuple(float(den[f] / total_den) if total_den > 0 else math.nan
                      for f in range(n_ferries))  # fmt: skip
    ad = float(num.sum() / total_den) if total_den > 0 else math.nan
    return FleetTimelineAD(ad, ratio, per_ad, per_share)


def fleet_figures(
    visits: FleetVisits,
    rates: np.ndarray,
    *,
    start_s: float,
    end_s: float,
    rng: np.random.Generator,
    k: int | None = None,
    batches: int = 30,
    max_messages: int | None = limits.SIM_MESSAGE_BUDGET,
) -> FleetSimResult:
    """A fleet timeline's figures, planned or flown: the AD, per-ferry AD and delivery ratio
    exact (:func:`fleet_timeline_ad`), the CI and the message counts from the bounded,
    seeded replay (:func:`replay_fleet`, whose sample mean is kept in ``sim_ad_s``)."""
    exact = fleet_timeline_ad(*visits, rates, start_s=start_s, end_s=end_s, k=k)
    sim = replay_fleet(
        visits,
        rates,
        start_s=start_s,
        end_s=end_s,
        rng=rng,
        batches=batches,
        k=k,
        max_messages=max_messages,
    )
    return replace(
        sim, ad_s=exact.ad_s, ferry_ad_s=exact.ferry_ad_s, exact=True, sim_ad_s=sim.ad_s,
        exact_delivery_ratio=exact.delivery_ratio,
    )  # fmt: skip


def _forward(
    g0: int, n: int, g_node: np.ndarray, g_time: np.ndarray, g_ferries: list[set[int]]
) -> tuple[np.ndarray, np.ndarray]:
    """Earliest arrival at every node of a message at node ``g_node[g0]`` from exchange g0,
    and the ferry that delivers there (-1 at the source)."""
    arrive = np.full(n, np.inf)
    by = np.full(n, -1, dtype=np.intp)
    at_nodes = {int(g_node[g0])}
    aboard: set[int] = set()
    left = n - 1
    for g in range(g0, len(g_node)):
        v = int(g_node[g])
        fs = g_ferries[g]
        carriers = aboard & fs
        if v in at_nodes or carriers:
            if v not in at_nodes:
                at_nodes.add(v)
                if math.isinf(arrive[v]):
                    arrive[v] = g_time[g]
                    by[v] = min(carriers)
                    left -= 1
            aboard |= fs
            if left == 0:
                break
    arrive[int(g_node[g0])] = g_time[g0]
    by[int(g_node[g0])] = -1
    return arrive, by


__all__ = [
    "FleetAD",
    "FleetError",
    "FleetPlan",
    "FleetSimResult",
    "FleetTimelineAD",
    "at_speed",
    "check_connected",
    "commensurate",
    "earliest_arrivals",
    "earliest_arrivals_by",
    "fleet_ad",
    "fleet_figures",
    "fleet_lower_bound_s",
    "fleet_timeline",
    "fleet_timeline_ad",
    "plan_legs_s",
    "replay_fleet",
    "simulate_fleet_ad",
    "timelines_ad",
]
