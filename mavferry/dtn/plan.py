"""The plan: vehicles → sorties → routes, on one clock, scored exactly by the fleet referee.

A :class:`Plan` is what every flight the product makes is: K vehicles, each flying
a node cycle (``route``) at its cruise speed, either for ever or in sorties
separated by downtime on the ground (a battery swap or a charge), its schedule
shifted by a start offset on the fleet clock. One ferry flying one mission is a
Plan with one vehicle; a fleet without a pack is K vehicles with no sorties.

Each :class:`VehiclePlan` carries its **visit timeline over one period**:
``visits`` = (t_s, node id) of every visit completion, t measured from the
vehicle's period start (its first take-off, or the start of its cycle), and
``period_s`` after which it repeats. With sorties, the leg from a sortie's last
visit to the next sortie's first one holds the return, the landing, the
downtime, the take-off and the approach — messages wait for it at their source
(the closed form of :mod:`mavferry.mission.sorties`). Locked plans (every
vehicle's period equal, :func:`mavferry.planners.fleet.lock_periods` or the
padding of the downtime) are periodic, and the referee
(:func:`mavferry.dtn.fleet.timelines_ad`: earliest-arrival journeys with
hand-overs at nodes) is then the exact steady state over one period.

``to_json`` is what ``report.json`` (key ``plan``) and ``plan.json`` carry: per
vehicle its ``timeline`` (a list of ``[t_s, node]`` on the fleet clock, one period)
and ``period_s``, so that any referee can re-score the plan from the file alone.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.fleet import (
    FleetAD,
    FleetPlan,
    FleetSimResult,
    fleet_timeline,
    replay_fleet,
    timelines_ad,
)


@dataclass(frozen=True)
class SortieSlot:
    """One sortie of a vehicle's period (times on the vehicle's clock: 0 = its period start)."""

    number: int
    """1-based, in flying order within the period."""
    takeoff_s: float
    """Start of its take-off."""
    nodes: tuple[str, ...]
    """The node of each visit it flies, in order."""
    visit_done_s: tuple[float, ...]
    """Completion of each visit, from its take-off."""
    touchdown_s: float
    """Touchdown after the RTL, from its take-off."""
    downtime_s: float
    """Time on the ground after it before the next take-off: the swap or the charge, plus
    ``wait_s``."""
    energy_wh: float
    """Battery energy it uses (the multicopter timing of its own items)."""
    wait_s: float = 0.0
    """Part of ``downtime_s`` that only locks the period to the fleet's (0 but on the last
    sortie of a period)."""
    mission: str = ""
    """Its mission file, once compiled (``plan.json``)."""

    def to_json(self) -> dict[str, object]:
        """JSON-ready."""
        return {
            "sortie": self.number,
            "mission": self.mission,
            "takeoff_s": self.takeoff_s,
            "nodes": list(self.nodes),
            "visit_done_s": list(self.visit_done_s),
            "touchdown_s": self.touchdown_s,
            "downtime_s": self.downtime_s,
            "wait_s": self.wait_s,
            "energy_wh": self.energy_wh,
        }


@dataclass(frozen=True)
class VehiclePlan:
    """One vehicle of a plan: its route, its period's visits, its sorties and its offset."""

    vehicle: int
    """1-based."""
    route: Route
    """The node cycle it flies (its laps, split into the sorties when it has a pack)."""
    visits: tuple[tuple[float, str], ...]
    """(t_s, node id) of every visit completion over one period, from its period start."""
    period_s: float
    offset_s: float = 0.0
    """Its period start on the fleet clock (s)."""
    speed_m_s: float | None = None
    """Its commanded cruise speed, when the plan sets one (a hand-over lock)."""
    sysid: int = 1
    altitude_m: float | None = None
    sorties: tuple[SortieSlot, ...] = ()
    """Its sorties in one period (none: it flies the route for ever)."""

    def __post_init__(self) -> None:
        if not self.visits:
            raise MavferryError(f"plan: vehicle {self.vehicle} visits no node")
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise MavferryError(f"plan: vehicle {self.vehicle} has period {self.period_s} s")
        times = [t for t, _ in self.visits]
        if any(b < a for a, b in itertools.pairwise(times)) or not (
            times[0] >= 0.0 and times[-1] - times[0] < self.period_s
        ):
            raise MavferryError(
                f"plan: vehicle {self.vehicle}: visit times must be sorted within one period"
            )

    @property
    def ground_s(self) -> tuple[tuple[float, float], ...]:
        """(touchdown, next take-off) of every stay on the ground in one period, from its period
        start (the last one ends in the next period)."""
        out = []
        for k, s in enumerate(self.sorties):
            nxt = self.sorties[k + 1].takeoff_s if k + 1 < len(self.sorties) else self.period_s
            out.append((s.takeoff_s + s.touchdown_s, nxt))
        return tuple(out)

    def legs_s(self) -> np.ndarray:
        """Leg k = visit k → visit k+1 (the last wraps into the next period), in seconds."""
        t = np.array([t for t, _ in self.visits])
        return np.diff(np.append(t, t[0] + self.period_s))

    def timeline(self) -> list[list[object]]:
        """``[t_s, node]`` of every visit over one period, on the fleet clock."""
        return [[self.offset_s + t, node] for t, node in self.visits]

    def to_json(self) -> dict[str, object]:
        """JSON-ready (``timeline`` on the fleet clock)."""
        out: dict[str, object] = {
            "vehicle": self.vehicle,
            "sysid": self.sysid,
            "altitude_m": self.altitude_m,
            "route": list(self.route.nodes),
            "offset_s": self.offset_s,
            "period_s": self.period_s,
            "speed_m_s": self.speed_m_s,
            "timeline": self.timeline(),
            "sorties": [s.to_json() for s in self.sorties],
        }
        return out


