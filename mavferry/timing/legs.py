"""The state a leg is flown from and the figures of one timed leg (the flight model's vocabulary).

The leg law itself is :meth:`mavferry.timing.flight.FlightModel.leg`: the mission
interpreter (:func:`mavferry.mission.interpret.timeline`) and the stub autopilot
both call it, so a stub flight and its plan agree by construction.
:func:`leg_geometry` is the part of a leg both models share (geodesic azimuths,
distance, the turn angle at its end).
"""

from __future__ import annotations

from dataclasses import dataclass

from mavferry.core import geo
from mavferry.core.vehicle import turn_deg

#: A leg shorter than this (m) is reached at once and leaves the vehicle's state as it was.
DEGENERATE_M = 0.01


@dataclass(frozen=True)
class FlightState:
    """How the vehicle is at the waypoint it just reached (or at the end of the take-off)."""

    stopped: bool = True
    """At a standstill: after the take-off, a hold, or a final stop."""
    arrival_az_deg: float | None = None
    """Direction of travel when it reached the waypoint (None after the take-off)."""
    turn_deg: float | None = None
    """Turn angle of the corner it is flying through (its post part is still due)."""
    after_hold: bool = False


@dataclass(frozen=True)
class LegTiming:
    """One timed leg: duration (reach to reach, hold excluded) and its speed profile."""

    duration_s: float
    dist_m: float
    speed_m_s: float
    """Cruise speed flown (v_eff under multicopter)."""
    head_s: float
    tail_s: float
    head_speed_m_s: float
    """Speed at the start of the leg (0 from a stop, the corner speed flying through)."""
    tail_speed_m_s: float
    end: FlightState
    track_az_deg: float = 0.0
    """Azimuth of the ground track (degrees true): where the wind meets the leg (issue 23)."""


@dataclass(frozen=True)
class LegGeometry:
    """Where a leg goes: initial azimuth, direction of travel on arrival, length, and the
    turn angle at its end (None: the vehicle stops there)."""

    az_out_deg: float
    arrival_az_deg: float
    dist_m: float
    tail_theta_deg: float | None


def leg_geometry(
    start: tuple[float, float], wp: tuple[float, float], next_wp: tuple[float, float] | None
) -> LegGeometry:
    """The geometry of the leg ``start`` → ``wp`` (lat, lon), flown through towards ``next_wp``
    (None: it stops at ``wp``)."""
    az_out, back, dist = geo.inverse(*start, *wp)
    arrival = (back + 180.0) % 360.0
    tail_theta: float | None = None
    if next_wp is not None:
        az_next, _, d_next = geo.inverse(*wp, *next_wp)
        if d_next > DEGENERATE_M:
            tail_theta = turn_deg(arrival, az_next)
    return LegGeometry(az_out, arrival, dist, tail_theta)


__all__ = ["DEGENERATE_M", "FlightState", "LegGeometry", "LegTiming", "leg_geometry"]
