"""Options that several commands share, defined once so that a flag means one thing everywhere.

- ``SCENARIO`` is a TOML file or a bundled name (``network1``) in every command.
- ``--laps`` is the laps of a compiled mission (``run``, ``compile``); the laps of the
  event simulation are ``--sim-laps`` (``train``, ``evaluate``, ``baselines``) and
  ``validate``'s "fly only the first K laps" is ``--fly-laps``.
- ``--out`` is a folder (``train``, ``run``, ``sweep``); ``-o/--output`` is a file
  (``compile``, ``download``).
- Choices are enums, so ``--help`` lists them and a bad one is a usage error:
  ``--algo`` (from the learner registry), ``--kinematics``, ``--end``, ``--format``,
  ``--engine``.
- ``--json`` (one JSON object on stdout) on every command.
"""

from __future__ import annotations

import dataclasses
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from mavferry.core.scenario import Scenario, load_vehicle, resolve_scenario
from mavferry.core.vehicle import KINEMATICS, Kinematics, check_kinematics
from mavferry.core.wind import WindError, parse_wind_option
from mavferry.learners import registry
from mavferry.mission.formats import FORMATS
from mavferry.timing.flight import FlightModel, scenario_flight

#: The ``--algo`` choices: every learner in :data:`mavferry.learners.registry.LEARNERS`.
AlgoChoice = StrEnum("AlgoChoice", {name: name for name in registry.names()})  # type: ignore[misc]
#: ``--kinematics``: the timing models of :mod:`mavferry.core.vehicle`.
KinematicsChoice = StrEnum("KinematicsChoice", {k: k for k in KINEMATICS})  # type: ignore[misc]
#: ``--format``: the mission file formats of :mod:`mavferry.mission.formats`.
FormatChoice = StrEnum("FormatChoice", {f: f for f in FORMATS})  # type: ignore[misc]


class EndChoice(StrEnum):
    """``--end``: what the vehicle does after the last lap."""

    rtl = "rtl"
    land = "land"


#: ``--connect`` of the commands that fly (validate, fly).
FlightConnectOpt = Annotated[
    str | None,
    typer.Option(
        "--connect",
        help="Autopilot connection string (pymavlink syntax, e.g. tcp:127.0.0.1:5760); "
        "default: start a sitl-stub.",
    ),
]

#: ``--speedup`` of a sitl-stub started here.
StubSpeedupOpt = Annotated[
    float,
    typer.Option(
        "--speedup",
        help="Stub speed-up (simulated s per wall s; 0 = as fast as possible).",
        min=0,
        max=1e6,
    ),
]


class FallbackChoice(StrEnum):
    """``--fallback`` of ``run``: what to fly when the learned route is not a settled
    cycle over every node."""

    best_cycle = "best-cycle"


FallbackOpt = Annotated[
    FallbackChoice | None,
    typer.Option(
        "--fallback",
        help="When the learned route misses nodes or never settled into a cycle, fly this "
        "planner's route instead, labelled as such (default: stop with exit 1).",
        show_default=False,
    ),
]


class EngineChoice(StrEnum):
    """``--engine`` of ``sweep``."""

    local = "local"
    ray = "ray"


def kinematics_of(choice: StrEnum) -> Kinematics:
    """The :data:`Kinematics` literal of a ``--kinematics`` value."""
    return check_kinematics(choice.value)


