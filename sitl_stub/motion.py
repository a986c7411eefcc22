"""Value types of the flight model: events for the ground station, legs, task steps."""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavferry.core.geo import destination
from mavferry.mission.items import mavlink


@dataclass(frozen=True)
class VehicleEvent:
    """Something a ground station is told about, at simulated time ``t_s``.

    ``kind`` is ``reached`` (seq), ``current`` (seq), ``text`` (severity, text),
    ``armed`` / ``disarmed`` or ``mode``.
    """

    t_s: float
    kind: str
    seq: int = -1
    text: str = ""
    severity: int = mavlink.MAV_SEVERITY_INFO


@dataclass(frozen=True)
class Motion:
    """A straight geodesic leg plus a vertical move from ``t0``.

    At constant rates by default. With ``total_s > 0`` (the multicopter model) the
    horizontal part takes exactly ``total_s``: the speed ramps linearly from
    ``v_head`` to ``speed`` over ``t_head``, cruises, and ramps to ``v_tail`` over
    the last ``t_tail`` seconds.
    """

    t0: float
    lat0: float
    lon0: float
    alt0: float
    az_deg: float
    dist_m: float
    alt1: float
    speed: float
    climb: float
    t_head: float = 0.0
    v_head: float = 0.0
    t_tail: float = 0.0
    v_tail: float = 0.0
    total_s: float = 0.0

    def travelled(self, tau: float) -> float:
        """Horizontal distance covered ``tau`` seconds after ``t0`` (m)."""
        if self.speed <= 0:
            return 0.0
        if self.total_s <= 0:
            return min(self.dist_m, self.speed * tau)
        if tau >= self.total_s:
            return self.dist_m
        v, th, tt = self.speed, self.t_head, self.t_tail
        if tau < th:
            return self.v_head * tau + (v - self.v_head) * tau * tau / (2.0 * th)
        s_head = (self.v_head + v) * th / 2.0
        t_tail0 = self.total_s - tt
        if tau < t_tail0:
            return s_head + v * (tau - th)
        x = tau - t_tail0
        s0 = s_head + v * (t_tail0 - th)
        return min(self.dist_m, s0 + v * x - (v - self.v_tail) * x * x / (2.0 * tt))

    def speed_at(self, t: float) -> float:
        """Horizontal speed at simulated time ``t`` (m/s)."""
        tau = t - self.t0
        if not self.moving(t):
            return 0.0
        if self.total_s <= 0:
            return self.speed
        if tau < self.t_head:
            return self.v_head + (self.speed - self.v_head) * tau / self.t_head
        t_tail0 = self.total_s - self.t_tail
        if tau > t_tail0:
            return self.speed - (self.speed - self.v_tail) * (tau - t_tail0) / self.t_tail
        return self.speed

    def at(self, t: float) -> tuple[float, float, float]:
        """(lat, lon, relative alt) at simulated time ``t``."""
        tau = max(0.0, t - self.t0)
        s = self.travelled(tau)
        lat, lon = (
            destination(self.lat0, self.lon0, self.az_deg, s) if s > 0 else (self.lat0, self.lon0)
        )
        dz = self.alt1 - self.alt0
        alt = self.alt0 + math.copysign(min(abs(dz), self.climb * tau), dz)
        return lat, lon, alt

    def moving(self, t: float) -> bool:
        """True while the horizontal part is still under way."""
        if self.total_s > 0:
            return self.dist_m > 0 and 0 <= t - self.t0 < self.total_s
        return self.speed > 0 and self.speed * (t - self.t0) < self.dist_m

    def duration(self, radius_m: float = 0.0) -> float:
        """Seconds until within ``radius_m`` horizontally and at the target altitude
        (the whole ``total_s`` for a shaped leg: the model already has the corner)."""
        if self.total_s > 0:
            th = self.total_s
        else:
            th = max(0.0, self.dist_m - radius_m) / self.speed if self.speed > 0 else 0.0
        tv = abs(self.alt1 - self.alt0) / self.climb if self.climb > 0 else 0.0
        return max(th, tv)


@dataclass(frozen=True)
class Step:
    """One phase of a task: ``goto`` (lat, lon, alt, radius), ``hold`` (seconds), ``land``."""

    kind: str
    lat: float = 0.0
    lon: float = 0.0
    alt: float = 0.0
    radius: float = 0.0
    hold_s: float = 0.0
    next_wp: tuple[float, float] | None = None
    """Multicopter: the waypoint flown to next when this one is flown through."""


def shaped(
    t0: float,
    start: tuple[float, float, float],
    az_deg: float,
    dist_m: float,
    alt1: float,
    climb: float,
    *,
    speed: float,
    total_s: float,
    head_s: float,
    v_head: float,
    tail_s: float,
    v_tail: float,
) -> Motion:
    """A leg of ``dist_m`` that takes ``total_s``: ramps that lose ``head_s`` and ``tail_s``
    against cruising at ``speed`` (from ``v_head``, to ``v_tail``), uniform if they do not fit."""

    def ramp(loss: float, v_end: float) -> tuple[float, float]:
        if loss <= 0:
            return 0.0, speed
        v_end = v_end if speed - v_end > 1e-6 * speed else 0.0
        return 2.0 * loss * speed / (speed - v_end), v_end

    th, vh = ramp(head_s, v_head)
    tt, vt = ramp(tail_s, v_tail)
    lat, lon, alt = start
    if speed <= 0 or (vh + speed) * th / 2 + (vt + speed) * tt / 2 > dist_m or th + tt > total_s:
        uniform = dist_m / total_s if total_s > 0 else 0.0
        return Motion(t0, lat, lon, alt, az_deg, dist_m, alt1, uniform, climb, total_s=total_s)
    return Motion(t0, lat, lon, alt, az_deg, dist_m, alt1, speed, climb, th, vh, tt, vt, total_s)


__all__ = ["Motion", "Step", "VehicleEvent", "shaped"]
