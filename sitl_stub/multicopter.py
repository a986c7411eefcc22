"""The stub's multicopter legs: motion shaped to the planner's timing (``--kinematics multicopter``).

Each leg is timed by :meth:`mavferry.timing.flight.FlightModel.leg` (the rule of the
planner's timeline, so a stub flight reproduces the plan) and flown as a
:func:`sitl_stub.motion.shaped` motion that takes exactly that time; a take-off
takes :meth:`mavferry.core.vehicle.VehicleProfile.takeoff_s`.
"""

from __future__ import annotations

from mavferry.core.geo import inverse
from mavferry.core.vehicle import VehicleProfile
from mavferry.core.wind import CALM, Wind
from mavferry.timing.flight import MulticopterFlight
from mavferry.timing.legs import DEGENERATE_M, FlightState
from sitl_stub.motion import Motion, Step, shaped


def multicopter_leg(
    t: float,
    profile: VehicleProfile,
    flight: FlightState,
    step: Step,
    here: tuple[float, float, float],
    *,
    prev_az_deg: float,
    speed_m_s: float,
    climb_m_s: float,
    wind: Wind = CALM,
) -> tuple[Motion, float, FlightState]:
    """(motion, duration s, state at the end) of a ``goto`` or ``takeoff`` step from ``here``
    (in ``wind``: the planner's wind leg law, :mod:`mavferry.timing.wind`)."""
    lat, lon, alt = here
    dz = step.alt - alt
    if step.kind == "takeoff":
        total = profile.takeoff_s(dz) if dz > 0 else abs(dz) / climb_m_s
        climb = abs(dz) / total if total > 0 else climb_m_s
        return (
            Motion(t, lat, lon, alt, prev_az_deg, 0.0, step.alt, 0.0, climb),
            total,
            FlightState(),
        )
    leg = MulticopterFlight(profile, wind).leg(
        flight, (lat, lon), (step.lat, step.lon), speed_m_s, next_wp=step.next_wp,
        hold_s=step.hold_s,
    )  # fmt: skip
    az, _, dist = inverse(lat, lon, step.lat, step.lon)
    if dist < 1e-6:
        az = prev_az_deg
    total = max(leg.duration_s, abs(dz) / climb_m_s)
    if leg.dist_m <= DEGENERATE_M or total <= 0:
        return Motion(t, lat, lon, alt, az, dist, step.alt, 0.0, climb_m_s), total, leg.end
    motion = shaped(
        t, (lat, lon, alt), az, dist, step.alt, climb_m_s,
        speed=leg.speed_m_s, total_s=total, head_s=leg.head_s + total - leg.duration_s,
        v_head=leg.head_speed_m_s, tail_s=leg.tail_s, v_tail=leg.tail_speed_m_s,
    )  # fmt: skip
    return motion, total, leg.end


__all__ = ["multicopter_leg"]
