"""Missions for a fleet: one MAVLink mission per ferry of a :class:`FleetPlan`.

Each vehicle f (1-based) gets the ordinary mission of its route
(:func:`mavferry.mission.compiler.compile_mission`, rotated for a short approach),
compiled on the scenario restricted to the nodes it visits, with

- its own cruise (and take-off) altitude: ``altitude_m + (f - 1) * separation_m``
  (default 10 m apart), so that routes that cross do not collide;
- its own system id, f;
- a **start time** on the fleet clock, ``start_s``: the validator (or the operator)
  starts vehicle f's AUTO mission ``start_s`` after the first vehicle's.

Why a timed start rather than a NAV_DELAY item: the compiler's item layout (home,
take-off, speed, the cycle from seq 3, DO_JUMP) stays the same for every vehicle
and every ground station, a start delay is a property of the fleet and not of one
mission, and autopilots differ in how they run a NAV_DELAY before take-off.

Start times realise the plan's phases: the plan has ferry f's visit of
``routes[f].nodes[p]`` complete at ``φ_f + c_p`` (mod its lap L_f; c_p the time of
visit p within the lap). The mission flies the rotation starting at position r,
whose first cycle visit completes ``A_f`` after the start of the take-off (climb
and approach included, :func:`~mavferry.mission.compiler.planned_visits`). So
``start_s ≡ φ_f + c_r − A_f (mod L_f)``: each start is taken in [0, L_f), and all
are shifted by the same constant so that the earliest is 0 (a shift of the whole
fleet's schedule in time, which changes no delay). The missions then fly the
plan's schedule exactly, whatever the laps; what makes a flight drift from it is
only the difference between planned and flown lap times.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from mavferry.core import limits
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.fleet import FleetPlan, plan_legs_s
from mavferry.mission.compiler import (
    DEFAULT_ACCEPTANCE_RADIUS_M,
    CompiledMission,
    End,
    compile_mission,
)
from mavferry.timing.flight import FlightModel, flight_or_constant

#: Default vertical separation between consecutive vehicles' cruise altitudes (m).
DEFAULT_SEPARATION_M = 10.0


@dataclass(frozen=True)
class FleetVehicle:
    """One vehicle of a fleet mission set."""

    vehicle: int
    """1-based vehicle number (``NAME-<vehicle>.<ext>``)."""
    sysid: int
    altitude_m: float
    speed_m_s: float
    """Its cruise speed (the mission's DO_CHANGE_SPEED): the plan's ``speeds_m_s``."""
    start_s: float
    """When its AUTO mission starts on the fleet clock (s after the first vehicle's)."""
    plan_route: Route
    """The plan's route (the compiled cycle may be a rotation of it)."""
    compiled: CompiledMission
    """The mission, compiled on the scenario restricted to this vehicle's nodes."""


def vehicle_scenario(
    scenario: Scenario,
    ids: Iterable[str],
    altitude_m: float | None = None,
    f: int = 0,
    speed_m_s: float | None = None,
) -> Scenario:
    """The scenario restricted to the nodes ``ids`` (in scenario order), at ``altitude_m``
    and ``speed_m_s`` (default the scenario's); its traffic is uniform (a mission does not
    depend on it)."""
    wanted = set(ids)
    keep = [node for node in scenario.nodes if node.id in wanted]
    m = len(keep)
    uav = scenario.uav if altitude_m is None else replace(scenario.uav, altitude_m=altitude_m)
    if speed_m_s is not None:
        uav = replace(uav, speed_m_s=speed_m_s)
    return replace(
        scenario,
        name=f"{scenario.name}-vehicle{f}" if f else scenario.name,
        uav=uav,
        nodes=tuple(keep),
        rates=tuple(tuple(0.0 if i == j else 1.0 for j in range(m)) for i in range(m)),
        uavs=1,
    )


def _rotation(plan_route: Route, cycle: Route) -> int:
    for r in range(len(plan_route)):
        if plan_route.rotated(r) == cycle:
            return r
    raise AssertionError(f"{cycle} is not a rotation of {plan_route}")


def compile_fleet(
    scenario: Scenario,
    plan: FleetPlan,
    *,
    laps: int | None = None,
    duration_s: float | None = None,
    separation_m: float = DEFAULT_SEPARATION_M,
    end: End = "rtl",
    acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M,
    flight: FlightModel | None = None,
) -> tuple[FleetVehicle, ...]:
    """One mission per ferry with its altitude, system id and start time (module docstring).

    ``flight`` (default: constant) times the plan's laps, the missions' visits (take-off and
    approach included) and so the starts; a leg's duration under ``multicopter`` depends
    on the nodes before and after it, which the restricted scenario keeps (same nodes,
    same order of the cycle)."""
    if not (math.isfinite(separation_m) and separation_m >= 0):
        raise MavferryError(f"--separation-m {separation_m} must be >= 0")
    if plan.k > 1 and separation_m == 0:
        raise MavferryError("--separation-m 0: vehicles of a fleet need distinct altitudes")
    top_m = scenario.uav.altitude_m + (plan.k - 1) * separation_m
    if top_m > limits.MAX_ALTITUDE_M:
        raise MavferryError(
            f"--separation-m {separation_m:g}: vehicle {plan.k} would cruise at {top_m:,.0f} m, "
            f"above the supported {limits.MAX_ALTITUDE_M:,.0f} m"
        )
    flight = flight_or_constant(scenario, flight)
    legs = plan_legs_s(scenario, plan, flight)
    lap = [float(x.sum()) for x in legs]
    compiled, starts = [], []
    for f, route in enumerate(plan.routes):
        alt = scenario.uav.altitude_m + f * separation_m
        sub = vehicle_scenario(scenario, route.nodes, alt, f + 1, plan.speed_of(scenario, f))
        cm = compile_mission(
            sub, route, laps=laps, duration_s=duration_s, end=end,
            acceptance_radius_m=acceptance_radius_m, flight=flight,
        )  # fmt: skip
        compiled.append(cm)
        r = _rotation(route, cm.route)
        c_r = float(legs[f][:r].sum())
        visits = cm.planned_visits()
        m = len(cm.route)
        # A_f from the first visit of lap 2 when there is one: under multicopter the first
        # lap's first corner follows the approach, not the cycle, so only later laps keep
        # the cycle's steady durations
        first_done = visits[m].done_s - lap[f] if len(visits) > m else visits[0].done_s
        starts.append((plan.offsets_s[f] + c_r - first_done) % lap[f])
    base = min(starts)
    return tuple(
        FleetVehicle(
            vehicle=f + 1,
            sysid=f + 1,
            altitude_m=scenario.uav.altitude_m + f * separation_m,
            speed_m_s=plan.speed_of(scenario, f),
            start_s=starts[f] - base,
            plan_route=plan.routes[f],
            compiled=compiled[f],
        )
        for f in range(plan.k)
    )


def planned_fleet_timeline(
    scenario: Scenario, vehicles: tuple[FleetVehicle, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ferry, node index in ``scenario``, time on the fleet clock) of every planned visit."""
    ferries, nodes, times = [], [], []
    for f, v in enumerate(vehicles):
        for pv in v.compiled.planned_visits():
            ferries.append(f)
            nodes.append(scenario.index(pv.node_id))
            times.append(v.start_s + pv.done_s)
    return np.array(ferries, dtype=np.intp), np.array(nodes, dtype=np.intp), np.array(times)


__all__ = [
    "DEFAULT_SEPARATION_M",
    "FleetVehicle",
    "compile_fleet",
    "planned_fleet_timeline",
    "vehicle_scenario",
]
