"""The wind leg law (issue 23): ground speed, air speed and power of a leg in a steady wind.

Per leg the ground track is fixed (the waypoint controller holds the line). With the wind
split into a tailwind ``w_t`` along the track and a crosswind ``w_c`` across it
(:meth:`mavferry.core.wind.Wind.components`), a vehicle flying ground speed ``g`` along the
track moves through the air at (the wind triangle)::

    v_air(g) = sqrt((g - w_t)² + w_c²)

The vehicle holds its commanded ground speed ``v_c`` where it can; its air speed is
limited by the lean-angle limit ANGLE_MAX against the frame's drag: nose-on that is the
profile's still-air cap ``V0`` (:attr:`~mavferry.core.vehicle.VehicleProfile.cap_m_s`,
where air speed is ground speed), and with the flow at β off the nose (the copter faces
along its track) ``V(β) = V0 / h(β)^e``, h = cos⁴β + sin⁴β (:data:`DRAG_ANISOTROPY`,
measured: a ``+`` quad is faster with the air on a diagonal). The fastest ground speed
along the track has the air velocity cancel the crosswind, V(β)·sin β = |w_c|::

    g_max = w_t + V(β)·cos β               (isotropic: w_t + sqrt(V0² − w_c²); needs |w_c| < V0)

and the leg is flown at ``g = min(v_c, g_max)``; corners, starts and stops keep today's
law at that speed (:mod:`mavferry.timing.legs`). A leg with ``g_max`` below
:data:`MIN_GROUND_SPEED_M_S` cannot be flown (:func:`refusal`).

``Wind.any_direction`` (``--wind 8@any``) plans each leg for its own worst direction: a
headwind (``g_max = V - w`` is the least over directions, and so is ``g`` and the most
air speed per metre), so no single wind of that speed makes any leg slower or dearer
than planned.

Energy (:func:`cruise_power_w`): the still-air fit P(v) of
:class:`~mavferry.core.vehicle.VehicleProfile` was measured where air speed = ground
speed, so in wind the cruise is charged P(v_air) over d/g, and the time lost to
accelerations, corners and holds at P(w): hovering in a wind of speed w is flying at
air speed w.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from functools import cache

import numpy as np

from mavferry.core import geo
from mavferry.core.errors import MavferryError
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.core.wind import Wind

#: The slowest ground speed a leg is planned at (m/s): slower, a 400 m leg takes seven
#: minutes, the waypoint controller creeps, and the plan is refused instead.
MIN_GROUND_SPEED_M_S = 1.0


def components(wind: Wind, track_az_deg: float) -> tuple[float, float]:
    """(tailwind, crosswind) on a track (m/s); under ``any_direction`` a headwind of the
    full speed (the worst direction for every leg, module docstring)."""
    if wind.calm:
        return 0.0, 0.0
    if wind.any_direction:
        return -wind.speed_m_s, 0.0
    return wind.components(track_az_deg)


#: Drag anisotropy of the ``+`` quad flying nose along its track (WP_YAW_BEHAV 2): its top
#: air speed at angle β between the air flow and the nose is V(β) = V0·h(β)^(−e), with
#: h = cos⁴β + sin⁴β (1 nose-on or side-on, ½ at 45°) and V0 the still-air cap. Measured on
#: ArduCopter SITL (docs/wind.md): 1500 m legs into an 8 m/s headwind flew 2.08 m/s over
#: the ground (V(0°) = 10.08 ≈ the 10.05 cap), across it 8.04 m/s (V(45°) = 11.34): e = 0.174.
DRAG_ANISOTROPY = 0.174


def drag_shape(beta_rad: float) -> float:
    """h(β)^e: the drag of air meeting the frame at β over its drag nose-on (≤ 1)."""
    c, s = math.cos(beta_rad), math.sin(beta_rad)
    return float((c**4 + s**4) ** DRAG_ANISOTROPY)


def top_air_speed_m_s(air_cap_m_s: float, beta_rad: float) -> float:
    """V(β) = V0 / h(β)^e: the most air speed at ``beta_rad`` off the nose (module docstring)."""
    return air_cap_m_s / drag_shape(beta_rad)


def max_ground_speed_m_s(air_cap_m_s: float, wind: Wind, track_az_deg: float) -> float:
    """The fastest ground speed along the track at full lean (−inf where none).

    With the air flow at β off the track, the air velocity is V(β)·(cos β, sin β) in track
    axes and must cancel the crosswind: V(β)·sin β = |w_c| (solved for β by bisection),
    then g_max = w_t + V(β)·cos β. With no anisotropy this is w_t + sqrt(V² − w_c²)."""
    w_t, w_c = components(wind, track_az_deg)
    if math.isinf(air_cap_m_s):
        return math.inf
    c = abs(w_c)
    if c >= air_cap_m_s:  # V(90°) = V0: a crosswind of the cap leaves nothing for the track
        return -math.inf
    lo, hi = 0.0, math.pi / 2
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if top_air_speed_m_s(air_cap_m_s, mid) * math.sin(mid) < c else (lo, mid)
    beta = (lo + hi) / 2
    return w_t + top_air_speed_m_s(air_cap_m_s, beta) * math.cos(beta)


def ground_speed_m_s(
    commanded_m_s: float, air_cap_m_s: float, wind: Wind, track_az_deg: float
) -> float:
    """g = min(commanded, g_max): the cruise ground speed of a long leg (m/s)."""
    return min(commanded_m_s, max_ground_speed_m_s(air_cap_m_s, wind, track_az_deg))


def air_speed_m_s(ground_m_s: float, wind: Wind, track_az_deg: float) -> float:
    """v_air = sqrt((g − w_t)² + w_c²) at ground speed ``ground_m_s`` on the track."""
    w_t, w_c = components(wind, track_az_deg)
    return math.hypot(ground_m_s - w_t, w_c)


def hover_power_w(profile: VehicleProfile, wind: Wind) -> float:
    """Power to hold position (or to lose time at a corner) in ``wind``: P(w) (W)."""
    return profile.cruise_power_w(wind.speed_m_s) if not wind.calm else profile.hover_power_w


def wind_factor(profile: VehicleProfile, wind: Wind) -> float:
    """P(w) / P_hover: what the wind adds to the take-off, the landing and RTL's loiter."""
    return hover_power_w(profile, wind) / profile.hover_power_w


