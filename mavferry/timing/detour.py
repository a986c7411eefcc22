"""Legs bent around no-fly zones under the multicopter law (issue 24).

A leg from node j to node k that :mod:`mavferry.core.airspace` bends through turn points
P_1..P_m is flown as m + 1 segments, each a NAV_WAYPOINT flown through. The mission
interpreter times it segment by segment with :meth:`mavferry.timing.flight.FlightModel.leg`;
the cycle tables (:class:`mavferry.timing.flight.CycleTimes`) need the same figure in one
number per leg, which this module gives:

    straight[j, k] = Σ_r s_r / v_r + Σ_{inner corners r} (pre(θ_r, v_{r-1}) + post(θ_r, v_r))

with s_r the geodesic length of segment r, v_r = v_eff(s_r) its cruise speed and θ_r the
turn angle at P_r; the corners at the nodes themselves stay with the cycle (head and tail
costs) and use the *first* segment's speed leaving j and the *last* one's arriving at k.
For a straight leg this is d / v_eff and both speeds are v_eff, as before.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from mavferry.core import geo
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import VehicleProfile, turn_deg
from mavferry.core.wind import Wind
from mavferry.timing import wind as windlaw


@dataclass(frozen=True)
class LegParts:
    """(N, N) arrays of every leg j→k (module docstring); the last two only for bent legs."""

    straight_s: np.ndarray
    """The straight part: Σ s_r / v_r plus the inner corners (d / v_eff for a straight leg)."""
    v_depart_m_s: np.ndarray
    """v_eff of the first segment (leaving j)."""
    v_arrive_m_s: np.ndarray
    """v_eff of the last segment (arriving at k)."""
    cruise_s: np.ndarray
    """A bent leg's time at cruise, Σ s_r / v_r (its inner corners left out); NaN for a
    straight leg (d / v_eff, the caller's)."""
    cruise_j: np.ndarray
    """A bent leg's cruise energy Σ P(v_air,r) · s_r / v_r (J), each segment at its own
    ground speed and track in the wind (:func:`mavferry.timing.wind.cruise_power_w`); NaN
    for a straight leg (one speed and one track: the caller's)."""


def leg_parts(sc: Scenario, p: VehicleProfile, wind: Wind, speed: np.ndarray) -> LegParts:
    """The :class:`LegParts` of every leg; ``speed`` is v_eff of the straight legs (the cruise
    matrix in ``wind``); a bent leg's segments are flown at their own v_eff in ``wind``
    (:func:`mavferry.timing.wind.cruise_m_s`) and charged at their own air speed."""
    n = sc.n
    dist = sc.distance_m
    v = sc.uav.speed_m_s
    straight = np.divide(dist, speed, out=np.zeros((n, n)), where=dist > 0)
    v_dep, v_arr = speed.copy(), speed.copy()
    cruise_s, cruise_j = np.full((n, n), np.nan), np.full((n, n), np.nan)
    if sc.geometry is None:
        return LegParts(straight, v_dep, v_arr, cruise_s, cruise_j)
    for j in range(n):
        for k in range(n):
            turns = sc.leg_turns(j, k) if j != k else ()
            if not turns:
                continue
            pts = [(sc.nodes[j].lat_deg, sc.nodes[j].lon_deg), *turns]
            pts.append((sc.nodes[k].lat_deg, sc.nodes[k].lon_deg))
            segs = [geo.inverse(*a, *b) for a, b in itertools.pairwise(pts)]
            vs = [windlaw.cruise_m_s(p, wind, v, s[2], s[0]) for s in segs]
            for r, (s, vr) in enumerate(zip(segs, vs, strict=True)):
                if vr <= 0:  # a segment the wind stops: refused, never timed as 0 s
                    leg = f"{sc.ids[j]}→{sc.ids[k]} (segment {r + 1} of {len(segs)})"
                    raise windlaw.refuse_unflyable(p, wind, v, s[0], leg, where=str(sc.source))
            seg_s = [s[2] / vr for s, vr in zip(segs, vs, strict=True)]
            cruise_s[j, k] = t = sum(seg_s)
            cruise_j[j, k] = sum(
                windlaw.cruise_power_w(p, wind, vr, s[0]) * ts
                for s, vr, ts in zip(segs, vs, seg_s, strict=True)
            )
            for r in range(1, len(segs)):
                theta = turn_deg((segs[r - 1][1] + 180.0) % 360.0, segs[r][0])
                t += p.pre_s(theta, vs[r - 1]) + p.post_s(theta, vs[r])
            straight[j, k], v_dep[j, k], v_arr[j, k] = t, vs[0], vs[-1]
    return LegParts(straight, v_dep, v_arr, cruise_s, cruise_j)


__all__ = ["LegParts", "leg_parts"]
