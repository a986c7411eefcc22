"""QGC WPL 110 ``.waypoints`` files (Mission Planner, MAVProxy, pymavlink's ``mavwp``).

One header line ``QGC WPL 110``, then one tab-separated line per item, home first::

    seq  current  frame  command  param1  param2  param3  param4  lat  lon  alt  autocontinue

``seq``, ``current``, ``frame``, ``command`` and ``autocontinue`` are integers.
Latitude and longitude are written with 8 decimals (1.1 mm; the wire carries
1e-7 degrees), altitude and params with 6. DO_JUMP ``param1`` is a seq number.

The reader also takes other tools' files: Mission Planner's home row with
command 0 (read as NAV_WAYPOINT, as ``mavwp`` does), ``#`` comment lines, blank
lines, CRLF line ends, a UTF-8 byte-order mark and runs of spaces instead of tabs.
"""

from __future__ import annotations

import math

from mavferry.mission.formats.common import MissionFileError, check_mission, fmt_num
from mavferry.mission.items import Mission, MissionItem, mavlink

HEADER = "QGC WPL 110"
COLUMNS = (
    "seq",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "latitude",
    "longitude",
    "altitude",
    "autocontinue",
)
_INT_COLUMNS = frozenset({0, 1, 2, 3, 11})


def dumps(mission: Mission) -> str:
    """The ``.waypoints`` text of a mission (LF line ends, trailing newline)."""
    lines = [HEADER]
    for seq, it in enumerate(mission.items):
        cells = [
            str(seq),
            "1" if seq == 0 else "0",
            str(it.frame),
            str(it.command),
            *(fmt_num(p, 6) for p in (it.param1, it.param2, it.param3, it.param4)),
            fmt_num(it.lat_deg, 8),
            fmt_num(it.lon_deg, 8),
            fmt_num(it.alt_m, 6),
            "1" if it.autocontinue else "0",
        ]
        lines.append("\t".join(cells))
    return "\n".join(lines) + "\n"


def loads(text: str, path: str = "<text>") -> Mission:
    """Parse ``.waypoints`` text; MissionFileError names ``path``, the line and the field."""
    lines = text.lstrip("\ufeff").splitlines()
    first = next((k for k, ln in enumerate(lines) if ln.strip()), None)
    if first is None:
        raise MissionFileError(f"{path}: is empty (expected the header {HEADER!r})")
    header = lines[first].strip()
    if header != HEADER:
        raise MissionFileError(f"{path}:{first + 1}: header = {header[:40]!r}, expected {HEADER!r}")
    items: list[MissionItem] = []
    wheres: list[str] = []
    for k in range(first + 1, len(lines)):
        line = lines[k].strip()
        if not line or line.startswith("#"):
            continue
        where = f"{path}:{k + 1}"
        cells = line.split()
        if len(cells) != len(COLUMNS):
            raise MissionFileError(
                f"{where}: has {len(cells)} columns, expected {len(COLUMNS)} ({' '.join(COLUMNS)})"
            )
        vals: list[float] = []
        for c, cell in enumerate(cells):
            try:
                vals.append(int(cell) if c in _INT_COLUMNS else float(cell))
            except ValueError:
                kind = "an integer" if c in _INT_COLUMNS else "a number"
                raise MissionFileError(
                    f"{where}: {COLUMNS[c]} = {cell[:30]!r} is not {kind}"
                ) from None
        seq, command = int(vals[0]), int(vals[3])
        if seq != len(items):
            raise MissionFileError(f"{where}: seq = {seq}, expected {len(items)} (in order from 0)")
        for c in (1, 11):  # current, autocontinue: flags
            if vals[c] not in (0, 1):
                raise MissionFileError(f"{where}: {COLUMNS[c]} = {int(vals[c])} must be 0 or 1")
        if seq == 0 and command == 0:  # Mission Planner's home row
            command = mavlink.MAV_CMD_NAV_WAYPOINT
        if any(math.isinf(v) for v in vals[4:11]):
            bad = next(COLUMNS[c] for c in range(4, 11) if math.isinf(vals[c]))
            raise MissionFileError(f"{where}: {bad} is infinite")
        items.append(
            MissionItem(
                command=command,
                frame=int(vals[2]),
                param1=vals[4],
                param2=vals[5],
                param3=vals[6],
                param4=vals[7],
                lat_deg=vals[8],
                lon_deg=vals[9],
                alt_m=vals[10],
                autocontinue=bool(vals[11]),
            )
        )
        wheres.append(where)
    return check_mission(items, wheres, path)
