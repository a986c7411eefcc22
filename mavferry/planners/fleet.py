"""Planners for a fleet of K ferries (issue 17), scored by :mod:`mavferry.dtn.fleet`.

- :func:`shared_route`: one route flown by all K, evenly spaced in time (ferry f
  starts ``f L / K`` after ferry 0): the single-ferry best cycle (``shared``) or
  the shortest tour (``shared-tsp``). The wait at a node falls as 1/K; the ride
  does not. :func:`shared_search` (``shared-K``) descends on the fleet referee
  itself from the one-ferry best and the tour: the cycle K ferries fly best.
- :func:`partition`: the nodes split into K geographic groups (k-medoids on leg
  time), joined by exchange nodes: a node of one group that the ferries of other
  groups visit too. Topologies tried: a *hub* (one central node every ferry
  visits) and a *tree* (the minimum spanning tree of the groups, each edge an
  exchange at the closest pair of nodes, owned by either side). Each ferry flies
  the best cycle of its group's nodes and exchange nodes for the traffic it
  carries there (its group's own traffic plus the traffic that enters or leaves
  through each exchange); the topology with the lowest fleet AD wins.

Every strategy is a :class:`mavferry.dtn.fleet.FleetPlan`; :func:`compare_fleet`
scores them side by side against the K-ferry lower bound.
"""

from __future__ import annotations

import itertools
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.fleet import (
    FleetError,
    FleetPlan,
    at_speed,
    check_connected,
    commensurate,
    fleet_ad,
    fleet_lower_bound_s,
    plan_legs_s,
    simulate_fleet_ad,
)
from mavferry.dtn.metrics import analytic_ad
from mavferry.planners.baselines import best_cycle, tsp
from mavferry.planners.compare import sim_laps_within_budget
from mavferry.timing.flight import FlightModel, flight_or_constant
from mavferry.timing.search import best_cycle_under, descend


def check_fleet_size(scenario: Scenario, k: int) -> None:
    """FleetError unless 1 ≤ K ≤ N."""
    if k < 1:
        raise FleetError(f"--uavs {k}: a fleet needs at least 1 ferry")
    if k > scenario.n:
        raise FleetError(
            f"--uavs {k}: more ferries than the {scenario.n} nodes of scenario {scenario.name!r}"
        )


def fleet_count(scenario: Scenario, uavs: int | None) -> int:
    """K of a command: ``--uavs`` (``uavs``), else the scenario's ``[fleet] uavs``; FleetError
    unless 1 ≤ K ≤ N. Whether K = 1 takes the single-ferry path is the command's call."""
    k = scenario.uavs if uavs is None else uavs
    check_fleet_size(scenario, k)
    return k


def even_offsets(
    route: Route,
    scenario: Scenario,
    k: int,
    flight: FlightModel | None = None,
) -> tuple[float, ...]:
    """Ferry f starts f·L/K after ferry 0 on a route of lap L (under ``flight``)."""
    lap = flight_or_constant(scenario, flight).lap_s(scenario, route)
    return tuple(f * lap / k for f in range(k))


def shared_route(
    scenario: Scenario,
    k: int,
    route: Route | None = None,
    *,
    strategy: str = "shared",
    flight: FlightModel | None = None,
) -> FleetPlan:
    """K ferries on one route (default: the single-ferry best cycle), even offsets of the
    lap under ``flight``."""
    check_fleet_size(scenario, k)
    r = best_cycle(scenario) if route is None else route
    r.validate(scenario)
    return FleetPlan((r,) * k, even_offsets(r, scenario, k, flight), strategy)


def shared_search(
    scenario: Scenario,
    k: int,
    *,
    seed: int = 0,
    best: Route | None = None,
    max_evals: int = 3_000,
    flight: FlightModel | None = None,
) -> Route:
    """The cycle that K ferries at even offsets fly best: steepest descent on the fleet
    referee's AD (:func:`mavferry.timing.search.descend`: insert / remove / replace a
    visit, reverse a segment) from the one-ferry best cycle and the TSP tour. With K
    ferries the wait shrinks and hand-overs shorten rides, so the optimum moves.
    At most ``max_evals`` referee calls (past them every new candidate scores inf and
    the descent stops where it is): deterministic, and bounded on 20 nodes."""
    n = scenario.n
    evals = 0

    def cost(idx: list[int]) -> float:
        nonlocal evals
        evals += 1
        if evals > max_evals:
            return math.inf
        r = Route.from_indices(scenario, idx)
        plan = FleetPlan((r,) * k, even_offsets(r, scenario, k, flight))
        return fleet_ad(scenario, plan, flight=flight).ad_s

    starts = [
        r.validate(scenario) for r in (best or best_cycle(scenario, seed=seed), tsp(scenario))
    ]
    results = [descend(cost, s, n, 2 * n + 2) for s in starts]
    return Route.from_indices(scenario, min(results)[1]).canonical()


