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
- ``--timeout-s`` is how long to wait before giving up, in seconds: the autopilot's heartbeat
  (15 s in ``validate``, ``fly``, ``upload``, ``download``, ``clear``) or a training run
  (``bench learners``/``sb3``).
- Durations carry their unit: ``--duration-s`` (``compile``, ``fly``), ``--duration-h``
  (``simulate``, ``bench adaptive``, ``bench sitl``; ``run``'s comparison of online
  controllers: ``--adaptive-duration-h``).
- ``--uavs K`` is a number of ferries; ``bench fleet --fleet-sizes 1,2,3`` is a list.
- ``--from DIR`` is a ``train --out`` folder (``compile``, ``train``, ``simulate``, ``fly``).
- ``bench`` commands take their scenarios as positional arguments (``SCENARIOS...``).
- Old spellings (``--timeout``, ``--hours``, ``--adaptive-hours``, ``--load``, ``--model``, ``--only``,
  ``--networks``, ``bench fleet --uavs``) still work, hidden from ``--help``, with a note
  (:func:`deprecated`, :func:`either`).
"""

from __future__ import annotations

import dataclasses
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from mavferry.cli.common import err_console
from mavferry.core.errors import MavferryError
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

#: The validation's tolerance (``validate``, ``run``).
ToleranceOpt = Annotated[
    float, typer.Option("--tolerance", help="PASS when |flown/planned - 1| <= this.", min=0)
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


T = TypeVar("T")


def deprecated(old: str, new: str, **checks: Any) -> Any:
    """A hidden option ``old``: a spelling a user's scripts may still pass, read into the
    option ``new`` by :func:`either`; ``checks`` (``min=``...) are the new option's."""
    return typer.Option(
        old, hidden=True, help=f"Deprecated spelling of {new}.", show_default=False, **checks
    )


def either(value: T | None, old_value: T | None, new: str, old: str, default: T) -> T:
    """The value of option ``new``, given under its name or its deprecated one ``old`` (a
    one-line note on stderr), else ``default``; both at once is a usage error."""
    if old_value is None:
        return default if value is None else value
    if value is not None:
        raise MavferryError(f"{old} is the old spelling of {new}: give one of them")
    err_console.print(f"note: {old} is now {new} (the old spelling still works)", markup=False)
    return old_value


def scenarios_arg(what: str) -> Any:
    """The positional ``SCENARIOS...`` of a ``bench`` command (every bench selects its
    scenarios this one way)."""
    return typer.Argument(metavar="SCENARIOS", help=what, show_default=False)


#: The autopilot's heartbeat wait of every command that talks to one.
DEFAULT_HEARTBEAT_TIMEOUT_S = 15.0
HeartbeatTimeoutOpt = Annotated[
    float | None,
    typer.Option(
        "--timeout-s",
        help=f"Seconds to wait for the autopilot's heartbeat (default {DEFAULT_HEARTBEAT_TIMEOUT_S:g}).",
        min=0.1,
        show_default=False,
    ),
]
OldTimeoutOpt = Annotated[float | None, deprecated("--timeout", "--timeout-s", min=0.1)]


def heartbeat_timeout_s(value: float | None, old: float | None) -> float:
    """``--timeout-s`` (or the old ``--timeout``), default 15 s."""
    return either(value, old, "--timeout-s", "--timeout", DEFAULT_HEARTBEAT_TIMEOUT_S)


def kinematics_of(choice: StrEnum) -> Kinematics:
    """The :data:`Kinematics` literal of a ``--kinematics`` value."""
    return check_kinematics(choice.value)


ScenarioArg = Annotated[
    str,
    typer.Argument(
        help="Scenario TOML file, or the name of a bundled one (network1, network1-quad, ...: "
        "`mavferry scenarios` lists them).",
        show_default=False,
    ),
]
#: ``--route`` of ``compile`` (optional there; ``evaluate`` declares its own, required).
RouteOpt = Annotated[
    str | None, typer.Option("--route", help="Comma-separated node ids, e.g. A,B,C,D,C,B.")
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
#: ``--algos`` of ``sweep`` and ``bench learners``: every learner by default.
AlgosOpt = Annotated[
    str,
    typer.Option("--algos", help=f"Comma-separated learners (of {', '.join(registry.names())})."),
]
ALL_ALGOS = ",".join(registry.names())
EpisodesOpt = Annotated[
    int | None,
    typer.Option("--episodes", help="Training episodes (default: the learner's).", min=1),
]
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

UavsOpt = Annotated[
    int | None,
    typer.Option("--uavs", help="Ferries in the fleet (default: the scenario's [fleet] uavs, 1)."),
]
WpnavRadiusOpt = Annotated[
    float | None,
    typer.Option(
        "--wpnav-radius-m",
        min=0.01,
        help="WPNAV_RADIUS the vehicle flies with (the corner cut of the multicopter plan; "
        "default the scenario's [vehicle] radius_m). Set the same parameter on the vehicle.",
    ),
]
#: ``--kinematics`` of validate and run: unset means "from the vehicle" with --connect.
AutoKinematicsOpt = Annotated[
    KinematicsChoice | None,
    typer.Option(
        "--kinematics",
        help="Timing model of the plan: constant velocity, or the multicopter of the "
        "[vehicle] profile. Default: with --connect, multicopter with the vehicle's own "
        "parameters when its HEARTBEAT says multirotor, else constant; without --connect "
        "(the stub started here), constant.",
        show_default=False,
    ),
]


def auto_kinematics(choice: KinematicsChoice | None) -> Kinematics | None:
    """The option's value as the pipeline's ``kinematics`` (None: from the vehicle)."""
    return None if choice is None else kinematics_of(choice)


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


def scenario_of(
    arg: str,
    vehicle_file: Path | None = None,
    wind: str | None = None,
    *,
    connect: str | None = None,
) -> Scenario:
    """``SCENARIO`` (file or bundled name), with the profile of ``--vehicle FILE`` and
    ``--wind`` if given (``vehicle`` needs ``--connect``: the vehicle's estimate,
    :func:`mavferry.pipeline.wind.vehicle_wind`); the run's model takes both from there
    (:func:`flight_of`)."""
    scenario = resolve_scenario(arg)
    if vehicle_file is not None:
        scenario = dataclasses.replace(scenario, vehicle=load_vehicle(vehicle_file))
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


#: ``check`` and ``validate``: how close a waypoint must come to a node to visit it.
NodeRadiusOpt = Annotated[
    float, typer.Option(help="A waypoint this close to a node visits it.", min=0)
]