ScenarioArg = Annotated[
    str,
    typer.Argument(
        help="Scenario TOML file, or the name of a bundled one (network1 ... network4).",
        show_default=False,
    ),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
AlgoOpt = Annotated[
    AlgoChoice,
    typer.Option(
        "--algo",
        help="Learner: "
        + "; ".join(f"{lr.name} = {lr.summary}" for lr in registry.LEARNERS.values())
        + ".",
    ),
]
DEFAULT_ALGO = AlgoChoice(registry.names()[0])
SimLapsOpt = Annotated[
    int,
    typer.Option(
        "--sim-laps",
        help="Laps of the event simulation behind the simulated AD and its 95 % CI.",
        min=10,
    ),
]
KinematicsOpt = Annotated[
    KinematicsChoice,
    typer.Option(
        "--kinematics",
        help="Timing model: constant velocity, or the multicopter of the scenario's [vehicle] "
        "(acceleration, corners, speed cap).",
    ),
]
DEFAULT_KINEMATICS = KinematicsChoice("constant")
VehicleOpt = Annotated[
    Path | None,
    typer.Option(
        "--vehicle",
        help="TOML file with a [vehicle] table (multicopter profile) replacing the scenario's.",
    ),
]
EndOpt = Annotated[EndChoice, typer.Option("--end", help="After the last lap: rtl or land.")]
WindOpt = Annotated[
    str | None,
    typer.Option(
        "--wind",
        help="Plan for this wind, replacing the scenario's [wind]: SPEED@FROM (m/s at the "
        "mission's altitude @ degrees true it blows from, e.g. 8@270), SPEED@any (each leg at "
        "its worst direction), calm; with --connect also 'vehicle' (the autopilot's WIND "
        "estimate). Multicopter timing and energy (docs/wind.md).",
        show_default=False,
    ),
]


def with_vehicle(scenario: Scenario, vehicle_file: Path | None) -> Scenario:
    """The scenario with the profile of ``--vehicle FILE`` if given."""
    if vehicle_file is None:
        return scenario
    return dataclasses.replace(scenario, vehicle=load_vehicle(vehicle_file))


def with_wpnav(scenario: Scenario, wpnav_radius_m: float | None) -> Scenario:
    """The scenario with ``--wpnav-radius-m`` in its vehicle, if given."""
    if wpnav_radius_m is None:
        return scenario
    vehicle = dataclasses.replace(scenario.vehicle, radius_m=wpnav_radius_m)
    return dataclasses.replace(scenario, vehicle=vehicle)


def flight_of(
    scenario: Scenario, kinematics: Kinematics | str, wpnav_radius_m: float | None = None
) -> FlightModel:
    """The run's one :class:`~mavferry.timing.flight.FlightModel`: ``--kinematics`` for the
    scenario's vehicle (``--vehicle FILE`` is already in it, :func:`scenario_of`), with
    ``--wpnav-radius-m`` if given (:func:`with_wpnav`). Every command builds its model here."""
    return scenario_flight(scenario, kinematics, with_wpnav(scenario, wpnav_radius_m).vehicle)


def with_wind(scenario: Scenario, wind: str | None, *, connect: str | None = None) -> Scenario:
    """The scenario with ``--wind`` if given (``vehicle`` needs ``--connect``: the vehicle's
    estimate, :func:`mavferry.pipeline.wind.vehicle_wind`); the run's model takes it from
    there (:func:`flight_of`)."""
    if wind is None:
        return scenario
    parsed = parse_wind_option(wind)
    if parsed == "vehicle":
        if connect is None:
            raise WindError(
                "--wind vehicle reads the autopilot's WIND estimate: it needs --connect"
            )
        from mavferry.pipeline.wind import vehicle_wind

        parsed = vehicle_wind(connect)
    return dataclasses.replace(scenario, wind=parsed)


def scenario_of(
    arg: str,
    vehicle_file: Path | None = None,
    wind: str | None = None,
    *,
    connect: str | None = None,
) -> Scenario:
    """``SCENARIO`` (file or bundled name), with ``--vehicle FILE`` and ``--wind`` if given."""
    return with_wind(with_vehicle(resolve_scenario(arg), vehicle_file), wind, connect=connect)


__all__ = [
    "DEFAULT_ALGO",
    "DEFAULT_KINEMATICS",
    "AlgoChoice",
    "AlgoOpt",
    "EndChoice",
    "EndOpt",
    "EngineChoice",
    "FormatChoice",
    "JsonOpt",
    "KinematicsChoice",
    "KinematicsOpt",
    "ScenarioArg",
    "SimLapsOpt",
    "VehicleOpt",
    "WindOpt",
    "flight_of",
    "kinematics_of",
    "scenario_of",
    "with_vehicle",
    "with_wind",
    "with_wpnav",
]