# --------------------------------------------------------------------------- period lock

#: The most a route is slowed to lock its lap to the fleet's period (fraction of its speed).
MAX_SLOWDOWN = 0.15
#: A phase of a hand-over plan is scored by its worst AD within this many seconds.
PHASE_MARGIN_S = 2.0


def lock_periods(
    scenario: Scenario,
    plan: FleetPlan,
    *,
    flight: FlightModel | None = None,
    max_slowdown: float = MAX_SLOWDOWN,
) -> FleetPlan:
    """``plan`` with each route's cruise speed lowered so that every lap divides one common
    period P: the hand-overs of K routes then recur at the same phase every period,
    instead of drifting through every phase (and the referee is exact over one period).

    P = max_f m_f L_f, with L_f route f's lap at the scenario's speed and
    m_f = max(1, round(L_max / L_f)) the laps it flies per period; route f is slowed to
    lap exactly P / m_f (bisection on its lap under ``flight``: a multicopter lap is
    not d/v). Why a speed and not a hold at the exchange node: ArduCopter truncates holds
    to whole seconds, and under ``multicopter`` a hold turns the corner into a stop and a
    restart (seconds more); a DO_CHANGE_SPEED value is a float. Laps already commensurate
    (one shared route, or 41.2 / 82.5 s) are left as they are. FleetError when a route would
    have to slow by more than ``max_slowdown``."""
    v0 = scenario.uav.speed_m_s
    # the speed flown: under multicopter a command above the cap flies at the cap, so the
    # slowdown is measured from there
    model = flight_or_constant(scenario, flight)
    v_top = v0 if model.kinematics == "constant" else min(v0, model.profile.cap_m_s)
    idx = plan.indices(scenario)

    def lap_at(f: int, v: float) -> float:
        return model.lap_s(at_speed(scenario, v), idx[f])

    laps = [lap_at(f, v0) for f in range(plan.k)]
    if commensurate(laps):
        return plan
    top = max(laps)
    mult = [max(1, round(top / lap)) for lap in laps]
    period = max(m * lap for m, lap in zip(mult, laps, strict=True))
    speeds = []
    for f, (m, lap) in enumerate(zip(mult, laps, strict=True)):
        target = period / m
        if target <= lap * (1 + 1e-12):
            speeds.append(v0)
            continue
        lo, hi = v_top * (1 - max_slowdown), v_top  # lap(lo) must reach the target
        if lap_at(f, lo) < target:
            raise FleetError(
                f"fleet plan: route {f + 1} ({','.join(plan.routes[f].nodes)}, lap {lap:.1f} s) "
                f"cannot be slowed to a lap of {target:.1f} s (the period {period:.1f} s / {m}) "
                f"within {100 * max_slowdown:g} % of its speed"
            )
        for _ in range(200):
            mid = (lo + hi) / 2
            if lap_at(f, mid) > target:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-13 * v_top:
                break
        speeds.append(hi)
    return replace(plan, speeds_m_s=tuple(speeds))


