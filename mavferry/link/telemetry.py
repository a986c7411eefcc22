"""Telemetry events a :class:`~mavferry.link.driver.VehicleLink` yields, in vehicle time.

``time_s`` is the vehicle's clock (``time_boot_ms`` of the latest stamped message).
"""

from __future__ import annotations

from dataclasses import dataclass

from mavferry.mission.items import mavlink

#: ArduCopter's custom mode numbers (the modes the link switches to).
COPTER_MODES = {
    "STABILIZE": mavlink.COPTER_MODE_STABILIZE,
    "GUIDED": mavlink.COPTER_MODE_GUIDED,
    "AUTO": mavlink.COPTER_MODE_AUTO,
    "LOITER": mavlink.COPTER_MODE_LOITER,
    "RTL": mavlink.COPTER_MODE_RTL,
    "LAND": mavlink.COPTER_MODE_LAND,
}


@dataclass(frozen=True)
class VehicleStatus:
    """From a HEARTBEAT: mode name (or number), armed flag, MAV_STATE."""

    time_s: float
    mode: str
    armed: bool
    system_status: int


@dataclass(frozen=True)
class ItemReached:
    """MISSION_ITEM_REACHED: item ``seq`` completed at vehicle time ``time_s``."""

    time_s: float
    seq: int


@dataclass(frozen=True)
class MissionCurrent:
    """MISSION_CURRENT: the item being executed, and the mission's item count."""

    time_s: float
    seq: int
    total: int


@dataclass(frozen=True)
class Position:
    """GLOBAL_POSITION_INT: degrees and metres above home."""

    time_s: float
    lat_deg: float
    lon_deg: float
    rel_alt_m: float


@dataclass(frozen=True)
class StatusText:
    """STATUSTEXT from the vehicle."""

    time_s: float
    severity: int
    text: str


TelemetryEvent = VehicleStatus | ItemReached | MissionCurrent | Position | StatusText


def mode_name(custom_mode: int) -> str:
    """ArduCopter mode name for a custom mode number (the number if unknown)."""
    for name, number in COPTER_MODES.items():
        if number == custom_mode:
            return name
    entry = mavlink.enums["COPTER_MODE"].get(custom_mode)
    return entry.name.removeprefix("COPTER_MODE_") if entry else str(custom_mode)
