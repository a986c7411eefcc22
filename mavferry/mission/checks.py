"""What ``validate`` checks in a mission before anything flies (issue 15).

A mission file that is a valid MAVLink mission may still be one that validate
cannot fly to an end in bounded time, or one whose lap is not the cycle the user
meant. These checks run on the items and on the planned visits (the DO_JUMP-
interpreted timeline) *before* the upload, so that with ``--connect`` to a real
vehicle a mission is rejected before it is flown, never after:

- :func:`check_flyable`: first the structure, on the items alone and before anything
  interprets them (the pre-flight energy estimate included: a repeat-forever DO_JUMP
  would make it run for minutes): a repeat-forever DO_JUMP or more than
  :data:`MAX_PLANNED_ITEMS` executed items need ``--fly-laps``; positions flown to are
  in a frame relative to home and at an altitude in (0, ``MAX_ALTITUDE_M``] (the
  timing model reads every altitude as above home); then speeds (DO_CHANGE_SPEED) and
  holds within the supported range (:mod:`mavferry.core.limits`);
- :func:`check_lap`: the first lap visits every node of the scenario, and is the
  ``--expect-route`` cycle when one is given (up to rotation);
- :func:`check_airspace` (issue 24): no leg the mission flies (DO_JUMPs followed, RTL as
  the straight line home ArduPilot flies) comes within the scenario's ``margin_m`` of a
  no-fly zone or leaves its operating area, one line per crossing;
- :func:`check_waypoints_near_nodes`: a waypoint with no node is a turn point of the
  legs around the zones (what a sortie, which visits only some nodes, is held to);
- :func:`check_flight_size`: the visits and the planned flight time stay within what
  validate flies.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mavferry.core import geo, limits
from mavferry.core.airspace import zone_label
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route, RouteError
from mavferry.core.scenario import Scenario
from mavferry.mission.interpret import JUMP_REPEAT_FOREVER, execute, is_nav
from mavferry.mission.items import Mission, command_name, mavlink
from mavferry.mission.visits import PlannedVisit

#: Executed items validate plans at most (a repeat-forever DO_JUMP is cut here; a lap
#: of a compiled mission is ~2 items per visit).
MAX_PLANNED_ITEMS = 4 * limits.MAX_VALIDATE_VISITS

_HOLD_COMMANDS = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME)

#: Items the vehicle flies to at their altitude (LAND and RTL are not: they descend).
_FLOWN_TO = frozenset(
    {
        mavlink.MAV_CMD_NAV_WAYPOINT,
        mavlink.MAV_CMD_NAV_TAKEOFF,
        mavlink.MAV_CMD_NAV_LOITER_TIME,
        mavlink.MAV_CMD_NAV_LOITER_TURNS,
        mavlink.MAV_CMD_NAV_LOITER_UNLIM,
        mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT,
    }
)
#: The frames the timing model plans for: altitude above home.
_RELATIVE_FRAMES = frozenset(
    {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
)


def check_structure(mission: Mission, *, where: str, laps: int | None = None) -> None:
    """MavferryError (exit 2) for a mission validate cannot plan, found on the items alone
    (bounded work, nothing interpreted beyond :data:`MAX_PLANNED_ITEMS` items): without
    ``laps``, a repeat-forever DO_JUMP or more executed items than that; a position flown
    to in an absolute or terrain frame, or at an altitude outside (0, ``MAX_ALTITUDE_M``]."""
    if laps is None:
        forever = next(
            (
                seq
                for seq, it in enumerate(mission.items)
                if it.command == mavlink.MAV_CMD_DO_JUMP and it.param2 == JUMP_REPEAT_FOREVER
            ),
            None,
        )
        if forever is not None:
            raise MavferryError(
                f"{where}: item {forever} (MAV_CMD_DO_JUMP) repeats forever (repeat -1): give "
                "--fly-laps K to fly K laps"
            )
        if len(execute(mission, max_items=MAX_PLANNED_ITEMS)) >= MAX_PLANNED_ITEMS:
            raise MavferryError(
                f"{where}: the mission executes more than {MAX_PLANNED_ITEMS:,} items; validate "
                "plans at most that many (give --fly-laps K)"
            )
    for seq, item in enumerate(mission.items):
        if seq == 0 or item.command not in _FLOWN_TO:
            continue
        name = command_name(item.command)
        if item.frame not in _RELATIVE_FRAMES:
            frame = mavlink.enums["MAV_FRAME"][item.frame].name
            raise MavferryError(
                f"{where}: item {seq} ({name}) frame = {frame}: validate plans altitudes above "
                "home only (MAV_FRAME_GLOBAL_RELATIVE_ALT); an absolute or terrain altitude "
                "would be flown as another height than planned"
            )
        if not 0.0 < item.alt_m <= limits.MAX_ALTITUDE_M:
            raise MavferryError(
                f"{where}: item {seq} ({name}) altitude = {item.alt_m:g} m is outside "
                f"(0, {limits.MAX_ALTITUDE_M:g}] m above home, the altitudes validate flies"
            )


def check_flyable(mission: Mission, *, where: str, laps: int | None = None) -> None:
    """MavferryError (exit 2), naming the item, for a mission whose structure validate cannot
    plan (:func:`check_structure`, first), a DO_CHANGE_SPEED outside the supported speeds or
    a hold longer than :data:`~mavferry.core.limits.MAX_HOLD_S`."""
    check_structure(mission, where=where, laps=laps)
    for seq, item in enumerate(mission.items):
        if seq == 0:
            continue
        name = command_name(item.command)
        if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0:
            speed = item.param2
            if not limits.MIN_SPEED_M_S <= speed <= limits.MAX_SPEED_M_S:
                raise MavferryError(
                    f"{where}: item {seq} ({name}) speed = {speed:g} m/s is outside "
                    f"[{limits.MIN_SPEED_M_S:g}, {limits.MAX_SPEED_M_S:g}], the speeds validate flies"
                )
        hold = item.param1 if item.command in _HOLD_COMMANDS else 0.0
        if math.isfinite(hold) and hold > limits.MAX_HOLD_S:
            raise MavferryError(
                f"{where}: item {seq} ({name}) hold = {hold:g} s is more than "
                f"{limits.MAX_HOLD_S:g} s, the longest hold validate flies"
            )


def check_waypoints_near_nodes(mission: Mission, scenario: Scenario, *, where: str,
                               radius_m: float) -> None:  # fmt: skip
    """MavferryError (exit 2), naming the item, for a NAV_WAYPOINT of a labelled ``mission``
    (:func:`~mavferry.mission.visits.label_nodes`) that has no node and lies more than
    ``radius_m`` from every node and from every turn point of the scenario's legs around
    its no-fly zones (a turn point's legs are :func:`check_airspace`'s). Visiting every
    node is not asked: a sortie visits only some."""
    geometry = scenario.geometry
    turns = [] if geometry is None else geometry.points_latlon[len(geometry.places) :]
    for seq, item in enumerate(mission.items):
        if seq == 0 or item.command != mavlink.MAV_CMD_NAV_WAYPOINT or item.node_id is not None:
            continue
        if any(geo.distance_m(item.lat_deg, item.lon_deg, lat, lon) <= radius_m
               for lat, lon in turns):  # fmt: skip
            continue
        d, near = min(
            (geo.distance_m(item.lat_deg, item.lon_deg, n.lat_deg, n.lon_deg), n.id)
            for n in scenario.nodes
        )
        turn = " nor near a turn point of its legs around the no-fly zones" if turns else ""
        raise MavferryError(
            f"{where}: item {seq} (NAV_WAYPOINT at {item.lat_deg:.7f}, {item.lon_deg:.7f}) is "
            f"{d:.0f} m from the nearest node {near} of scenario {scenario.name!r} "
            f"(more than {radius_m:g} m){turn}"
        )


def airspace_problems(mission: Mission, scenario: Scenario, *, where: str) -> list[str]:
    """One line per leg of ``mission`` that crosses a zone of ``scenario`` (within its
    margin) or leaves its operating area; each leg (pair of items) once. Empty when the
    scenario has no zones, or every leg is clear."""
    geometry = scenario.geometry
    if geometry is None:
        return []
    home = (scenario.home_lat_deg, scenario.home_lon_deg)
    pos, prev, seen, out = home, 0, set(), []
    margin = scenario.airspace.margin_m
    for seq in execute(mission, max_items=MAX_PLANNED_ITEMS):
        item = mission.items[seq]
        if not is_nav(item) or item.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            continue
        if item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            to = home
        elif item.lat_deg != 0.0 or item.lon_deg != 0.0:
            to = (item.lat_deg, item.lon_deg)
        else:
            continue  # "here": no leg
        if (prev, seq) not in seen:
            seen.add((prev, seq))
            leg = f"{where}: the leg item {prev} → item {seq} ({command_name(item.command)})"
            for k, d in geometry.crossings(pos, to):
                how = "crosses" if d == 0 else f"comes {d:.1f} m from"
                out.append(
                    f"{leg} {how} {zone_label(scenario.airspace.zones, k)} "
                    f"(margin_m = {margin:g} m)"
                )
            if geometry.leaves_area(pos, to):
                out.append(f"{leg} leaves the operating area")
        pos, prev = to, seq
    return out


def check_airspace(mission: Mission, scenario: Scenario, *, where: str) -> None:
    """MavferryError (exit 2), one line per crossing (:func:`airspace_problems`)."""
    lines = airspace_problems(mission, scenario, where=where)
    if lines:
        raise MavferryError("\n".join(lines))


def check_track(
    scenario: Scenario,
    track: Sequence[tuple[float, float, float]],
    fence: Sequence[object],
    breach_count: int,
) -> str:
    """After a flight: MavferryError (exit 1) when the vehicle reported a fence breach
    (FENCE_STATUS.breach_count) or a position of its ``track`` (time, lat, lon) lies inside
    a no-fly zone or outside the operating area (0, 0, sent before a GPS fix, is no
    position); else the note validate prints."""
    if breach_count > 0:
        raise MavferryError(
            f"the vehicle reported {breach_count} fence breach(es) (FENCE_STATUS)", exit_code=1
        )
    geometry = scenario.geometry
    if geometry is not None:
        for t, lat, lon in track:
            if lat == 0.0 and lon == 0.0:
                continue  # GLOBAL_POSITION_INT before the first GPS fix
            where = geometry.breach(lat, lon)
            if where is not None:
                raise MavferryError(
                    f"the flown track breached the airspace at t = {t:.1f} s "
                    f"({lat:.7f}, {lon:.7f}: {where})",
                    exit_code=1,
                )
    fenced = f"fence of {len(fence)} items uploaded and verified; " if fence else ""
    return (
        f"airspace: {fenced}no breach reported; the {len(track):,} positions flown are clear "
        "of every zone"
    )


def check_lap(
    planned: Sequence[PlannedVisit],
    scenario: Scenario,
    *,
    where: str,
    expect: Route | None = None,
) -> Route:
    """The cycle of the first lap (visits of lap 1), checked to visit every node and, with
    ``expect``, to be that cycle up to rotation; MavferryError (exit 2) otherwise."""
    route = Route(tuple(v.node_id for v in planned if v.lap == 1))
    try:
        route.validate(scenario)
    except RouteError as exc:
        raise MavferryError(
            f"{where}: the lap the mission flies is not a ferry cycle: {exc}"
        ) from None
    if expect is not None:
        try:
            expect.validate(scenario)
        except RouteError as exc:
            raise MavferryError(f"--expect-route: {exc}") from None
        if route.canonical() != expect.canonical():
            raise MavferryError(
                f"{where}: the mission's lap is {route}, not the expected route {expect} "
                "(compared up to rotation; the direction counts)"
            )
    return route


def check_flight_size(
    mission: Mission, planned: Sequence[PlannedVisit], *, where: str, laps: int | None
) -> None:
    """Refuse (exit 2) a flight validate would not finish (the structure first:
    :func:`check_structure`), more than :data:`~mavferry.core.limits.MAX_VALIDATE_VISITS`
    visits, or more than :data:`~mavferry.core.limits.MAX_VALIDATE_FLIGHT_S` of flight."""
    check_structure(mission, where=where, laps=laps)
    if len(planned) > limits.MAX_VALIDATE_VISITS:
        raise MavferryError(
            f"{where}: the mission flies {len(planned):,} node visits; validate flies at most "
            f"{limits.MAX_VALIDATE_VISITS:,} (give --fly-laps K)"
        )
    if planned and not planned[-1].done_s <= limits.MAX_VALIDATE_FLIGHT_S:
        raise MavferryError(
            f"{where}: the planned flight lasts {planned[-1].done_s:,.0f} s; validate flies at "
            f"most {limits.MAX_VALIDATE_FLIGHT_S:,.0f} s (30 days; give --fly-laps K, or check the "
            "speeds and holds)"
        )


__all__ = [
    "MAX_PLANNED_ITEMS",
    "airspace_problems",
    "check_airspace",
    "check_flight_size",
    "check_flyable",
    "check_lap",
    "check_structure",
    "check_track",
    "check_waypoints_near_nodes",
]