def best_offsets(
    scenario: Scenario,
    plan: FleetPlan,
    *,
    flight: FlightModel | None = None,
    steps: int = 48,
    passes: int = 2,
    margin_s: float = PHASE_MARGIN_S,
) -> FleetPlan:
    """The phases of a periodic plan of K routes: ferry 1 stays at its offset, each other
    ferry's offset is chosen on a grid of ``steps`` points of its lap, one ferry at a
    time, ``passes`` times (the phase of a hand-over plan decides how long a message
    waits at the exchange node). A phase is scored by the worst fleet AD within
    ±``margin_s`` of it: the referee's visits are instants, so the best phase on its own
    is often two ferries at the exchange node at the same instant, where the AD jumps
    (a hand-over both ways there, one way a millisecond off); a flight is never that
    exact. Plans that are not periodic, or one shared route (even offsets are its
    design), are returned as they are."""
    if plan.k == 1 or len(set(plan.routes)) == 1:
        return plan
    kw: dict[str, Any] = {"flight": flight}
    if not fleet_ad(scenario, plan, **kw).periodic:
        return plan
    laps = [
        float(x.sum()) for x in plan_legs_s(scenario, plan, flight_or_constant(scenario, flight))
    ]

    def robust(offsets: list[float], f: int) -> float:
        worst = -math.inf
        for d in (-margin_s, 0.0, margin_s):
            trial = offsets.copy()
            trial[f] += d
            ad = fleet_ad(scenario, replace(plan, offsets_s=tuple(trial)), **kw).ad_s
            worst = max(worst, ad)
        return worst

    offsets = list(plan.offsets_s)
    best = max(robust(offsets, f) for f in range(1, plan.k))
    for _ in range(passes):
        for f in range(1, plan.k):
            for q in range(steps):
                trial = offsets.copy()
                trial[f] = q * laps[f] / steps
                ad = robust(trial, f)
                if ad < best - 1e-9:
                    best, offsets = ad, trial
    return replace(plan, offsets_s=tuple(offsets))


def locked(
    scenario: Scenario,
    plan: FleetPlan,
    *,
    flight: FlightModel | None = None,
) -> FleetPlan:
    """A plan of K different routes with its laps locked to one period
    (:func:`lock_periods`) and its phases chosen (:func:`best_offsets`); ' locked' is
    added to the strategy when either changed. One shared route is returned as is."""
    if plan.k == 1 or len(set(plan.routes)) == 1:
        return plan
    out = lock_periods(scenario, plan, flight=flight)
    out = best_offsets(scenario, out, flight=flight)
    return replace(out, strategy=out.strategy + " locked") if out != plan else out


# --------------------------------------------------------------------------- partition


def k_medoids(legs: np.ndarray, k: int) -> list[list[int]]:
    """K groups of node indices: k-medoids (Voronoi iteration) from every node as the
    first seed with farthest-point seeding for the rest; the lowest total distance to
    the medoids wins. Deterministic; groups sorted by their smallest node."""
    n = legs.shape[0]
    d = (legs + legs.T) / 2
    best: tuple[float, list[int]] | None = None
    for first in range(n):
        med = [first]
        while len(med) < k:
            far = d[:, med].min(axis=1)
            far[med] = -1.0
            med.append(int(np.argmax(far)))
        for _ in range(50):
            assign = np.argmin(d[:, med], axis=1)
            new = []
            for c in range(k):
                members = np.flatnonzero(assign == c)
                new.append(int(members[np.argmin(d[np.ix_(members, members)].sum(axis=0))]))
            if new == med:
                break
            med = new
        cost = float(d[:, med].min(axis=1).sum())
        if best is None or cost < best[0] - 1e-9:
            best = (cost, med)
    assert best is not None
    assign = np.argmin(d[:, best[1]], axis=1)
    groups = [sorted(int(v) for v in np.flatnonzero(assign == c)) for c in range(k)]
    return sorted(groups)


@dataclass(frozen=True)
class Topology:
    """How the groups meet: ``exchanges[x]`` = the groups whose ferries visit node x
    besides its own group."""

    name: str
    exchanges: tuple[tuple[int, frozenset[int]], ...]


def _topologies(legs: np.ndarray, groups: list[list[int]]) -> list[Topology]:
    k = len(groups)
    if k == 1:
        return [Topology("single", ())]
    owner = {v: c for c, g in enumerate(groups) for v in g}
    out: list[Topology] = []
    # hub: the two nodes with the least total leg time to the other groups' nodes
    central = sorted(
        owner,
        key=lambda v: sum(
            min(legs[v, u] for u in g) for c, g in enumerate(groups) if c != owner[v]
        ),
    )
    for h in central[:2]:
        others = frozenset(c for c in range(k) if c != owner[h])
        out.append(Topology(f"hub {h}", ((h, others),)))

    # tree: Prim's MST of the groups on the closest pair between them
    def closest(a: int, b: int) -> tuple[float, int, int]:
        return min((float(legs[u, w]), u, w) for u in groups[a] for w in groups[b])

    in_tree, edges = {0}, []
    while len(in_tree) < k:
        _, a, b = min(
            (closest(a, b)[0], a, b) for a in in_tree for b in range(k) if b not in in_tree
        )
        edges.append((a, b))
        in_tree.add(b)
    for sides in itertools.product((0, 1), repeat=len(edges)):
        exch: dict[int, set[int]] = {}
        for (a, b), side in zip(edges, sides, strict=True):
            _, u, w = closest(a, b)
            node, visitor = (u, b) if side == 0 else (w, a)
            exch.setdefault(node, set()).add(visitor)
        out.append(
            Topology(f"tree {sides}", tuple(sorted((x, frozenset(g)) for x, g in exch.items())))
        )
    return out


