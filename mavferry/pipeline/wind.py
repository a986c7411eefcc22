"""``--wind vehicle``: plan for the wind the autopilot itself estimates (issue 23).

ArduPilot sends ``WIND`` (id 168): ``direction`` = degrees(atan2(−wind.y, −wind.x)) of its
NED wind velocity, i.e. where the wind comes **from**, in (−180, 180], and ``speed`` in the
ground plane (docs/wind.md). This asks for one (MAV_CMD_REQUEST_MESSAGE, and a 1 Hz stream: the SITL ArduCopter
answers the stream, not the request) and waits for it.
An autopilot that sends none is refused in one line; so is a zero estimate from a vehicle
whose estimator does not estimate wind (ArduCopter without an airspeed sensor or drag
fusion, ``EK3_DRAG_BCOEF_X/Y = 0``, reports 0 m/s whatever the wind): planning for calm
air on a figure that cannot see the wind would be a silent fallback.
"""

from __future__ import annotations

import contextlib
import time

from mavferry.core.errors import MavferryError
from mavferry.core.wind import Wind, wind_of_vehicle
from mavferry.link.driver import VehicleLink
from mavferry.mission.items import mavlink

#: How long to wait for the WIND message (s of wall time).
WIND_WAIT_S = 5.0


def read_vehicle_wind(link: VehicleLink, *, wait_s: float = WIND_WAIT_S) -> Wind:
    """The wind of the vehicle's ``WIND`` message (MavferryError, exit 2: none came, or a
    zero estimate, module docstring)."""
    link.wind = None
    with contextlib.suppress(MavferryError):  # once, and streamed (ArduCopter streams it)
        link.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_WIND)
    with contextlib.suppress(MavferryError):
        link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_WIND, 1e6)
    deadline = time.monotonic() + wait_s
    while link.wind is None and time.monotonic() < deadline:
        link.pump(0.05)
    where = f"--wind vehicle ({link.url})"
    if link.wind is None:
        raise MavferryError(
            f"{where}: the vehicle sent no WIND message within {wait_s:g} s; give the wind "
            "as --wind SPEED@FROM"
        )
    direction, speed = link.wind
    if speed <= 0.0:
        raise MavferryError(
            f"{where}: the vehicle's wind estimate is 0 m/s: its estimator may not see the wind "
            "(ArduCopter estimates it only with an airspeed sensor or drag fusion, "
            "EK3_DRAG_BCOEF_X/Y); give it as --wind SPEED@FROM (or --wind calm)"
        )
    return wind_of_vehicle(direction, speed, where=where)


def vehicle_wind(url: str, *, timeout_s: float = 15.0) -> Wind:
    """Connect to ``url`` and read its wind estimate (:func:`read_vehicle_wind`)."""
    with VehicleLink.connect(url, timeout=timeout_s) as link:
        return read_vehicle_wind(link)


__all__ = ["WIND_WAIT_S", "read_vehicle_wind", "vehicle_wind"]
