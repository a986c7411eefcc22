"""A pure interpreter of a mission: which items an ArduPilot vehicle executes, and when.

:func:`execute` walks the items the way ArduPilot's ``AP_Mission::get_next_cmd``
does when it advances the navigation command:

- execution starts at seq 1 (seq 0 is home and is never flown);
- a DO_JUMP is not executed itself; with ``param1`` = target seq and
  ``param2`` = repeat count N it sends execution back to the target while it has
  jumped fewer than N times (each jump counts once), then falls through to the
  next item. The block it closes is therefore flown **N + 1 times in all**;
  N = -1 repeats forever; a target of 0 or past the end ends the mission;
- every other item (NAV or DO) is executed in sequence order.

:func:`timeline` turns that sequence into planned times with the constant-velocity
model the compiler and the stub autopilot share: vertical take-off and descent at
:data:`~mavferry.mission.items.DEFAULT_CLIMB_M_S`, geodesic legs at the current
ground speed (set by DO_CHANGE_SPEED; an altitude change on a leg runs at the
climb rate at the same time, the slower of the two sets the leg's duration), a
hold of ``param1`` seconds at each NAV_WAYPOINT (and NAV_LOITER_TIME), RTL = fly home at the current altitude then descend, LAND = fly to
the item's position (if it has one) then descend.

Under a multicopter flight model the legs follow :mod:`mavferry.core.vehicle`
through :meth:`mavferry.timing.flight.FlightModel.leg` (the stub autopilot's own rule): the
take-off takes the profile's take-off time, a NAV_WAYPOINT without a hold is
flown through when the next NAV item is a NAV_WAYPOINT (post/pre corner
costs), otherwise the vehicle stops there (F, then the hold, then a restart);
RTL and LAND fly their leg from a stop to a stop, then descend at the climb rate.
Each event of a multicopter timeline carries its battery energy (``energy_wh``,
:mod:`mavferry.timing.energy`); the landing's energy follows ArduCopter's measured
descent (:meth:`~mavferry.core.vehicle.VehicleProfile.land_s`, 44 s from 40 m), not
the climb-rate descent of the timeline (16 s), which validation flights keep; RTL adds
its loiter over home (:attr:`~mavferry.core.vehicle.VehicleProfile.rtl_loiter_s`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavferry.core import geo
from mavferry.mission.items import DEFAULT_CLIMB_M_S, Mission, MissionItem, mavlink
from mavferry.timing.energy import J_PER_WH
from mavferry.timing.flight import FlightModel
from mavferry.timing.legs import FlightState

#: ArduPilot's AP_MISSION_JUMP_REPEAT_FOREVER: a DO_JUMP repeat count of -1 never ends.
JUMP_REPEAT_FOREVER = -1

#: Items a DO_JUMP may send execution back to before the interpreter gives up
#: (like ArduPilot's ``max_loops`` guard against jump-only loops).
_MAX_JUMPS_IN_A_ROW = 64


def is_nav(item: MissionItem) -> bool:
    """True for NAV commands (ids below MAV_CMD_NAV_LAST), the ones that move the vehicle."""
    return item.command < mavlink.MAV_CMD_NAV_LAST


def execute(mission: Mission, *, max_items: int = 1_000_000) -> list[int]:
    """Seqs of the items executed in order, DO_JUMPs resolved with ArduPilot semantics.

    Stops at the end of the mission, at an invalid jump target, or after
    ``max_items`` executed items (a repeat-forever jump): the result is then cut.
    """
    items = mission.items
    total = len(items)
    jumps_run: dict[int, int] = {}
    out: list[int] = []
    idx = 1
    jumps_in_a_row = 0
    while idx < total and len(out) < max_items:
        item = items[idx]
        if item.command != mavlink.MAV_CMD_DO_JUMP:
            out.append(idx)
            jumps_in_a_row = 0
            idx += 1
            continue
        jumps_in_a_row += 1
        if jumps_in_a_row > _MAX_JUMPS_IN_A_ROW:
            break
        target = int(item.param1)
        repeat = int(item.param2)
        if target <= 0 or target >= total:
            break
        if repeat == JUMP_REPEAT_FOREVER:
            idx = target
        elif jumps_run.get(idx, 0) < repeat:
            jumps_run[idx] = jumps_run.get(idx, 0) + 1
            idx = target
        else:
            idx += 1
    return out


def nav_sequence(mission: Mission, *, max_items: int = 1_000_000) -> list[int]:
    """Seqs of the NAV items flown in order (the path the vehicle takes)."""
    return [seq for seq in execute(mission, max_items=max_items) if is_nav(mission.items[seq])]


@dataclass(frozen=True)
class ItemEvent:
    """One executed item in the planned timeline (seconds from the start of the take-off)."""

    seq: int
    command: int
    reached_s: float
    """When the item was reached (NAV) or executed (DO)."""
    done_s: float
    """When it completed: after the hold for a waypoint, on touchdown for RTL/LAND."""
    energy_wh: float = 0.0
    """Battery energy of the item (:mod:`mavferry.timing.energy`): its leg and hold, the
    take-off, or the return and landing; multicopter timelines only (0 under constant)."""


@dataclass(frozen=True)
class Timeline:
    """Planned times of every executed item and of the end of the mission."""

    events: tuple[ItemEvent, ...]
    end_s: float

    @property
    def energy_wh(self) -> float:
        """Battery energy of the whole mission (Wh; multicopter timelines only)."""
        return float(sum(ev.energy_wh for ev in self.events))


def timeline(
    mission: Mission,
    *,
    speed_m_s: float,
    climb_m_s: float = DEFAULT_CLIMB_M_S,
    max_items: int = 1_000_000,
    flight: FlightModel | None = None,
) -> Timeline:
    """Planned time of each executed item under ``flight`` (module doc; None: the constant
    model, climbing at ``climb_m_s``).

    ``speed_m_s`` is the ground speed until the first DO_CHANGE_SPEED. The vehicle
    starts on the ground at home; t = 0 is the start of the take-off.
    """
    if speed_m_s <= 0 or climb_m_s <= 0:
        raise ValueError("speed_m_s and climb_m_s must be > 0")
    if flight is not None and flight.kinematics == "multicopter":
        return _timeline_multicopter(mission, speed_m_s, flight, max_items)
    home = mission.home
    lat, lon, alt = home.lat_deg, home.lon_deg, 0.0
    speed = speed_m_s
    t = 0.0
    events: list[ItemEvent] = []
    for seq in execute(mission, max_items=max_items):
        item = mission.items[seq]
        cmd = item.command
        start = t
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            t += abs(item.alt_m - alt) / climb_m_s
            alt = item.alt_m
            events.append(ItemEvent(seq, cmd, t, t))
        elif cmd in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME):
            if _has_position(item):  # ArduPilot: a waypoint at 0,0 means "here"
                d = geo.distance_m(lat, lon, item.lat_deg, item.lon_deg)
                lat, lon = item.lat_deg, item.lon_deg
            else:
                d = 0.0
            t += max(d / speed, abs(item.alt_m - alt) / climb_m_s)
            alt = item.alt_m
            hold = _hold_s(item)
            events.append(ItemEvent(seq, cmd, t, t + hold))
            t += hold
        elif cmd in (mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_NAV_LAND):
            if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                to_lat, to_lon = home.lat_deg, home.lon_deg
            elif item.lat_deg == 0.0 and item.lon_deg == 0.0:  # ArduPilot: land in place
                to_lat, to_lon = lat, lon
            else:
                to_lat, to_lon = item.lat_deg, item.lon_deg
            t += geo.distance_m(lat, lon, to_lat, to_lon) / speed
            reached = t
            t += alt / climb_m_s
            lat, lon, alt = to_lat, to_lon, 0.0
            events.append(ItemEvent(seq, cmd, reached, t))
        else:
            if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0:
                speed = item.param2
            events.append(ItemEvent(seq, cmd, start, start))
    return Timeline(tuple(events), t)


def _hold_s(item: MissionItem) -> float:
    """The hold ArduCopter flies: param1 truncated to whole seconds (0 if not a positive number)."""
    return float(math.floor(item.param1)) if math.isfinite(item.param1) and item.param1 > 0 else 0.0


def _has_position(item: MissionItem) -> bool:
    return item.lat_deg != 0.0 or item.lon_deg != 0.0


def _timeline_multicopter(
    mission: Mission, speed_m_s: float, flight: FlightModel, max_items: int
) -> Timeline:
    """:func:`timeline` under the multicopter model (module docstring)."""
    profile = flight.profile
    home = mission.home
    lat, lon, alt = home.lat_deg, home.lon_deg, 0.0
    speed = speed_m_s
    t = 0.0
    state = FlightState()
    events: list[ItemEvent] = []
    seqs = execute(mission, max_items=max_items)
    items = mission.items
    nav_after: list[int | None] = [None] * len(seqs)  # next NAV seq after position k
    nxt: int | None = None
    for k in range(len(seqs) - 1, -1, -1):
        nav_after[k] = nxt
        if is_nav(items[seqs[k]]):
            nxt = seqs[k]
    wp_cmds = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME)
    for k, seq in enumerate(seqs):
        item = items[seq]
        cmd = item.command
        start = t
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            t += profile.takeoff_s(item.alt_m - alt)
            e_wh = profile.takeoff_energy_j(item.alt_m - alt) * flight.wind_factor / J_PER_WH
            alt = item.alt_m
            state = FlightState()
            events.append(ItemEvent(seq, cmd, t, t, e_wh))
        elif cmd in wp_cmds:
            to = (item.lat_deg, item.lon_deg) if _has_position(item) else (lat, lon)
            hold = _hold_s(item)
            nseq = nav_after[k]
            nitem = items[nseq] if nseq is not None else None
            through = (
                cmd == mavlink.MAV_CMD_NAV_WAYPOINT
                and hold == 0
                and nitem is not None
                and nitem.command == mavlink.MAV_CMD_NAV_WAYPOINT
                and _has_position(nitem)
            )
            nwp = (nitem.lat_deg, nitem.lon_deg) if through and nitem is not None else None
            leg = flight.leg(state, (lat, lon), to, speed, next_wp=nwp, hold_s=hold)
            flown_s = max(leg.duration_s, abs(item.alt_m - alt) / profile.climb_m_s)
            t += flown_s
            e_j = flight.leg_energy_j(leg) + flight.hover_energy_j(flown_s - leg.duration_s)
            e_wh = (e_j + flight.hover_energy_j(hold)) / J_PER_WH
            lat, lon, alt = to[0], to[1], item.alt_m
            state = leg.end
            events.append(ItemEvent(seq, cmd, t, t + hold, e_wh))
            t += hold
        elif cmd in (mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_NAV_LAND):
            if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                to = (home.lat_deg, home.lon_deg)
            else:
                to = (item.lat_deg, item.lon_deg) if _has_position(item) else (lat, lon)
            stop = FlightState(True, state.arrival_az_deg, None, False)
            leg = flight.leg(stop, (lat, lon), to, speed, next_wp=None)
            t += leg.duration_s
            reached = t
            t += alt / profile.climb_m_s
            landing_j = (
                profile.rtl_end_energy_j(alt)
                if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
                else profile.land_energy_j(alt)
            )
            e_wh = (flight.leg_energy_j(leg) + landing_j * flight.wind_factor) / J_PER_WH
            lat, lon, alt = to[0], to[1], 0.0
            state = FlightState()
            events.append(ItemEvent(seq, cmd, reached, t, e_wh))
        else:
            if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0:
                speed = item.param2
            events.append(ItemEvent(seq, cmd, start, start))
    return Timeline(tuple(events), t)


__all__ = [
    "JUMP_REPEAT_FOREVER",
    "ItemEvent",
    "Timeline",
    "execute",
    "is_nav",
    "nav_sequence",
    "timeline",
]
