"""The wind a plan is made for (issue 23): ``[wind]`` in a scenario, ``--wind SPEED@FROM``.

A :class:`Wind` is a steady horizontal wind at the mission's altitude: its speed and the
direction it blows **from**, degrees true, clockwise from north, as in a METAR
(``from_deg = 270`` is a westerly: it pushes the vehicle east). ``any_direction`` is
the robust choice (``--wind 8@any``): every leg is planned at the direction that is worst
for it (:mod:`mavferry.timing.wind`). ``gust_m_s`` is the gust speed an operator reads
in a METAR (``27008G15KT``); it is carried into the report, and the leg law plans for
the mean wind (a gust lasts seconds; a leg lasts a minute).

Conventions of the outside world (checked in ArduPilot's source, docs/wind.md):
ArduPilot's ``SIM_WIND_DIR`` is "direction simulated wind is coming from (true deg)",
and its ``WIND`` message's ``direction`` is ``degrees(atan2(-wind.y, -wind.x))`` of the
NED wind velocity: also the direction it comes from, in (-180, 180]. Both are
``from_deg`` here once wrapped to [0, 360).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from mavferry.core.errors import MavferryError

#: The most wind mavferry plans for (m/s): a hurricane's; no multicopter flies near it.
MAX_WIND_M_S = 60.0

WindSource = Literal["calm", "scenario", "option", "vehicle"]


@dataclass(frozen=True)
class Wind:
    """A steady wind: ``speed_m_s`` from ``from_deg`` (true), or from any direction."""

    speed_m_s: float = 0.0
    from_deg: float = 0.0
    """Where it blows from, degrees true in [0, 360) (meaningless when ``any_direction``)."""
    any_direction: bool = False
    """Plan every leg for its own worst direction (``--wind SPEED@any``)."""
    gust_m_s: float | None = None
    source: WindSource = "calm"
    """Where the figure came from: ``[wind]``, ``--wind``, the vehicle's WIND message."""

    @property
    def calm(self) -> bool:
        """No wind: every figure is the still-air one."""
        return self.speed_m_s <= 0.0

    @property
    def to_deg(self) -> float:
        """The direction the air moves towards (degrees true)."""
        return (self.from_deg + 180.0) % 360.0

    def components(self, track_az_deg: float) -> tuple[float, float]:
        """(tailwind, crosswind) along a ground track of azimuth ``track_az_deg`` (m/s):
        the wind velocity's projections on the track and on its normal (a headwind is a
        negative tailwind)."""
        rel = math.radians(self.to_deg - track_az_deg)
        return self.speed_m_s * math.cos(rel), self.speed_m_s * math.sin(rel)

    @property
    def words(self) -> str:
        """``calm``, ``8 m/s from 270°``, ``8 m/s from any direction``, ``+ gusts 12 m/s``."""
        if self.calm:
            return "calm"
        where = "any direction" if self.any_direction else f"{self.from_deg:03.0f}°"
        gust = f", gusts {self.gust_m_s:g} m/s" if self.gust_m_s else ""
        return f"{self.speed_m_s:g} m/s from {where}{gust}"

    def to_json(self) -> dict[str, object]:
        """The planned wind for a report's JSON."""
        return {
            "speed_m_s": self.speed_m_s,
            "from_deg": None if self.any_direction else self.from_deg,
            "any_direction": self.any_direction,
            "gust_m_s": self.gust_m_s,
            "source": self.source,
            "words": self.words,
        }


CALM = Wind()


class WindError(MavferryError):
    """A wind figure mavferry cannot use (exit 2)."""


def make_wind(
    speed_m_s: float,
    from_deg: float | None,
    *,
    gust_m_s: float | None = None,
    source: WindSource,
    where: str,
) -> Wind:
    """A validated :class:`Wind` (``from_deg`` None: any direction); WindError naming
    ``where`` for a figure out of range."""
    for name, x in (("speed", speed_m_s), ("gust", gust_m_s), ("direction", from_deg)):
        if x is not None and not math.isfinite(x):
            raise WindError(f"{where}: the wind {name} {x} is not finite")
    if not 0.0 <= speed_m_s <= MAX_WIND_M_S:
        raise WindError(f"{where}: wind speed {speed_m_s:g} m/s is outside [0, {MAX_WIND_M_S:g}]")
    if from_deg is not None and not 0.0 <= from_deg <= 360.0:
        raise WindError(f"{where}: wind direction {from_deg:g}° is outside [0, 360] (degrees true)")
    if gust_m_s is not None and not speed_m_s <= gust_m_s <= MAX_WIND_M_S:
        raise WindError(
            f"{where}: gust {gust_m_s:g} m/s must be between the wind speed {speed_m_s:g} "
            f"and {MAX_WIND_M_S:g} m/s"
        )
    if speed_m_s == 0.0:
        return Wind(gust_m_s=gust_m_s, source=source if gust_m_s else "calm")
    return Wind(
        speed_m_s=float(speed_m_s),
        from_deg=0.0 if from_deg is None else float(from_deg) % 360.0,
        any_direction=from_deg is None,
        gust_m_s=gust_m_s,
        source=source,
    )


def parse_wind_option(text: str, *, where: str = "--wind") -> Wind | Literal["vehicle"]:
    """``--wind``: ``SPEED@FROM`` (m/s, degrees true it blows from), ``SPEED@any``,
    ``calm`` / ``0``, or ``vehicle`` (read the autopilot's WIND estimate with --connect)."""
    s = text.strip().lower()
    if s == "vehicle":
        return "vehicle"
    if s in ("calm", "0", "0.0"):
        return CALM
    speed_s, sep, dir_s = s.partition("@")
    if not sep:
        raise WindError(
            f"{where} {text!r}: expected SPEED@FROM (m/s @ degrees true it blows from, e.g. "
            "8@270), SPEED@any, calm or vehicle"
        )
    try:
        speed = float(speed_s)
        from_deg = None if dir_s == "any" else float(dir_s)
    except ValueError:
        raise WindError(
            f"{where} {text!r}: SPEED and FROM must be numbers (e.g. 8@270 or 8@any)"
        ) from None
    return make_wind(speed, from_deg, source="option", where=f"{where} {text!r}")


def wind_of_vehicle(direction_deg: float, speed_m_s: float, *, where: str) -> Wind:
    """The wind of an ArduPilot ``WIND`` message (direction it comes from, (-180, 180])."""
    return make_wind(
        round(float(speed_m_s), 2), float(direction_deg) % 360.0, source="vehicle", where=where
    )


__all__ = [
    "CALM",
    "MAX_WIND_M_S",
    "Wind",
    "WindError",
    "make_wind",
    "parse_wind_option",
    "wind_of_vehicle",
]