def cruise_power_w(
    profile: VehicleProfile, wind: Wind, ground_m_s: float, track_az_deg: float
) -> float:
    """Steady flight at ground speed ``ground_m_s`` along the track: P(v_air) (W). The fit
    read at the air speed itself, whatever the flow's angle to the nose: on the SITL's
    crosswind legs this was within 0.2 % of BATTERY_STATUS, reading it at the speed of the
    same drag (v_air·h(β)^e) 4.6 % low (docs/wind.md)."""
    return profile.cruise_power_w(air_speed_m_s(ground_m_s, wind, track_az_deg))


@cache
def _uncapped(profile: VehicleProfile) -> VehicleProfile:
    """The profile without its cap: the cap is on air speed, applied by :func:`cruise_m_s`."""
    return dataclasses.replace(profile, speed_cap_m_s=math.inf)


def cruise_m_s(
    profile: VehicleProfile, wind: Wind, commanded_m_s: float, dist_m: float, track_az_deg: float
) -> float:
    """v_eff of a leg in wind: g = min(commanded, g_max), then lowered where the leg is too
    short for a full start and stop (:meth:`VehicleProfile.cruise_m_s`). In calm air this
    is :meth:`VehicleProfile.cruise_m_s` itself."""
    if wind.calm:
        return profile.cruise_m_s(commanded_m_s, dist_m)
    g = ground_speed_m_s(commanded_m_s, profile.cap_m_s, wind, track_az_deg)
    return _uncapped(profile).cruise_m_s(max(g, 0.0), dist_m)


def azimuths_deg(scenario: Scenario) -> np.ndarray:
    """(N, N) forward azimuth of the track from node i to node j (degrees true)."""
    n = scenario.n
    az = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i != j:
                a = scenario.nodes[i]
                b = scenario.nodes[j]
                az[i, j] = geo.inverse(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)[0]
    return az


def leg_refusal(
    profile: VehicleProfile,
    wind: Wind,
    commanded_m_s: float,
    track_az_deg: float,
    leg: str,
) -> str | None:
    """Why the leg ``leg`` (e.g. ``A→B``) cannot be flown in ``wind`` (None: it can)."""
    if wind.calm:
        return None
    cap = profile.cap_m_s
    g_max = max_ground_speed_m_s(cap, wind, track_az_deg)
    if g_max >= min(MIN_GROUND_SPEED_M_S, commanded_m_s):
        return None
    w_t, w_c = components(wind, track_az_deg)
    need = air_speed_m_s(min(commanded_m_s, MIN_GROUND_SPEED_M_S), wind, track_az_deg)
    return (
        f"leg {leg} (track {track_az_deg:03.0f}°) in wind {wind.words}: headwind "
        f"{-w_t:.1f} m/s, crosswind {abs(w_c):.1f} m/s; even {MIN_GROUND_SPEED_M_S:g} m/s over "
        f"the ground needs {need:.1f} m/s of air speed and the vehicle tops out at "
        f"{cap:.2f} m/s (ANGLE_MAX {profile.angle_max_deg:g}°)"
    )


