"""The stub's battery: energy integrated over the simulated flight, ArduCopter's monitor.

Power (the SITL quad's, :class:`~mavferry.core.vehicle.VehicleProfile` defaults) is
taken from what the vehicle is doing at each instant, not from the planner's per-leg
rule: level flight draws P(v(t)) at the instantaneous ground speed of the leg's speed
profile (ramps included), a hold or a hover P_hover, the take-off its measured
energy spread over the climb, a descent to the ground the measured landing (plus
RTL's loiter over home) spread over it, the ground 0 W (SITL: 0 A armed at idle).
So a stub flight checks the plan's energy bookkeeping (mavferry.timing.energy)
leg by leg; the truth is ArduCopter SITL (docs/energy.md).

The monitor is ArduPilot's: coulomb counting at the nominal voltage against
``BATT_CAPACITY``; ``BATT_LOW_MAH`` is a *remaining* threshold that latches the
low-battery failsafe ("Battery Failsafe", then ``BATT_FS_LOW_ACT``: 1 LAND,
2 RTL); arming is refused while it is latched; ``MAV_CMD_BATTERY_RESET`` (the
swap) refills the pack and clears it. The pack itself (``--battery-mah``, like
SITL's ``battCapacityAh``; unlimited by default) ends the flight as a crash when
it is empty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavferry.core.vehicle import VehicleProfile

#: Gauss–Legendre nodes and weights on [0, 1] (exact for P(v(t)) on a linear ramp).
_GL = (
    (0.5 - math.sqrt(15.0) / 10.0, 5.0 / 18.0),
    (0.5, 8.0 / 18.0),
    (0.5 + math.sqrt(15.0) / 10.0, 5.0 / 18.0),
)
#: Longest piece of flight integrated at once (s): thresholds are checked this often.
MAX_PIECE_S = 1.0


@dataclass
class Battery:
    """Pack, monitor and failsafe state (module docstring)."""

    profile: VehicleProfile
    pack_mah: float = math.inf
    """The physical pack (``--battery-mah``); inf: SITL's default unlimited one."""
    capacity_mah: float = 3300.0
    """BATT_CAPACITY: what the monitor believes (ArduPilot's default 3300)."""
    low_mah: float = 0.0
    """BATT_LOW_MAH: remaining mAh that triggers the failsafe (0 = off)."""
    fs_low_act: int = 0
    """BATT_FS_LOW_ACT: 0 warn only, 1 LAND, 2 RTL."""
    consumed_j: float = 0.0
    current_a: float = 0.0
    failsafe: bool = False
    crashed: bool = False

    @property
    def voltage_v(self) -> float:
        """Terminal voltage (the nominal one: SITL's unlimited pack stays at 12.6 V)."""
        return self.profile.battery_v

    @property
    def consumed_mah(self) -> float:
        """Coulomb count at the nominal voltage (mAh)."""
        return self.consumed_j / self.voltage_v / 3.6

    @property
    def consumed_wh(self) -> float:
        """Energy drawn (Wh)."""
        return self.consumed_j / 3600.0

    @property
    def remaining_pct(self) -> int:
        """battery_remaining as ArduPilot reports it (0..100, -1 without a capacity)."""
        if self.capacity_mah <= 0:
            return -1
        return max(0, min(100, round(100.0 * (1.0 - self.consumed_mah / self.capacity_mah))))

    def draw(self, power_w: float, seconds: float) -> None:
        """Draw ``power_w`` for ``seconds``."""
        self.current_a = power_w / self.voltage_v
        self.consumed_j += power_w * max(0.0, seconds)

    def draw_speeds(self, speeds_m_s: tuple[float, float, float], seconds: float) -> None:
        """Level flight over ``seconds`` with the speed at the three Gauss–Legendre nodes."""
        p = self.profile
        power = sum(w * p.cruise_power_w(v) for (_, w), v in zip(_GL, speeds_m_s, strict=True))
        self.draw(power, seconds)

    def check(self) -> str | None:
        """What the monitor does now: "crash", "failsafe" (newly latched) or None."""
        if not self.crashed and self.consumed_mah >= self.pack_mah:
            self.crashed = True
            return "crash"
        remaining = self.capacity_mah - self.consumed_mah
        if not self.failsafe and self.low_mah > 0 and remaining < self.low_mah:
            self.failsafe = True
            return "failsafe"
        return None

    def reset(self, percent: float = 100.0) -> None:
        """MAV_CMD_BATTERY_RESET: a fresh pack at ``percent`` of the monitor's capacity."""
        pct = min(100.0, max(0.0, percent)) if math.isfinite(percent) else 100.0
        self.consumed_j = (1.0 - pct / 100.0) * self.capacity_mah * self.voltage_v * 3.6
        self.failsafe = False
        self.crashed = False


def gauss_points(t0: float, t1: float) -> tuple[float, float, float]:
    """The three Gauss–Legendre instants of [t0, t1]."""
    a, b, c = (t0 + x * (t1 - t0) for x, _ in _GL)
    return a, b, c


__all__ = ["MAX_PIECE_S", "Battery", "gauss_points"]
