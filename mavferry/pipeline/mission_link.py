"""The jobs of ``mavferry upload``, ``download`` and ``clear``: one mission exchanged with an
autopilot over :class:`~mavferry.link.driver.VehicleLink`, and what happened, typed."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavferry.core.io import check_new_file
from mavferry.core.vehicle import Kinematics
from mavferry.link.driver import VehicleLink
from mavferry.mission.formats import format_for, read_mission, write_mission
from mavferry.pipeline.validate import choose_kinematics, probe_url, still_holds
from mavferry.timing.flight import FlightModel, flight_model


def connected_flight(
    url: str, flight: FlightModel, asked: Kinematics | None, *, speed_m_s: float
) -> tuple[FlightModel, tuple[str, ...]]:
    """The model ``run --connect`` plans (and trains) with: ``flight`` with the vehicle's
    parameters (:func:`probe_url`), under ``asked`` (``--kinematics``) if given, else the
    vehicle's (:func:`choose_kinematics`: multicopter for a multirotor HEARTBEAT, which a stub
    that flies constant velocity sends too); its notes, the last saying which and why."""
    facts = probe_url(url, flight.profile, speed_m_s=speed_m_s)
    kin = choose_kinematics(asked, facts)
    why = (
        "as --kinematics asks"
        if asked is not None
        else f"{facts.description} is a multirotor (--kinematics constant for a vehicle that "
        "flies constant velocity)"
        if kin == "multicopter"
        else f"{facts.description} is no multirotor"
    )
    return flight_model(kin, facts.profile, flight.wind), (
        *facts.notes,
        f"planned with {kin} timing: {why}",
    )


@dataclass(frozen=True)
class Uploaded:
    """A mission uploaded and verified by download (and started, if asked)."""

    file: Path
    items: int
    target: tuple[int, int]
    """The autopilot's (sysid, compid)."""
    comparison: str
    """How the download was compared with the upload (:attr:`VehicleLink.kind`)."""
    started: bool

    def to_json(self) -> dict[str, Any]:
        return {
            "file": str(self.file),
            "items": self.items,
            "sysid": self.target[0],
            "compid": self.target[1],
            "verified": True,
            "comparison": self.comparison,
            "started": self.started,
        }


@dataclass(frozen=True)
class Downloaded:
    """The vehicle's mission written into a file."""

    output: Path
    format: str
    items: int
    target: tuple[int, int]

    def to_json(self) -> dict[str, Any]:
        return {
            "output": str(self.output),
            "format": self.format,
            "items": self.items,
            "sysid": self.target[0],
            "compid": self.target[1],
        }


@dataclass(frozen=True)
class Cleared:
    """The vehicle's mission cleared (MISSION_CLEAR_ALL)."""

    connect: str
    target: tuple[int, int]

    def to_json(self) -> dict[str, Any]:
        return {
            "cleared": True,
            "connect": self.connect,
            "sysid": self.target[0],
            "compid": self.target[1],
        }


def upload(
    path: Path, connect: str, timeout_s: float, *, start_timeout_s: float | None = None
) -> Uploaded:
    """Upload the mission of ``path``, download it again to verify; with ``start_timeout_s``
    arm (retrying that long), switch to AUTO, start and check the vehicle still holds it."""
    mission = read_mission(path)
    with VehicleLink.connect(connect, timeout_s) as link:
        link.upload(mission)
        link.verify(mission)
        if start_timeout_s is not None:
            link.arm_and_start(start_timeout_s)
            still_holds(link, mission, "after the start")  # no second station in between
        return Uploaded(path, len(mission), link.target, link.kind, start_timeout_s is not None)


def download(output: Path, connect: str, timeout_s: float, *, force: bool = False) -> Downloaded:
    """Download the vehicle's mission into ``output`` (its extension is checked, and the file
    refused without ``force``, before the vehicle is touched)."""
    kind = format_for(output)
    check_new_file(output, force)
    with VehicleLink.connect(connect, timeout_s) as link:
        mission = link.download()
        target = link.target
    write_mission(mission, output, force=True)
    return Downloaded(output, kind, len(mission), target)


def clear(connect: str, timeout_s: float) -> Cleared:
    with VehicleLink.connect(connect, timeout_s) as link:
        link.clear()
        return Cleared(connect, link.target)
