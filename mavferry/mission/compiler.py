"""The mission compiler: a scenario and a route become an ArduPilot waypoint mission.

Item layout (seq numbers for a route of m visits, K laps)::

    0        home                       NAV_WAYPOINT, MAV_FRAME_GLOBAL, alt 0 (AMSL unknown)
    1        NAV_TAKEOFF                cruise altitude, relative frame, at home
    2        DO_CHANGE_SPEED            param1 = 1 (ground speed), param2 = scenario speed
    3..m+2   NAV_WAYPOINT per visit     param1 = hold (hover_s), param2 = acceptance radius
    m+3      DO_JUMP                    param1 = 3 (first cycle waypoint), param2 = K - 1
    m+4      NAV_RETURN_TO_LAUNCH       or NAV_LAND at the last cycle waypoint

Around no-fly zones (issue 24, :mod:`mavferry.core.airspace`) a bent leg's turn points
are NAV_WAYPOINTs of their own (no hold, no node id: flown through) before the node the
leg reaches: the approach's after DO_CHANGE_SPEED (so the first cycle waypoint moves past
seq 3), each leg's inside the cycle block, the closing leg's (last node → first) at the
end of the block, before the DO_JUMP, when a jump or a tail follows. The rotation prefers
a straight closing leg; when it is bent the last lap flies it too and the mission ends
from the first node's side (RTL around the zones from the last turn point; LAND at the
first node). Turn points towards home come before NAV_RETURN_TO_LAUNCH (ArduPilot's RTL
flies straight home).

DO_JUMP semantics (ArduPilot ``AP_Mission::get_next_cmd``): ``param2`` is the
number of *jumps*, not of laps. The jump is taken while it has run fewer than
``param2`` times, so the cycle is flown ``param2 + 1`` times in all; ``-1``
repeats forever. The compiler writes ``param2 = laps - 1`` and leaves the DO_JUMP
out when ``laps == 1`` (the MAVLink spec calls a repeat count below 1 invalid).
The last lap ends at the last cycle waypoint: its closing leg back to the first
waypoint is not flown, the vehicle goes home (RTL) or lands there (LAND).

The cycle is rotated so that the approach from home to its first waypoint is the
shortest (ties: the earliest rotation). Rotation does not change the steady-state
AD of the route, only the first lap.

ArduCopter notes: it stores a waypoint's hold as whole seconds (a fractional
``hover_s`` is truncated on the vehicle) and ignores ``param2`` (it uses
WPNAV_RADIUS); Plane and PX4 honour the acceptance radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics, VehicleProfile
from mavferry.mission.interpret import Timeline, timeline
from mavferry.mission.items import DEFAULT_CLIMB_M_S, Mission, MissionItem, mavlink
from mavferry.mission.visits import (
    NODE_MATCH_M,
    PlannedVisit,
    label_nodes,
    planned_visits_for,
)
from mavferry.timing.flight import FlightModel, flight_or_constant

#: Default acceptance radius of the cycle waypoints (m).
DEFAULT_ACCEPTANCE_RADIUS_M = 2.0
#: Laps when neither ``laps`` nor ``duration_s`` is given (the same as ``run --laps``).
DEFAULT_LAPS = 20
#: ArduPilot stores the repeat count as int16: at most this many jumps.
MAX_JUMPS = 32767

#: Seq of the first cycle waypoint in every compiled mission (home, takeoff, speed before it).
FIRST_WAYPOINT_SEQ = 3

End = Literal["rtl", "land"]


class MissionCompileError(MavferryError):
    """A compile request that cannot give a mission (bad laps, duration too short, ...)."""


def planned_visits(compiled: CompiledMission) -> list[PlannedVisit]:
    """Planned reach and hold-end time of each cycle waypoint of every lap, in order.

    Derived from the mission items themselves by :func:`~mavferry.mission.interpret.timeline`
    (so it follows the DO_JUMP exactly as the vehicle will); ``validate`` compares a
    flight against it.
    """
    out: list[PlannedVisit] = []
    m = len(compiled.route)
    for ev in compiled.timeline().events:
        node = compiled.mission.items[ev.seq].node_id
        if node is None or ev.seq == 0:  # not a cycle waypoint
            continue
        out.append(PlannedVisit(1 + len(out) // m, ev.seq, node, ev.reached_s, ev.done_s))
    return out


@dataclass(frozen=True)
class CompiledMission:
    """A compiled mission and what it was compiled from."""

    mission: Mission
    scenario: Scenario
    route: Route
    """The cycle actually flown (rotated so that the approach is shortest)."""
    laps: int
    end: End
    acceptance_radius_m: float
    first_wp_seq: int
    last_wp_seq: int
    jump_seq: int | None
    """Seq of the DO_JUMP, None when ``laps == 1`` (no jump)."""
    flight: FlightModel | None = None
    """The flight model of the plan (lap time, AD, timeline); None: constant, the scenario's
    ``[vehicle]``."""
    tail_nodes: tuple[str, ...] = ()
    """Waypoints flown once after the last lap, before RTL (a sortie that ends mid-lap,
    :func:`compile_sortie`); ``laps`` is then the number of whole laps (0 allowed)."""

    @property
    def visits(self) -> int:
        """Waypoint visits flown: whole laps times the cycle, plus the tail."""
        return self.laps * len(self.route) + len(self.tail_nodes)

    @property
    def model(self) -> FlightModel:
        """The flight model in use."""
        return flight_or_constant(self.scenario, self.flight)

    @property
    def kinematics(self) -> Kinematics:
        """The flight model's name."""
        return self.model.kinematics

    @property
    def vehicle(self) -> VehicleProfile:
        """The vehicle profile in use."""
        return self.model.profile

    @property
    def node_ids(self) -> tuple[str | None, ...]:
        """Scenario node id of each item (None for items that are not cycle waypoints)."""
        return tuple(item.node_id for item in self.mission.items)

    @property
    def lap_length_m(self) -> float:
        """Length of one lap of the cycle (m)."""
        return self.route.length_m(self.scenario)

    @property
    def lap_time_s(self) -> float:
        """Duration of one steady-state lap under the plan's kinematics, holds included (s)."""
        return self.model.lap_s(self.scenario, self.route)

    @property
    def approach_m(self) -> float:
        """Distance from home to the first cycle waypoint (m)."""
        return float(self.scenario.home_distance_m[self.scenario.index(self.route.nodes[0])])

    @property
    def analytic_ad_s(self) -> float:
        """Steady-state average delay of the route under the plan's kinematics (s)."""
        return self.model.ad(self.scenario, self.route)

    def timeline(self) -> Timeline:
        """Planned timeline of every executed item (see :mod:`mavferry.mission.interpret`)."""
        return timeline(
            self.mission,
            speed_m_s=self.scenario.uav.speed_m_s,
            flight=self.model,
        )

    def planned_visits(self) -> list[PlannedVisit]:
        """Planned reach and hold-end time of every cycle waypoint of every lap."""
        return planned_visits(self)

    @property
    def total_time_s(self) -> float:
        """Planned time from the start of the take-off to touchdown (s)."""
        return self.timeline().end_s

    def summary(self) -> dict[str, object]:
        """The figures ``mavferry compile`` prints."""
        return {
            "scenario": self.scenario.name,
            "route": list(self.route.nodes),
            "laps": self.laps,
            "end": self.end,
            "items": len(self.mission),
            "first_wp_seq": self.first_wp_seq,
            "last_wp_seq": self.last_wp_seq,
            "jump_seq": self.jump_seq,
            "jump_repeat": self.laps - 1 if self.jump_seq is not None else None,
            "approach_m": self.approach_m,
            "lap_length_m": self.lap_length_m,
            "lap_time_s": self.lap_time_s,
            "total_time_s": self.total_time_s,
            "analytic_ad_s": self.analytic_ad_s,
        }

    @property
    def cruise_m_s(self) -> float:
        """The cruise speed the plan assumes: commanded, capped under multicopter (m/s)."""
        v = self.scenario.uav.speed_m_s
        return min(v, self.vehicle.cap_m_s) if self.kinematics == "multicopter" else v


