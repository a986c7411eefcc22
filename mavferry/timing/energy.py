"""Energy of legs and cycles: the battery side of a plan (issue 16).

The power model is the vehicle profile's (:class:`~mavferry.core.vehicle.VehicleProfile`,
defaults = the ArduCopter SITL ``+`` quad): steady level flight at v draws
P(v) = P_hover · (1 + k2·v² + k4·v⁴), and the time a leg loses to acceleration,
corners and holds (the multicopter timing of :mod:`mavferry.timing.legs`) is
charged at hover power::

    E_leg = P(v_eff) · d / v_eff + P_hover · (duration − d / v_eff)

(on a held-out 3-lap SITL mission this predicted every leg within 0.8 % and the
total within 0.1 %; charging only d/v gave −6.7 %). The take-off and the landing
have their own figures (:meth:`VehicleProfile.takeoff_energy_j`,
:meth:`VehicleProfile.land_energy_j`). Energy always follows the multicopter
timing, whatever the plan's ``--kinematics``: the battery belongs to the real
vehicle, and the constant model's point mass is not what drains it. The energy of a
cycle is :meth:`mavferry.timing.flight.FlightModel.cycle_energy`.

In wind (issue 23, :mod:`mavferry.timing.wind`) the fit is read at the air speed:
cruise P(v_air) over d/g, the lost time and holds at P(w), the take-off and landing at
P(w)/P_hover times their still-air power (hovering in a wind w is flying at air speed w).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavferry.core.vehicle import VehicleProfile
from mavferry.core.wind import CALM, Wind
from mavferry.timing import wind as windlaw
from mavferry.timing.legs import LegTiming

#: Joules per watt-hour.
J_PER_WH = 3600.0


def leg_energy_j(profile: VehicleProfile, leg: LegTiming, wind: Wind = CALM) -> float:
    """Energy of one timed leg (J): cruise power over d/v_eff, hover power over the rest
    (in ``wind``: P(v_air) along the leg's track and P(w), module docstring)."""
    hover_w = windlaw.hover_power_w(profile, wind)
    if leg.dist_m <= 0 or leg.speed_m_s <= 0:
        return hover_w * leg.duration_s
    cruise_s = leg.dist_m / leg.speed_m_s
    lost_s = max(0.0, leg.duration_s - cruise_s)
    cruise_w = windlaw.cruise_power_w(profile, wind, leg.speed_m_s, leg.track_az_deg)
    return cruise_w * cruise_s + hover_w * lost_s


def hover_energy_j(profile: VehicleProfile, seconds: float, wind: Wind = CALM) -> float:
    """Energy of a hold of ``seconds`` (J), at P(w) in ``wind``."""
    return windlaw.hover_power_w(profile, wind) * max(0.0, seconds)


@dataclass(frozen=True)
class CycleEnergy:
    """What one lap of a cycle costs the battery (multicopter timing)."""

    lap_wh: float
    lap_s: float
    """Lap time under the multicopter model (s)."""
    capacity_wh: float | None
    """The pack (None: the profile declares none)."""
    usable_wh: float | None
    """The pack less the reserve."""

    @property
    def mean_power_w(self) -> float:
        """Average electrical power over a lap (W)."""
        return self.lap_wh * J_PER_WH / self.lap_s if self.lap_s > 0 else math.nan

    @property
    def endurance_s(self) -> float | None:
        """Time the usable energy lasts flying this cycle (s), take-off and landing excluded."""
        if self.usable_wh is None:
            return None
        return self.usable_wh * J_PER_WH / self.mean_power_w


__all__ = [
    "J_PER_WH",
    "CycleEnergy",
    "hover_energy_j",
    "leg_energy_j",
]
