"""What every mission file reader shares: the error type and the checks on items.

A reader builds items and hands each one to :func:`check_item` with a ``where``
prefix (``path:line`` or ``path: mission.items[3]``), then the whole mission to
:func:`check_jumps`. Every problem is a :class:`MissionFileError` whose one-line
message names the file, the line (or JSON path) and the field.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from mavferry.core import limits
from mavferry.core.errors import MavferryError
from mavferry.core.io import parse_json
from mavferry.mission.items import Mission, MissionItem, command_name, is_known_command, mavlink


class MissionFileError(MavferryError):
    """A mission file that cannot be read, or does not hold a valid mission."""


#: Largest magnitude a MAVLink float32 field (param1-4, z) can carry.
FLOAT32_MAX = 3.4028234663852886e38


def check_item(item: MissionItem, where: str) -> None:
    """Reject an unknown command or frame, a position outside WGS84 or a value no float32
    carries (``where`` names the item)."""
    if not is_known_command(item.command):
        raise MissionFileError(f"{where}: command = {item.command} is not a known MAV_CMD")
    if item.frame not in mavlink.enums["MAV_FRAME"] or mavlink.enums["MAV_FRAME"][
        item.frame
    ].name.endswith("_ENUM_END"):
        raise MissionFileError(f"{where}: frame = {item.frame} is not a known MAV_FRAME")
    for name in ("param1", "param2", "param3", "param4", "alt_m"):
        value = getattr(item, name)
        if math.isinf(value) or (math.isfinite(value) and abs(value) > FLOAT32_MAX):
            raise MissionFileError(f"{where}: {name} = {value:g} does not fit a MAVLink float32")
    # Every item, with a position or not, goes on the wire as degE7 int32 x/y: a NaN or
    # out-of-range value on a DO_JUMP or RTL item could not be sent at all.
    what = "" if item.has_position else f" (on {command_name(item.command)}, write 0)"
    if not (math.isfinite(item.lat_deg) and -90.0 <= item.lat_deg <= 90.0):
        raise MissionFileError(f"{where}: latitude = {item.lat_deg} is outside [-90, 90]{what}")
    if not (math.isfinite(item.lon_deg) and -180.0 <= item.lon_deg <= 180.0):
        raise MissionFileError(f"{where}: longitude = {item.lon_deg} is outside [-180, 180]{what}")
    if not math.isfinite(item.alt_m):
        raise MissionFileError(f"{where}: altitude = {item.alt_m} is not finite")


def check_jumps(mission: Mission, wheres: Sequence[str]) -> None:
    """Every DO_JUMP targets an existing item after home and has a repeat count >= -1."""
    n = len(mission)
    for seq, item in enumerate(mission.items):
        if item.command != mavlink.MAV_CMD_DO_JUMP:
            continue
        target, repeat = item.param1, item.param2
        if not (math.isfinite(target) and target == int(target) and 1 <= target < n):
            raise MissionFileError(
                f"{wheres[seq]}: {command_name(item.command)} target = {target:g} "
                f"is not an item of this mission (seq 1..{n - 1})"
            )
        if not (
            math.isfinite(repeat)
            and repeat == int(repeat)
            and -1 <= repeat <= limits.MAX_JUMP_REPEAT
        ):
            raise MissionFileError(
                f"{wheres[seq]}: {command_name(item.command)} repeat = {repeat:g} "
                f"must be a whole number in [-1, {limits.MAX_JUMP_REPEAT}] (an int16 on the "
                "vehicle; -1 = forever)"
            )


def check_mission(items: Sequence[MissionItem], wheres: Sequence[str], path: str) -> Mission:
    """Check every item and the jumps; return the Mission."""
    if not items:
        raise MissionFileError(f"{path}: holds no mission items (not even home)")
    if len(items) > limits.MAX_MISSION_ITEMS:
        raise MissionFileError(
            f"{path}: holds {len(items):,} items; a MAVLink mission has at most "
            f"{limits.MAX_MISSION_ITEMS:,} (home included: MISSION_COUNT is a uint16)"
        )
    for item, where in zip(items, wheres, strict=True):
        check_item(item, where)
    mission = Mission(tuple(items))
    check_jumps(mission, wheres)
    return mission


def load_json(text: str, path: str) -> Any:
    """``json.loads`` with every parser failure as one MissionFileError line: invalid JSON,
    an integer of more than 4,300 digits, nesting too deep (RecursionError)."""
    return parse_json(text, path, MissionFileError)


def json_number(val: Any, where: str, *, null_ok: bool = False) -> float:
    """A JSON number as a float (``null`` → NaN when ``null_ok``); MissionFileError naming
    ``where`` for anything else, an integer too large for a float included."""
    if val is None and null_ok:
        return math.nan
    if isinstance(val, bool) or not isinstance(val, int | float):
        raise MissionFileError(f"{where} = {str(val)[:40]!r} is not a number")
    try:
        return float(val)
    except OverflowError:
        raise MissionFileError(f"{where} = {str(val)[:20]}... is too large a number") from None


def json_integer(val: Any, where: str) -> int:
    """A JSON integer (or a whole float) as an int; MissionFileError naming ``where`` else."""
    if isinstance(val, int) and not isinstance(val, bool):
        return val
    if isinstance(val, float) and math.isfinite(val) and val == int(val):
        return int(val)
    raise MissionFileError(f"{where} = {str(val)[:40]!r} is not an integer")


def fmt_num(x: float, decimals: int) -> str:
    """Fixed-point text with ``decimals`` decimals, ``nan`` for NaN, no ``-0``."""
    if math.isnan(x):
        return "nan"
    text = f"{x:.{decimals}f}"
    return "0." + "0" * decimals if text == "-0." + "0" * decimals else text