def _group_rates(
    scenario: Scenario, groups: list[list[int]], topo: Topology
) -> tuple[list[list[int]], list[np.ndarray]]:
    """Each ferry's node set and the traffic it carries between them (module docstring)."""
    k = len(groups)
    owner = {v: c for c, g in enumerate(groups) for v in g}
    sets = [set(g) for g in groups]
    for x, visitors in topo.exchanges:
        for c in visitors:
            sets[c].add(x)
    # groups meet where they share a node; next hops by BFS on that graph
    meet: dict[tuple[int, int], int] = {}
    for a in range(k):
        for b in range(k):
            common = sorted(sets[a] & sets[b])
            if a != b and common:
                meet[a, b] = common[0]
    hop: dict[tuple[int, int], int] = {}
    for src in range(k):
        prev = {src: src}
        queue = deque([src])
        while queue:
            a = queue.popleft()
            for b in range(k):
                if (a, b) in meet and b not in prev:
                    prev[b] = a
                    queue.append(b)
        for dst in range(k):
            if dst == src:
                continue
            if dst not in prev:
                raise FleetError(f"topology {topo.name}: group {dst} unreachable from {src}")
            step = dst
            while prev[step] != src:
                step = prev[step]
            hop[src, dst] = step
    order = [sorted(s) for s in sets]
    pos = [{v: p for p, v in enumerate(o)} for o in order]
    rates = [np.zeros((len(o), len(o))) for o in order]
    lam = scenario.rate_matrix
    n = scenario.n
    for i in range(n):
        for j in range(n):
            if i == j or lam[i, j] <= 0:
                continue
            a, b = owner[i], owner[j]
            at, c = i, a  # the message is at node `at`, in group c's hands
            while True:
                if j in pos[c]:
                    nxt_node, nxt_group = j, c
                else:
                    g = hop[c, b] if c != b else b
                    nxt_node, nxt_group = meet[c, g], g
                if at != nxt_node:
                    rates[c][pos[c][at], pos[c][nxt_node]] += lam[i, j]
                if nxt_node == j:
                    break
                at, c = nxt_node, nxt_group
    return order, rates


def _sub_scenario(scenario: Scenario, nodes: list[int], rates: np.ndarray, f: int) -> Scenario:
    if rates.sum() <= 0:  # a ferry that carries nothing still has to visit its nodes
        rates = 1.0 - np.eye(len(nodes))
    return replace(
        scenario,
        name=f"{scenario.name}-ferry{f + 1}",
        nodes=tuple(scenario.nodes[v] for v in nodes),
        rates=tuple(tuple(float(x) for x in row) for row in rates),
    )


def partition(
    scenario: Scenario,
    k: int,
    *,
    seed: int = 0,
    flight: FlightModel | None = None,
) -> FleetPlan:
    """K groups by k-medoids, each ferry on its group's best cycle; exchange nodes chosen
    among the hub and tree topologies by fleet AD (module docstring). Under ``multicopter``
    the groups and their cycles are searched on the constant model, the topology is
    chosen by the multicopter fleet AD."""
    check_fleet_size(scenario, k)
    groups = k_medoids(np.asarray(scenario.leg_time_s), k)
    best: tuple[float, FleetPlan] | None = None
    for topo in _topologies(np.asarray(scenario.leg_time_s), groups):
        order, rates = _group_rates(scenario, groups, topo)
        if any(len(nodes) < 2 for nodes in order):
            continue  # a ferry with a single node to visit has no route
        routes = []
        for f, (nodes, r) in enumerate(zip(order, rates, strict=True)):
            sub = _sub_scenario(scenario, nodes, r, f)
            if len(nodes) == 2:
                routes.append(Route(sub.ids))
            else:
                routes.append(
                    Route(best_cycle(sub, seed=seed, exhaustive_limit=2_000, restarts=3).nodes)
                )
        exch = ",".join(scenario.ids[x] for x, _ in topo.exchanges)
        plan = FleetPlan(tuple(routes), (0.0,) * k, f"partition ({topo.name.split()[0]} {exch})")
        ad = fleet_ad(scenario, plan, flight=flight).ad_s
        if best is None or ad < best[0] - 1e-9:
            best = (ad, plan)
    if best is None:
        raise FleetError(f"partition: no topology gives each of the {k} ferries two nodes")
    return best[1]


