"""Value types of the flight model: events for the ground station, legs, task steps."""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavferry.geo import destination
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
    """A straight geodesic leg plus a vertical move, both at constant rates from ``t0``."""

    t0: float
    lat0: float
    lon0: float
    alt0: float
    az_deg: float
    dist_m: float
    alt1: float
    speed: float
    climb: float

    def at(self, t: float) -> tuple[float, float, float]:
        """(lat, lon, relative alt) at simulated time ``t``."""
        tau = max(0.0, t - self.t0)
        s = min(self.dist_m, self.speed * tau) if self.speed > 0 else 0.0
        lat, lon = (
            destination(self.lat0, self.lon0, self.az_deg, s) if s > 0 else (self.lat0, self.lon0)
        )
        dz = self.alt1 - self.alt0
        alt = self.alt0 + math.copysign(min(abs(dz), self.climb * tau), dz)
        return lat, lon, alt

    def moving(self, t: float) -> bool:
        """True while the horizontal part is still under way."""
        return self.speed > 0 and self.speed * (t - self.t0) < self.dist_m

    def duration(self, radius_m: float = 0.0) -> float:
        """Seconds until within ``radius_m`` horizontally and at the target altitude."""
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


__all__ = ["Motion", "Step", "VehicleEvent"]