@dataclass(frozen=True)
class Plan:
    """K vehicles on one clock (module docstring)."""

    scenario: str
    vehicles: tuple[VehiclePlan, ...]
    strategy: str
    kinematics: str
    """The flight model it was timed under."""
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise MavferryError("a plan needs at least one vehicle")

    @property
    def k(self) -> int:
        """Number of vehicles."""
        return len(self.vehicles)

    @property
    def period_s(self) -> float:
        """The fleet's period: the longest vehicle period (the plan is periodic with it when
        every period divides it, :attr:`FleetAD.periodic`)."""
        return max(v.period_s for v in self.vehicles)

    @property
    def sorties(self) -> int:
        """Sorties per period, all vehicles together."""
        return sum(len(v.sorties) for v in self.vehicles)

    def airborne_always(self) -> bool:
        """True when at every instant of a period at least one vehicle is in the air (its
        stays on the ground, shifted by its offset, never cover a moment all at once)."""
        if any(not v.sorties for v in self.vehicles):
            return True
        p = self.period_s
        edges = sorted(
            {0.0, p}
            | {(v.offset_s + t) % p for v in self.vehicles for a, b in v.ground_s for t in (a, b)}
        )
        for lo, hi in itertools.pairwise(edges):
            mid = (lo + hi) / 2
            if all(_on_ground(v, mid, p) for v in self.vehicles):
                return False
        return True

    def to_json(self) -> dict[str, object]:
        """The plan for ``report.json`` / ``plan.json``: ``period_s`` and every vehicle's
        ``timeline`` (``[t_s, node]`` over one period on the fleet clock) with its sorties."""
        return {
            "scenario": self.scenario,
            "strategy": self.strategy,
            "kinematics": self.kinematics,
            "uavs": self.k,
            "period_s": self.period_s,
            "sorties_per_period": self.sorties,
            "airborne_always": self.airborne_always(),
            "vehicles": [v.to_json() for v in self.vehicles],
            "notes": list(self.notes),
        }


def _on_ground(v: VehiclePlan, t: float, period_s: float) -> bool:
    """Whether vehicle ``v`` is on the ground at fleet time ``t`` (mod ``period_s``)."""
    for a, b in v.ground_s:
        lo, hi = v.offset_s + a, v.offset_s + b
        for shift in (-period_s, 0.0, period_s):
            if lo + shift <= t < hi + shift:
                return True
    return False


def plan_ad(scenario: Scenario, plan: Plan, *, horizon_laps: int = 400) -> FleetAD:
    """The referee's AD of ``plan`` (:func:`mavferry.dtn.fleet.timelines_ad` on every vehicle's
    periodic visit timeline, hand-overs at nodes, the time on the ground included)."""
    idx = [[scenario.index(node) for _, node in v.visits] for v in plan.vehicles]
    legs = [v.legs_s() for v in plan.vehicles]
    offsets = [v.offset_s + v.visits[0][0] for v in plan.vehicles]
    return timelines_ad(scenario, idx, legs, offsets, horizon_laps=horizon_laps)


def plan_of_fleet(
    scenario: Scenario, fleet: FleetPlan, legs_s: Sequence[np.ndarray], kinematics: str
) -> Plan:
    """A fleet flying for ever (no sorties) as a :class:`Plan`: vehicle f's visits over one
    lap of its route (``legs_s[f]``, at its speed), its offset the completion of its first
    visit."""
    vehicles = []
    for f, (route, legs) in enumerate(zip(fleet.routes, legs_s, strict=True)):
        t = np.concatenate(([0.0], np.cumsum(legs)[:-1]))
        vehicles.append(
            VehiclePlan(
                f + 1, route, tuple((float(x), n) for x, n in zip(t, route.nodes, strict=True)),
                float(np.sum(legs)), float(fleet.offsets_s[f]),
                fleet.speeds_m_s[f] if fleet.speeds_m_s else None, sysid=f + 1,
            )
        )  # fmt: skip
    return Plan(scenario.name, tuple(vehicles), fleet.strategy, kinematics)


def simulate_plan(
    scenario: Scenario, plan: Plan, *, periods: int = 20, seed: int = 0
) -> FleetSimResult:
    """Seeded Poisson messages over ``periods`` periods of ``plan``, each on its earliest-arrival
    journey (:func:`mavferry.dtn.fleet.replay_fleet`: a forward scan, independent of the
    referee's backward sweep)."""
    idx = [[scenario.index(node) for _, node in v.visits] for v in plan.vehicles]
    legs = [v.legs_s() for v in plan.vehicles]
    offsets = [v.offset_s + v.visits[0][0] for v in plan.vehicles]
    p = plan.period_s
    visits = fleet_timeline(idx, legs, offsets, -2 * p, (periods + plan.k + 2) * p)
    return replay_fleet(
        visits, scenario.rate_matrix, start_s=0.0, end_s=periods * p,
        rng=np.random.default_rng(seed), k=plan.k,
    )  # fmt: skip


__all__ = ["Plan", "SortieSlot", "VehiclePlan", "plan_ad", "plan_of_fleet", "simulate_plan"]