def wind_note(wind: Wind, kinematics: str) -> str | None:
    """The line that says what a wind does to a plan of ``kinematics`` (None in calm air)."""
    if wind.calm:
        return None
    if kinematics == "constant":
        return (
            f"wind {wind.words}: the constant model's point mass holds its ground speed in any "
            "wind, so only the energy figures see it (--kinematics multicopter plans the legs "
            "for it)"
        )
    return f"planned for wind {wind.words} (docs/wind.md)"


class WindRefusal(MavferryError):
    """A plan the vehicle cannot fly in the planned wind (exit 2, before take-off)."""


def _tracks(scenario: Scenario) -> list[tuple[float, str]]:
    """(azimuth, name) of every track a plan may fly: each node-to-node leg (segment by
    segment where :meth:`~mavferry.core.scenario.Scenario.leg_turns` bends it around a zone),
    and the legs from home to each node (the approach) and back (RTL); index ``n`` is home."""
    n = scenario.n
    names = [*scenario.ids, "home"]
    where = [(x.lat_deg, x.lon_deg) for x in scenario.nodes]
    where.append((scenario.home_lat_deg, scenario.home_lon_deg))
    out: list[tuple[float, str]] = []
    for i in range(n + 1):
        for j in range(n + 1):
            if i == j or (i == n and j == n):
                continue
            pts = [where[i], *scenario.leg_turns(i, j), where[j]]
            segs = [geo.inverse(*a, *b) for a, b in itertools.pairwise(pts)]
            segs = [s for s in segs if s[2] > 0]
            for r, s in enumerate(segs):
                part = f" (segment {r + 1} of {len(segs)})" if len(segs) > 1 else ""
                out.append((float(s[0]), f"{names[i]}→{names[j]}{part}"))
    return out


def refusal_error(where: str, why: str) -> WindRefusal:
    """The one-line WindRefusal of a leg ``why`` (:func:`leg_refusal`) in ``where``."""
    return WindRefusal(f"{where}: refused before take-off: {why}")


def refuse_unflyable(
    profile: VehicleProfile,
    wind: Wind,
    commanded_m_s: float,
    track_az_deg: float,
    leg: str,
    *,
    where: str,
) -> WindRefusal:
    """The WindRefusal of a leg timed at no ground speed (g ≤ 0): a place that times legs
    raises it rather than timing the leg as 0 s or leaving it out."""
    why = leg_refusal(profile, wind, commanded_m_s, track_az_deg, leg)
    return refusal_error(where, why or f"leg {leg}: no ground speed in wind {wind.words}")


def check_legs(
    scenario: Scenario, profile: VehicleProfile | None = None, wind: Wind | None = None
) -> None:
    """WindRefusal naming the worst leg the vehicle cannot fly in ``wind`` (default the
    scenario's): a plan must be able to fly every leg it may choose, the segments of a leg
    bent around a zone and the legs to and from home (approach, RTL) included (:func:`_tracks`)."""
    wind = scenario.wind if wind is None else wind
    if wind.calm:
        return
    p = profile if profile is not None else scenario.vehicle
    worst: tuple[float, float, str] | None = None
    for az, leg in _tracks(scenario):
        g = max_ground_speed_m_s(p.cap_m_s, wind, az)
        if worst is None or g < worst[0]:
            worst = (g, az, leg)
    if worst is None:
        return
    why = leg_refusal(p, wind, scenario.uav.speed_m_s, worst[1], worst[2])
    if why is not None:
        raise refusal_error(str(scenario.source), why)


__all__ = [
    "DRAG_ANISOTROPY",
    "MIN_GROUND_SPEED_M_S",
    "WindRefusal",
    "air_speed_m_s",
    "azimuths_deg",
    "check_legs",
    "components",
    "cruise_m_s",
    "cruise_power_w",
    "drag_shape",
    "ground_speed_m_s",
    "hover_power_w",
    "leg_refusal",
    "max_ground_speed_m_s",
    "refusal_error",
    "refuse_unflyable",
    "top_air_speed_m_s",
    "wind_factor",
    "wind_note",
]
