"""Score routes side by side: analytic AD, simulated AD with its CI, lap figures.

One row per route, as the ``evaluate``/``baselines``/``train``/``run`` tables and
their JSON show it. A route that misses nodes gets an infinite AD, no simulation
and the list of the nodes it never visits (never a silent score).
"""

from __future__ import annotations

import math
from typing import Any

from mavferry.core import limits
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.metrics import simulate_ad
from mavferry.timing.flight import FlightModel


def route_row(
    scenario: Scenario,
    label: str,
    route: Route,
    *,
    seed: int,
    laps: int,
    flight: FlightModel,
) -> dict[str, Any]:
    """Analytic AD, simulated AD with CI, and lap figures of one route under ``flight``.
    A route that misses nodes: infinite AD, no simulation, ``missing`` lists the nodes it
    never visits."""
    times = flight.cycles(scenario)
    kinematics = flight.kinematics
    missing = [k for k in scenario.ids if k not in route.nodes]
    if missing:
        return {
            "name": label,
            "route": list(route.nodes),
            "ad_s": math.inf,
            "sim_ad_s": math.nan,
            "sim_ci95_s": math.nan,
            "delivery_ratio": math.nan,
            "vs_lower_bound": math.inf,
            "lap_m": route.length_m(scenario),
            "lap_s": times.lap_s(route.indices(scenario)),
            "kinematics": kinematics,
            "missing": missing,
        }
    idx = route.validate(scenario)
    legs = times.durations_s(idx)
    ad = times.ad(idx)
    # the visits' bound is the row's, not a refusal after the work that made the route
    used = max(1, min(laps, limits.MAX_SIM_VISITS // len(idx) - 3))
    sim = simulate_ad(scenario, route, laps=used, seed=seed, leg_durations_s=list(legs))
    lb = flight.lower_bound_s(scenario)
    return {
        "name": label,
        "route": list(route.nodes),
        "ad_s": ad,
        "sim_ad_s": sim.ad_s,
        "sim_ci95_s": sim.ci95_s,
        "delivery_ratio": sim.delivery_ratio,
        "vs_lower_bound": ad / lb,
        "lap_m": route.length_m(scenario),
        "lap_s": float(legs.sum()),
        "kinematics": kinematics,
        "sim_laps": used,
        "sim_messages": sim.messages,
        "sim_share": sim.share,
    }


def sim_laps_within_budget(messages_per_lap: float, laps: int) -> int:
    """The simulation laps a table row gets: ``laps``, or fewer (never below
    :data:`~mavferry.core.limits.MIN_SIM_LAPS`) so that the simulated messages stay
    within :data:`~mavferry.core.limits.SIM_MESSAGE_BUDGET`."""
    if messages_per_lap <= 0 or (laps + 1) * messages_per_lap <= limits.SIM_MESSAGE_BUDGET:
        return laps
    fit = int(limits.SIM_MESSAGE_BUDGET // messages_per_lap) - 1
    return max(min(laps, limits.MIN_SIM_LAPS), min(laps, fit))


def sim_laps_note(rows: list[dict[str, Any]], laps: int) -> str | None:
    """One line naming the rows whose simulation is a sample: fewer laps than asked (a
    fleet row), or a thinned share of the traffic (``sim_share`` < 1); None when every row
    simulated all of it. The analytic AD of every row is exact either way."""
    short = [f"{r['name']} {r['sim_laps']} laps" for r in rows if r.get("sim_laps", laps) < laps]
    thin = [
        f"{r['name']} {100 * r['sim_share']:.3g} %"
        for r in rows
        if r.get("sim_share", 1.0) < 1.0 and r.get("sim_laps", laps) >= laps
    ]
    if not short and not thin:
        return None
    parts = []
    if thin:
        parts.append(f"a sample of the messages over the {laps} laps ({', '.join(thin)})")
    if short:
        parts.append(f"fewer than the asked {laps} laps ({', '.join(short)})")
    return (
        f"note: the simulated AD is a sampled cross-check within "
        f"{limits.SIM_MESSAGE_BUDGET:,} messages per route: {'; '.join(parts)}: wider CIs "
        "(the analytic AD is exact)"
    )


def planner_label(row: dict[str, Any]) -> str:
    """A row's planner column: its name, and whose route it flies where that is not the
    named planner's own (a learner whose policy lost the acceptance test flies the
    reference route: ``td0 (reference: tsp route)``)."""
    src = row.get("route_from")
    return row["name"] if src is None else f"{row['name']} ({src} route)"


__all__ = ["planner_label", "route_row", "sim_laps_note", "sim_laps_within_budget"]