def _shared_best(
    scenario: Scenario,
    k: int,
    *,
    seed: int = 0,
    best: Route | None = None,
    flight: FlightModel | None = None,
) -> FleetPlan:
    route = best_cycle(scenario, seed=seed) if best is None else best
    if (
        flight is not None and flight.kinematics != "constant"
    ):  # the model's best, from the constant one
        route = best_cycle_under(scenario, flight, starts=[route], seed=seed)
    return shared_route(scenario, k, route, strategy="shared", flight=flight)


def _shared_tsp(
    scenario: Scenario,
    k: int,
    *,
    seed: int = 0,
    best: Route | None = None,
    flight: FlightModel | None = None,
) -> FleetPlan:
    return shared_route(scenario, k, tsp(scenario), strategy="shared-tsp", flight=flight)


def _partition(
    scenario: Scenario,
    k: int,
    *,
    seed: int = 0,
    best: Route | None = None,
    flight: FlightModel | None = None,
) -> FleetPlan:
    if k == 1:  # one group: the single-ferry best cycle
        plan = _shared_best(scenario, 1, seed=seed, best=best, flight=flight)
        return replace(plan, strategy="partition (one group)")
    return partition(scenario, k, seed=seed, flight=flight)


def _shared_k(
    scenario: Scenario,
    k: int,
    *,
    seed: int = 0,
    best: Route | None = None,
    flight: FlightModel | None = None,
) -> FleetPlan:
    kw: dict[str, Any] = {"flight": flight}
    if k == 1:  # one ferry: the single-ferry best cycle is the search's answer
        return replace(_shared_best(scenario, 1, seed=seed, best=best, **kw), strategy="shared-K")
    route = shared_search(scenario, k, seed=seed, best=best, **kw)
    return shared_route(scenario, k, route, strategy="shared-K", **kw)


#: Fleet strategies by name: (scenario, K, seed=, best=the single-ferry best cycle if known,
#: flight=the flight model, None: constant) → FleetPlan.
FLEET_STRATEGIES: dict[str, Callable[..., FleetPlan]] = {
    "shared": _shared_best,
    "shared-tsp": _shared_tsp,
    "shared-K": _shared_k,
    "partition": _partition,
}


def fleet_row(
    scenario: Scenario,
    plan: FleetPlan,
    *,
    single_best_s: float,
    seed: int,
    laps: int,
    plan_s: float = math.nan,
    flight: FlightModel | None = None,
) -> dict[str, Any]:
    """One scored row: ``routes``, ``offsets_s``, ``ad_s``, simulated AD ± CI, ratios to the
    K-ferry lower bound and to the single-ferry best, planning time; every figure under
    ``kinematics`` (the lower bound is the constant model's, which no multicopter leg
    beats: v_eff ≤ v and corners only add time)."""
    kw: dict[str, Any] = {"flight": flight}
    ref = fleet_ad(scenario, plan, **kw)
    legs = plan_legs_s(scenario, plan, flight_or_constant(scenario, flight))
    l_max = max(float(leg.sum()) for leg in legs)
    used = sim_laps_within_budget(scenario.total_rate * l_max, laps)
    sim = simulate_fleet_ad(scenario, plan, laps=used, seed=seed, **kw)
    lb = fleet_lower_bound_s(scenario, plan.k)
    return {
        **plan.to_json(),
        "kinematics": flight_or_constant(scenario, flight).kinematics,
        "uavs": plan.k,
        "ad_s": ref.ad_s,
        "periodic": ref.periodic,
        "spread_s": ref.spread_s,
        "sim_ad_s": sim.ad_s,
        "sim_ci95_s": sim.ci95_s,
        "lower_bound_s": lb,
        "vs_lower_bound": ref.ad_s / lb,
        "vs_single_best": ref.ad_s / single_best_s,
        "plan_s": plan_s,
        "sim_laps": used,
    }


