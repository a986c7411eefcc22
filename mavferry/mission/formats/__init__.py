"""Ground-station mission files: one entry point to read and write every format.

=========  ==================  =======================================================
format     extensions          what
=========  ==================  =======================================================
waypoints  .waypoints .txt     QGC WPL 110 (Mission Planner, MAVProxy, pymavlink mavwp)
plan       .plan               QGroundControl plan JSON
geojson    .geojson            route LineString, nodes with traffic, every item
kml        .kml                the same for Google Earth and other KML viewers
=========  ==================  =======================================================

:func:`read_mission` and :func:`write_mission` pick the format by extension
unless one is named. Every format round-trips a mission within 1e-7 degrees.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mavferry.core import limits
from mavferry.core.errors import MavferryError, read_user_text
from mavferry.core.io import check_new_file
from mavferry.mission.compiler import CompiledMission
from mavferry.mission.fence import plan_geofence, scenario_fence, waypoints_text
from mavferry.mission.formats import mapfiles, plan, waypoints
from mavferry.mission.formats.common import MissionFileError
from mavferry.mission.items import Mission, MissionItem

FORMATS = ("waypoints", "plan", "geojson", "kml")
_BY_EXTENSION = {
    ".waypoints": "waypoints",
    ".txt": "waypoints",
    ".plan": "plan",
    ".geojson": "geojson",
    ".kml": "kml",
}


def format_for(path: str | Path, fmt: str | None = None) -> str:
    """The format named, or the one the extension implies (MissionFileError otherwise)."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise MissionFileError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
        return fmt
    ext = Path(path).suffix.lower()
    if ext not in _BY_EXTENSION:
        raise MissionFileError(
            f"{path}: cannot tell the format from the extension {ext or '(none)'!r} "
            f"(use {', '.join(sorted(_BY_EXTENSION))} or name one: {', '.join(FORMATS)})"
        )
    return _BY_EXTENSION[ext]


def dumps(mission: Mission | CompiledMission, fmt: str) -> str:
    """The text of ``mission`` in format ``fmt`` (a CompiledMission adds nodes and speeds)."""
    compiled = mission if isinstance(mission, CompiledMission) else None
    m = mission.mission if isinstance(mission, CompiledMission) else mission
    scenario = compiled.scenario if compiled is not None else None
    if fmt == "waypoints":
        return waypoints.dumps(m)
    if fmt == "plan":
        fence = scenario_fence(scenario) if scenario is not None else ()
        return plan.dumps(
            m,
            cruise_speed_m_s=scenario.uav.speed_m_s if scenario else None,
            geofence=plan_geofence(fence) if fence else None,
        )
    if fmt == "geojson":
        props = compiled.summary() if compiled is not None else None
        return mapfiles.geojson_dumps(m, scenario=scenario, route_props=props)
    if fmt == "kml":
        name = f"mavferry {scenario.name} {compiled.route}" if compiled and scenario else None
        return mapfiles.kml_dumps(m, scenario=scenario, name=name or "mavferry mission")
    raise MissionFileError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")


def loads(text: str, fmt: str, path: str = "<text>") -> Mission:
    """Parse mission text in format ``fmt`` (``path`` only names it in errors)."""
    if fmt == "waypoints":
        return waypoints.loads(text, path)
    if fmt == "plan":
        return plan.loads(text, path)
    if fmt == "geojson":
        return mapfiles.geojson_loads(text, path)
    if fmt == "kml":
        return mapfiles.kml_loads(text, path)
    raise MissionFileError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")


def read_mission(path: str | Path, fmt: str | None = None) -> Mission:
    """Read a mission file of any format (by extension unless ``fmt``); MissionFileError if bad."""
    p = Path(path)
    if p.is_dir():
        raise MissionFileError(f"{path}: is a directory, not a mission file")
    kind = format_for(path, fmt)
    text = read_user_text(path, "mission", MissionFileError, max_bytes=limits.MAX_MISSION_BYTES)
    return loads(text, kind, str(path))


def write_mission(
    mission: Mission | CompiledMission,
    path: str | Path,
    fmt: str | None = None,
    *,
    force: bool = False,
) -> Path:
    """Write ``mission`` to ``path`` (format by extension unless ``fmt``); return the path.

    Refuses to overwrite an existing file, or to write through a symbolic link (a dangling
    one would create its target), unless ``force``.
    """
    kind = format_for(path, fmt)
    return _write_new(Path(path), lambda: dumps(mission, kind), force=force)


def write_fence(items: tuple[MissionItem, ...], path: str | Path, *, force: bool = False) -> Path:
    """Write fence items (:mod:`mavferry.mission.fence`) as the QGC WPL 110 fence file that
    MAVProxy's ``fence load`` reads; the same refusals as :func:`write_mission`."""
    return _write_new(Path(path), lambda: waypoints_text(items), force=force)


def _write_new(p: Path, text_of: Callable[[], str], *, force: bool) -> Path:
    try:
        check_new_file(p, force)
    except MavferryError as exc:
        raise MissionFileError(str(exc)) from None
    text = text_of()
    try:
        # "x" (O_EXCL) also refuses a link or a file that appeared since the check
        with open(p, "w" if force else "x", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
    except FileExistsError:
        raise MissionFileError(f"{p}: already exists (use --force to overwrite)") from None
    except OSError as exc:
        raise MissionFileError(f"{p}: cannot write: {exc.strerror}") from None
    return p


__all__ = [
    "FORMATS",
    "MissionFileError",
    "dumps",
    "format_for",
    "loads",
    "read_mission",
    "write_fence",
    "write_mission",
]
