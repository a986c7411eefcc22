"""Plans with batteries for K vehicles: each vehicle's sorties and swaps, staggered (issue 22).

Every vehicle f (1-based) flies the same node cycle at its own cruise altitude
(``altitude_m + (f - 1) * separation_m``, as :mod:`mavferry.mission.fleet`), split
into sorties by :func:`mavferry.mission.sorties.plan_sorties` on the scenario's
traffic: the recurring pattern of sorties that minimises the one-vehicle AD with
the time on the ground. Its period is the pattern's: the sorties' take-off to
touchdown plus their downtime. The vehicles' periods differ by a few seconds (a
higher take-off takes longer), so the plan **locks** them: the last sortie of each
shorter period waits on the ground (``wait_s``) until the longest period has
passed. The fleet plan is then periodic and the referee
(:func:`mavferry.dtn.plan.plan_ad`) exact over one period.

**Staggering.** Vehicle 1 starts at 0; each other vehicle's offset is chosen on a
grid of ``steps`` points of the period, one vehicle at a time (two passes),
scored by the worst referee AD within ±``margin_s`` of it (the visits are
instants; a flight is never that exact). Offsets that keep at least one vehicle in
the air at every instant (:meth:`mavferry.dtn.plan.Plan.airborne_always`) are
preferred to any that do not.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.fleet import FleetAD
from mavferry.dtn.plan import Plan, SortieSlot, VehiclePlan, plan_ad
from mavferry.mission.fleet import DEFAULT_SEPARATION_M
from mavferry.mission.sorties import Sortie, SortiePlan, long_run_plan
from mavferry.timing.flight import FlightModel

#: Offsets tried per vehicle (points of the period) and the margin each is scored within.
OFFSET_STEPS = 48
OFFSET_MARGIN_S = 2.0


@dataclass(frozen=True)
class BatteryFleet:
    """A K-vehicle plan with sorties, and the sorties behind it."""

    plan: Plan
    sorties: tuple[tuple[Sortie, ...], ...]
    """Per vehicle, the compiled sorties of one period in flying order."""
    sortie_plans: tuple[SortiePlan, ...]
    """Per vehicle, the one-vehicle sortie plan the period comes from."""
    ad: FleetAD
    """The referee's figures for ``plan``."""


def pattern_sorties(scenario: Scenario, route: Route, flight: FlightModel) -> SortiePlan:
    """The one-vehicle sortie plan of ``route`` whose first sorties are exactly one period of
    its recurring pattern (planned over enough laps; EnergyError without a pack or when a
    sortie cannot fly one visit)."""
    sp = long_run_plan(scenario, route, flight, whole_period=True)
    if sp is None:
        raise MavferryError(f"{scenario.source}: the vehicle declares no battery_mah")
    return sp


def _vehicle(
    f: int, route: Route, sorties: tuple[Sortie, ...], period_s: float, altitude_m: float
) -> VehiclePlan:
    """Vehicle f+1's period: its sorties back to back, the last one's downtime padded to
    ``period_s``."""
    slots: list[SortieSlot] = []
    visits: list[tuple[float, str]] = []
    t = 0.0
    own = sum(s.touchdown_s + s.downtime_s for s in sorties)
    for j, s in enumerate(sorties):
        wait = period_s - own if j == len(sorties) - 1 else 0.0
        m = len(s.compiled.route)
        nodes = tuple(s.compiled.route.nodes[q % m] for q in range(s.visits))
        slots.append(
            SortieSlot(j + 1, t, nodes, s.visit_done_s, s.touchdown_s, s.downtime_s + wait,
                       s.energy_wh, wait)
        )  # fmt: skip
        visits += [(t + d, n) for d, n in zip(s.visit_done_s, nodes, strict=True)]
        t += s.touchdown_s + s.downtime_s + wait
    return VehiclePlan(
        vehicle=f + 1, route=route, visits=tuple(visits), period_s=period_s, sysid=f + 1,
        altitude_m=altitude_m, sorties=tuple(slots),
    )  # fmt: skip


def _with_offsets(plan: Plan, offsets: list[float]) -> Plan:
    return dataclasses.replace(
        plan,
        vehicles=tuple(
            dataclasses.replace(v, offset_s=o) for v, o in zip(plan.vehicles, offsets, strict=True)
        ),
    )


def stagger(
    scenario: Scenario,
    plan: Plan,
    *,
    steps: int = OFFSET_STEPS,
    margin_s: float = OFFSET_MARGIN_S,
    passes: int = 2,
) -> Plan:
    """``plan`` with the offsets of vehicles 2..K chosen (module docstring)."""
    if plan.k == 1:
        return plan
    p = plan.period_s

    def score(offsets: list[float], f: int) -> tuple[bool, float]:
        trial = _with_offsets(plan, offsets)
        worst = -math.inf
        for d in (-margin_s, 0.0, margin_s):
            moved = offsets.copy()
            moved[f] = (moved[f] + d) % p
            worst = max(worst, plan_ad(scenario, _with_offsets(plan, moved)).ad_s)
        return (not trial.airborne_always(), worst)

    offsets = [f * p / plan.k for f in range(plan.k)]
    best = max((score(offsets, f) for f in range(1, plan.k)), key=lambda s: s)
    for _ in range(passes):
        for f in range(1, plan.k):
            for q in range(steps):
                trial = offsets.copy()
                trial[f] = q * p / steps
                s = score(trial, f)
                if s < (best[0], best[1] - 1e-9):
                    best, offsets = s, trial
    return _with_offsets(plan, offsets)


def battery_fleet(
    scenario: Scenario,
    route: Route,
    k: int,
    flight: FlightModel,
    *,
    strategy: str,
    separation_m: float = DEFAULT_SEPARATION_M,
    steps: int = OFFSET_STEPS,
) -> BatteryFleet:
    """K vehicles with packs on ``route``: each vehicle's sorties of one period, the periods
    locked, the offsets staggered (module docstring)."""
    if k < 1:
        raise MavferryError(f"a fleet needs at least 1 vehicle, got {k}")
    sps, alts = [], []
    for f in range(k):
        alt = scenario.uav.altitude_m + f * separation_m
        sc_f = dataclasses.replace(scenario, uav=dataclasses.replace(scenario.uav, altitude_m=alt))
        sps.append(pattern_sorties(sc_f, route, flight))
        alts.append(alt)
    periods = [
        sum(s.touchdown_s + s.downtime_s for s in sp.sorties[: len(sp.pattern)]) for sp in sps
    ]
    period = max(periods)
    sorties = tuple(sp.sorties[: len(sp.pattern)] for sp in sps)
    vehicles = tuple(_vehicle(f, sps[f].cycle, sorties[f], period, alts[f]) for f in range(k))
    notes = []
    if k > 1 and max(periods) - min(periods) > 0:
        notes.append(
            f"periods locked to {period:.1f} s: vehicles wait on the ground up to "
            f"{max(periods) - min(periods):.1f} s after their last sortie of a period "
            "(their higher take-offs differ)"
        )
    plan = Plan(scenario.name, vehicles, strategy, flight.kinematics, tuple(notes))
    plan = stagger(scenario, plan, steps=steps)
    return BatteryFleet(plan, sorties, tuple(sps), plan_ad(scenario, plan))


__all__ = [
    "OFFSET_MARGIN_S",
    "OFFSET_STEPS",
    "BatteryFleet",
    "battery_fleet",
    "pattern_sorties",
    "stagger",
]