def best_rotation(scenario: Scenario, route: Route) -> Route:
    """The rotation of ``route`` whose first node is nearest to home (earliest on ties);
    around no-fly zones, one whose closing leg is straight comes first (a bent closing leg
    is flown once more at the end, see :func:`_assemble`)."""
    idx = route.validate(scenario)
    dist = scenario.home_distance_m
    m = len(idx)

    def bent(k: int) -> bool:
        return bool(scenario.leg_turns(idx[(k - 1) % m], idx[k])) if m > 1 else False

    best = min(range(m), key=lambda k: (bent(k), round(float(dist[idx[k]]), 6), k))
    return route.rotated(best)


def mission_time_s(scenario: Scenario, route: Route, laps: int, end: End = "rtl") -> float:
    """Closed form of the planned mission time (s) for ``laps`` laps of ``route`` as given,
    under the constant model (the multicopter time comes from the timeline).

    take-off + approach + laps × lap − closing leg + return (RTL: fly home) + descent.
    """
    sc = scenario
    idx = route.validate(sc)
    v, climb, alt = sc.uav.speed_m_s, DEFAULT_CLIMB_M_S, sc.uav.altitude_m
    approach = float(sc.home_distance_m[idx[0]]) / v + sc.uav.hover_s
    closing = float(sc.leg_time_s[idx[-1], idx[0]])
    back = float(sc.home_distance_m[idx[-1]]) / v if end == "rtl" else 0.0
    return alt / climb + approach + laps * route.lap_time_s(sc) - closing + back + alt / climb