def compare_fleet(
    scenario: Scenario,
    k: int,
    *,
    strategies: Sequence[str] = tuple(FLEET_STRATEGIES),
    seed: int = 0,
    laps: int = 200,
    flight: FlightModel | None = None,
) -> list[dict[str, Any]]:
    """Every strategy's plan for K ferries, scored (:func:`fleet_row`), in ``strategies``
    order. The single-ferry best is the best cycle's analytic AD (under ``multicopter``:
    the best cycle of that model, :func:`mavferry.timing.search.best_cycle_under`);
    ``plan_s`` of the strategies that start from it includes its search."""
    check_fleet_size(scenario, k)
    t0 = time.perf_counter()
    best = best_cycle(scenario, seed=seed)
    best_s = time.perf_counter() - t0
    if flight is None or flight.kinematics == "constant":
        single = analytic_ad(scenario, best)
    else:
        best_kin = best_cycle_under(scenario, flight, starts=[best], seed=seed)
        single = flight.ad(scenario, best_kin)
    kin_kw: dict[str, Any] = {"flight": flight}
    rows = []
    for name in strategies:
        t0 = time.perf_counter()
        plan = FLEET_STRATEGIES[name](scenario, k, seed=seed, best=best, **kin_kw)
        # the shared strategies reuse the best cycle: count its search in their time
        dt = (
            time.perf_counter()
            - t0
            + (
                best_s
                if name in ("shared", "shared-K") or (name == "partition" and k == 1)
                else 0.0
            )
        )
        rows.append(
            fleet_row(scenario, plan, single_best_s=single, seed=seed, laps=laps, plan_s=dt,
                      flight=flight)
        )  # fmt: skip
    return rows


__all__ = [
    "FLEET_STRATEGIES",
    "Topology",
    "best_offsets",
    "check_fleet_size",
    "compare_fleet",
    "even_offsets",
    "fleet_row",
    "k_medoids",
    "lock_periods",
    "locked",
    "partition",
    "shared_route",
]


def plan_from_text(
    scenario: Scenario,
    k: int,
    route_text: str,
    *,
    flight: FlightModel | None = None,
) -> FleetPlan:
    """``--route`` for K ferries: one route shared at even offsets (of its lap under
    ``kinematics``), or K routes separated by ';' at offset 0 (hand-overs at shared nodes;
    they must connect every node)."""
    routes = [Route.parse(p) for p in route_text.split(";")]
    for r in routes:
        r.indices(scenario)
    if len(routes) == 1:
        routes[0].validate(scenario)
        offsets = even_offsets(routes[0], scenario, k, flight)
        return FleetPlan((routes[0],) * k, offsets, "shared")
    if len(routes) != k:
        raise MavferryError(f"--route gives {len(routes)} routes for --uavs {k} (one, or {k})")
    plan = FleetPlan(tuple(routes), (0.0,) * k, "given")
    check_connected(scenario, plan)
    return plan


def best_or_given_plan(
    scenario: Scenario,
    k: int,
    route_text: str | None,
    *,
    seed: int = 0,
    flight: FlightModel | None = None,
) -> FleetPlan:
    """The plan ``compile --uavs K`` compiles: :func:`plan_from_text` of ``--route``, else
    the fleet strategy with the lowest AD (both under ``flight``). A plan of K
    different routes is flown :func:`locked` (laps locked to one period, phases chosen):
    the missions then keep the hand-over phase the plan scored. Without ``--route``, a
    strategy whose laps cannot be locked is no candidate; a given one is refused."""
    lock: dict[str, Any] = {"flight": flight}
    if route_text is not None:
        plan = plan_from_text(scenario, k, route_text, flight=flight)
        return locked(scenario, plan, **lock)
    best = best_cycle(scenario, seed=seed)
    kw: dict[str, Any] = {"flight": flight}
    plans, refused = [], []
    for name in FLEET_STRATEGIES:
        try:
            plans.append(
                locked(scenario, FLEET_STRATEGIES[name](scenario, k, seed=seed, best=best, **kw),
                       **lock)
            )  # fmt: skip
        except FleetError as exc:  # laps too far apart to lock: not a candidate
            refused.append(str(exc))
    if not plans:
        raise FleetError("; ".join(refused))
    return min(plans, key=lambda p: fleet_ad(scenario, p, **lock).ad_s)
