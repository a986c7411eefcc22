"""The mission model: frozen dataclasses in degrees and metres, and the one place
that turns a mission into MAVLink wire items and back.

Commands and frames are pymavlink's named constants (``mavlink.MAV_CMD_NAV_WAYPOINT``),
taken from the ArduPilot dialect module explicitly rather than through
``mavutil``'s process-global dialect.

Wire conventions (ArduPilot): seq 0 is home; ``_INT`` messages carry
``round(lat_deg * 1e7)`` (rounded, never truncated); altitude is metres in the
item's frame.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: Default climb and descent rate (m/s) of the stub autopilot and the compiler's
#: timing, ArduCopter's WPNAV_SPEED_UP / PILOT_SPEED_UP default of 250 cm/s.
DEFAULT_CLIMB_M_S = 2.5

#: Frames whose x/y are a position (lat/lon); other frames carry no position.
GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)

#: The non-``_INT`` frame used in missions for each ``_INT`` frame (and itself otherwise).
_PLAIN_FRAME = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}


def plain_frame(frame: int) -> int:
    """The plain frame of a ``_INT`` frame (MISSION_ITEM_INT's spelling of the same frame)."""
    return _PLAIN_FRAME.get(frame, frame)


def command_name(command: int) -> str:
    """``MAV_CMD_NAV_WAYPOINT`` for 16, or ``MAV_CMD(1234)`` for an unknown number."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD({command})"


def is_known_command(command: int) -> bool:
    """True when the ArduPilot dialect defines ``command``."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry is not None and not entry.name.endswith("_ENUM_END")


def lat_lon_to_int(deg: float) -> int:
    """Degrees → degE7 for the ``_INT`` messages, rounded to nearest (never truncated)."""
    return round(deg * 1e7)


def int_to_lat_lon(deg_e7: int) -> float:
    """degE7 → degrees."""
    return deg_e7 / 1e7


@dataclass(frozen=True)
class MissionItem:
    """One mission item in user units. ``alt_m`` is in ``frame``'s altitude reference.

    ``node_id`` is the scenario node a cycle waypoint stands for (not sent on the
    wire; formats that can carry it, like GeoJSON, do).
    """

    command: int
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    autocontinue: bool = True
    node_id: str | None = field(default=None, compare=False)

    @property
    def name(self) -> str:
        """The command's MAVLink name."""
        return command_name(self.command)

    @property
    def has_position(self) -> bool:
        """True when lat/lon are a position (a global frame and a NAV command)."""
        return self.frame in GLOBAL_FRAMES and self.command < mavlink.MAV_CMD_NAV_LAST


@dataclass(frozen=True)
class Mission:
    """A mission: ``items[0]`` is home (seq 0), the rest are flown in order."""

    items: tuple[MissionItem, ...]

    def __post_init__(self) -> None:
        if not self.items:
            raise ValueError("a mission needs at least its home item")

    @property
    def home(self) -> MissionItem:
        """The home item at seq 0."""
        return self.items[0]

    def __len__(self) -> int:
        return len(self.items)


@dataclass(frozen=True)
class WireItem:
    """A mission item exactly as MISSION_ITEM_INT carries it (``x``/``y`` in degE7)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION


def to_wire(mission: Mission) -> list[WireItem]:
    """Mission → MISSION_ITEM_INT fields, seq numbered from 0 (home), ``current`` on seq 0.

    Global frames are sent as their ``_INT`` variants (MAVLink's rule for
    MISSION_ITEM_INT); other frames are sent unchanged.
    """
    out = []
    int_frame = {plain: f_int for f_int, plain in _PLAIN_FRAME.items()}
    for seq, item in enumerate(mission.items):
        out.append(
            WireItem(
                seq=seq,
                frame=int_frame.get(item.frame, item.frame),
                command=item.command,
                current=1 if seq == 0 else 0,
                autocontinue=1 if item.autocontinue else 0,
                param1=item.param1,
                param2=item.param2,
                param3=item.param3,
                param4=item.param4,
                x=lat_lon_to_int(item.lat_deg),
                y=lat_lon_to_int(item.lon_deg),
                z=item.alt_m,
            )
        )
    return out


def from_wire(items: Iterable[WireItem]) -> Mission:
    """MISSION_ITEM_INT fields (in seq order) → Mission; ``_INT`` frames become plain ones."""
    out = []
    for w in sorted(items, key=lambda w: w.seq):
        out.append(
            MissionItem(
                command=w.command,
                frame=_PLAIN_FRAME.get(w.frame, w.frame),
                param1=w.param1,
                param2=w.param2,
                param3=w.param3,
                param4=w.param4,
                lat_deg=int_to_lat_lon(w.x),
                lon_deg=int_to_lat_lon(w.y),
                alt_m=w.z,
                autocontinue=bool(w.autocontinue),
            )
        )
    return Mission(tuple(out))


def as_float32(x: float) -> float | None:
    """``x`` rounded to the nearest float32, as a MAVLink float field carries it (None when
    no float32 holds it)."""
    try:
        return float(struct.unpack("<f", struct.pack("<f", x))[0])
    except OverflowError:
        return None


def same_value(x: float, y: float, tol: float) -> bool:
    """``x`` and ``y`` are the same value on the wire: within ``tol``, or equal once both are
    rounded to float32 (a 1e30 m altitude comes back float32-rounded, ~1e23 m away from what
    was sent, and is still the same value); NaN equals NaN."""
    if math.isnan(x) or math.isnan(y):
        return math.isnan(x) and math.isnan(y)
    if abs(x - y) <= tol:
        return True
    fx = as_float32(x)
    return fx is not None and fx == as_float32(y)


def same_item(
    a: MissionItem, b: MissionItem, *, tol_deg: float = 1e-7, tol_m: float = 1e-3
) -> bool:
    """Equal up to degE7 quantisation of lat/lon, ``tol_m`` of altitude and float32 rounding
    of the params and the altitude (:func:`same_value`; NaN == NaN)."""

    def close(x: float, y: float, tol: float) -> bool:
        return same_value(x, y, tol)

    return (
        a.command == b.command
        and _PLAIN_FRAME.get(a.frame, a.frame) == _PLAIN_FRAME.get(b.frame, b.frame)
        and a.autocontinue == b.autocontinue
        and all(
            close(x, y, 1e-6 * max(1.0, abs(x)))
            for x, y in (
                (a.param1, b.param1),
                (a.param2, b.param2),
                (a.param3, b.param3),
                (a.param4, b.param4),
            )
        )
        and close(a.lat_deg, b.lat_deg, tol_deg)
        and close(a.lon_deg, b.lon_deg, tol_deg)
        and close(a.alt_m, b.alt_m, tol_m)
    )


__all__ = [
    "DEFAULT_CLIMB_M_S",
    "GLOBAL_FRAMES",
    "Mission",
    "MissionItem",
    "WireItem",
    "as_float32",
    "command_name",
    "from_wire",
    "int_to_lat_lon",
    "is_known_command",
    "lat_lon_to_int",
    "mavlink",
    "plain_frame",
    "same_item",
    "same_value",
    "to_wire",
]