def laps_for_duration(
    scenario: Scenario,
    route: Route,
    duration_s: float,
    end: End,
    flight: FlightModel | None = None,
) -> int:
    """The most laps of ``route`` (as given) whose whole mission fits ``duration_s``."""
    if (flight is not None and flight.kinematics == "multicopter") or scenario.geometry is not None:
        return _laps_by_timeline(scenario, route, duration_s, end, flight)
    one = mission_time_s(scenario, route, 1, end)
    if not math.isfinite(duration_s) or duration_s < one - 1e-9:
        raise MissionCompileError(
            f"--duration-s {duration_s:g} is too short for one lap of {route}: "
            f"the mission takes {one:.1f} s"
        )
    lap = route.lap_time_s(scenario)
    return 1 + math.floor((duration_s - one) / lap + 1e-9)


def _laps_by_timeline(
    scenario: Scenario, route: Route, duration_s: float, end: End, flight: FlightModel | None
) -> int:
    """laps_for_duration from the timelines of 1- and 2-lap missions (multicopter, or legs
    bent around no-fly zones, where the closed form of :func:`mission_time_s` does not hold)."""
    times = [
        compile_mission(
            scenario,
            route,
            laps=k,
            end=end,
            rotate=False,
            flight=flight,
        ).total_time_s
        for k in (1, 2)
    ]
    if not math.isfinite(duration_s) or duration_s < times[0] - 1e-9:
        raise MissionCompileError(
            f"--duration-s {duration_s:g} is too short for one lap of {route}: "
            f"the mission takes {times[0]:.1f} s"
        )
    if duration_s < times[1] - 1e-9:
        return 1
    lap = flight_or_constant(scenario, flight).lap_s(scenario, route)
    return 2 + math.floor((duration_s - times[1]) / lap + 1e-9)


def compile_mission(
    scenario: Scenario,
    route: Route,
    *,
    laps: int | None = None,
    duration_s: float | None = None,
    end: End = "rtl",
    acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M,
    rotate: bool = True,
    flight: FlightModel | None = None,
) -> CompiledMission:
    """Compile ``route`` flown ``laps`` times (or as many as fit ``duration_s``) into a mission.

    See the module docstring for the item layout and the DO_JUMP count. Raises
    RouteError for a route that does not fit the scenario and MissionCompileError
    for bad laps/duration/end/radius. ``flight`` (default: constant, the scenario's
    ``[vehicle]``) is the timing model of the plan: the items do not depend on it, the
    lap count for ``duration_s`` and the reported times do.
    """
    route.validate(scenario)
    if laps is not None and duration_s is not None:
        raise MissionCompileError("give either laps or duration_s, not both")
    if end not in ("rtl", "land"):
        raise MissionCompileError(f"end = {end!r} must be 'rtl' or 'land'")
    if not (math.isfinite(acceptance_radius_m) and acceptance_radius_m > 0):
        raise MissionCompileError(f"acceptance radius {acceptance_radius_m} m must be > 0")
    cycle = best_rotation(scenario, route) if rotate else route
    if duration_s is not None:
        laps = laps_for_duration(scenario, cycle, duration_s, end, flight)
    elif laps is None:
        laps = DEFAULT_LAPS
    if laps < 1:
        raise MissionCompileError(f"laps = {laps} must be >= 1")
    if laps - 1 > MAX_JUMPS:
        raise MissionCompileError(f"laps = {laps}: ArduPilot counts at most {MAX_JUMPS} jumps")

    return _assemble(
        scenario,
        cycle,
        laps,
        (),
        end=end,
        acceptance_radius_m=acceptance_radius_m,
        flight=flight,
    )


def compile_sortie(
    scenario: Scenario,
    cycle: Route,
    visits: int,
    *,
    acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M,
    flight: FlightModel | None = None,
) -> CompiledMission:
    """One sortie: take off, fly the first ``visits`` visits of ``cycle`` (as given, not
    rotated) repeated, return home (RTL).

    Item layout: the whole cycle as a DO_JUMP block flown ``visits // m`` times
    (m = len(cycle); no DO_JUMP for one lap, no block below one lap), then the
    ``visits % m`` remaining waypoints (``tail_nodes``), then NAV_RETURN_TO_LAUNCH.
    """
    idx = cycle.validate(scenario)
    if visits < 1:
        raise MissionCompileError(f"a sortie needs at least one visit, got {visits}")
    laps, rest = divmod(visits, len(idx))
    if laps - 1 > MAX_JUMPS:
        raise MissionCompileError(f"{visits} visits: ArduPilot counts at most {MAX_JUMPS} jumps")
    return _assemble(
        scenario,
        cycle,
        laps,
        cycle.nodes[:rest],
        end="rtl",
        acceptance_radius_m=acceptance_radius_m,
        flight=flight,
    )


def _assemble(
    scenario: Scenario,
    cycle: Route,
    laps: int,
    tail: tuple[str, ...],
    *,
    end: End,
    acceptance_radius_m: float,
    flight: FlightModel | None,
) -> CompiledMission:
    """Items: home, take-off, speed, ``laps`` × the cycle (DO_JUMP), ``tail``, RTL or LAND."""
    b = _Items(scenario, acceptance_radius_m)
    items = _prelude(scenario)
    block = cycle.nodes if laps >= 1 else ()
    flown = block or tail
    items.extend(b.leg(None, flown[0]))  # the approach
    first = len(items)
    prev: str | None = None
    for node_id in block:
        if prev is not None:
            items.extend(b.leg(prev, node_id))
        items.append(b.waypoint(node_id))
        prev = node_id
    last = len(items) - 1
    closing: list[MissionItem] = []
    if block and (laps > 1 or tail) and len(block) > 1:
        closing = b.leg(block[-1], block[0])  # flown before each jump back (and the tail)
        items.extend(closing)
    jump_seq: int | None = None
    if laps > 1:
        jump_seq = len(items)
        items.append(
            MissionItem(
                mavlink.MAV_CMD_DO_JUMP, frame=_NO_POS, param1=float(first), param2=float(laps - 1)
            )
        )
    for k, node_id in enumerate(tail):
        if k > 0 and prev is not None:  # the first is reached by the approach or the closing leg
            items.extend(b.leg(prev, node_id))
        items.append(b.waypoint(node_id))
        prev = node_id
    # where the vehicle is when the mission ends: the last node, or a closing turn point
    end_node = tail[-1] if tail else (block[0] if closing else block[-1])
    if end == "rtl":
        if closing and not tail:
            items.extend(b.turn_points(_around(scenario, closing[-1], None)))
        else:
            items.extend(b.leg(end_node, None))
        items.append(MissionItem(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=_NO_POS))
    else:
        lw = b.waypoint(end_node)
        items.append(
            MissionItem(
                mavlink.MAV_CMD_NAV_LAND, frame=_REL, lat_deg=lw.lat_deg, lon_deg=lw.lon_deg
            )
        )
    return CompiledMission(
        mission=Mission(tuple(items)),
        scenario=scenario,
        route=cycle,
        laps=laps,
        end=end,
        acceptance_radius_m=acceptance_radius_m,
        first_wp_seq=first,
        last_wp_seq=last,
        jump_seq=jump_seq,
        flight=flight,
        tail_nodes=tail,
    )


_REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
_NO_POS = mavlink.MAV_FRAME_MISSION


def _prelude(scenario: Scenario) -> list[MissionItem]:
    """Home, the take-off to the cruise altitude and the cruise speed (ground speed, the
    throttle unchanged)."""
    uav, lat, lon = scenario.uav, scenario.home_lat_deg, scenario.home_lon_deg
    return [
        MissionItem(
            mavlink.MAV_CMD_NAV_WAYPOINT,
            frame=mavlink.MAV_FRAME_GLOBAL,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=0.0,
        ),
        MissionItem(
            mavlink.MAV_CMD_NAV_TAKEOFF, frame=_REL, lat_deg=lat, lon_deg=lon, alt_m=uav.altitude_m
        ),
        MissionItem(
            mavlink.MAV_CMD_DO_CHANGE_SPEED,
            frame=_NO_POS,
            param1=1.0,
            param2=uav.speed_m_s,
            param3=-1.0,
        ),
    ]


@dataclass(frozen=True)
class _Items:
    """The waypoints of one scenario's missions, at its cruise altitude."""

    scenario: Scenario
    radius_m: float

    def _at(self, lat: float, lon: float, hold_s: float, node_id: str | None) -> MissionItem:
        return MissionItem(
            mavlink.MAV_CMD_NAV_WAYPOINT,
            frame=_REL,
            param1=hold_s,
            param2=self.radius_m,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=self.scenario.uav.altitude_m,
            node_id=node_id,
        )

    def waypoint(self, node_id: str) -> MissionItem:
        """A node's waypoint, held ``[uav] hover_s``."""
        node = self.scenario.nodes[self.scenario.index(node_id)]
        return self._at(node.lat_deg, node.lon_deg, self.scenario.uav.hover_s, node_id)

    def turn_points(self, points: tuple[tuple[float, float], ...]) -> list[MissionItem]:
        """Turn points of a leg bent around a no-fly zone: flown through, no hold."""
        return [self._at(lat, lon, 0.0, None) for lat, lon in points]

    def leg(self, a: str | None, b: str | None) -> list[MissionItem]:
        """Turn points from node ``a`` to node ``b`` (None: home, place n of ``leg_turns``)."""
        sc = self.scenario
        ia = sc.n if a is None else sc.index(a)
        ib = sc.n if b is None else sc.index(b)
        return self.turn_points(sc.leg_turns(ia, ib))


def _around(
    scenario: Scenario, start: MissionItem, node_id: str | None
) -> tuple[tuple[float, float], ...]:
    """Turn points from a turn point ``start`` to node ``node_id`` (None: home)."""
    geometry = scenario.geometry
    if geometry is None:
        return ()
    if node_id is None:
        to = (scenario.home_lat_deg, scenario.home_lon_deg)
    else:
        node = scenario.nodes[scenario.index(node_id)]
        to = (node.lat_deg, node.lon_deg)
    return geometry.route_around((start.lat_deg, start.lon_deg), to)


__all__ = [
    "DEFAULT_ACCEPTANCE_RADIUS_M",
    "DEFAULT_LAPS",
    "FIRST_WAYPOINT_SEQ",
    "NODE_MATCH_M",
    "CompiledMission",
    "End",
    "MissionCompileError",
    "PlannedVisit",
    "best_rotation",
    "compile_mission",
    "compile_sortie",
    "label_nodes",
    "laps_for_duration",
    "mission_time_s",
    "planned_visits",
    "planned_visits_for",
]
