"""Mission commands: ``mavferry compile``."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import typer

from mavferry.cli.common import app, check_new_file, emit_json, err_console, out_console, table
from mavferry.cli.fleet import compile_fleet_cmd, fleet_size
from mavferry.cli.options import (
    DEFAULT_KINEMATICS,
    EndChoice,
    EndOpt,
    FormatChoice,
    JsonOpt,
    KinematicsOpt,
    ScenarioArg,
    VehicleOpt,
    kinematics_of,
    scenario_of,
)
from mavferry.cli.plan import UavsOpt
from mavferry.core.errors import MavferryError
from mavferry.core.io import read_user_json
from mavferry.core.route import Route, RouteError
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.compiler import DEFAULT_ACCEPTANCE_RADIUS_M, compile_mission
from mavferry.mission.fleet import DEFAULT_SEPARATION_M
from mavferry.mission.formats import format_for, write_mission


def route_from_dir(train_dir: Path) -> Route:
    """The route in ``TRAIN_DIR/route.json`` (an object with ``"route": ["A", "B", ...]``)."""
    path = train_dir / "route.json"
    if not path.exists():
        raise MavferryError(f"{path}: no such file (is {train_dir} a train --out folder?)")
    data = read_user_json(path, "route")  # a regular file, size-capped, one-line errors
    nodes = data.get("route") if isinstance(data, dict) else None
    if not isinstance(nodes, list) or not all(isinstance(x, str) and x for x in nodes):
        raise MavferryError(f'{path}: route must be a list of node ids, e.g. "route": ["A", "B"]')
    try:
        return Route(tuple(nodes))
    except RouteError as exc:
        raise RouteError(f"{path}: {exc}") from None


WpnavRadiusOpt = Annotated[
    float | None,
    typer.Option(
        "--wpnav-radius-m",
        min=0.01,
        help="WPNAV_RADIUS the vehicle flies with (the corner cut of the multicopter plan; "
        "default the scenario's [vehicle] radius_m). Set the same parameter on the vehicle.",
    ),
]


def vehicle_profile(scenario: Scenario, wpnav_radius_m: float | None) -> VehicleProfile:
    """The scenario's ``[vehicle]`` profile, with ``--wpnav-radius-m`` if given."""
    p = scenario.vehicle
    return p if wpnav_radius_m is None else dataclasses.replace(p, radius_m=wpnav_radius_m)


def warn_cap(scenario: Scenario, profile: VehicleProfile, kinematics: str) -> None:
    """Say so on stderr when the commanded speed is above what the vehicle can fly."""
    v, cap = scenario.uav.speed_m_s, profile.cap_m_s
    if v <= cap:
        return
    why = (
        f"speed_cap_m_s = {cap:g}"
        if profile.speed_cap_m_s is not None
        else f"ANGLE_MAX {profile.angle_max_deg:g}°"
    )
    plan = (
        f"the plan assumes {cap:.2f} m/s"
        if kinematics == "multicopter"
        else "the constant-velocity plan is optimistic: use --kinematics multicopter"
    )
    err_console.print(
        f"warning: the commanded speed {v:g} m/s exceeds the vehicle's cap {cap:.2f} m/s "
        f"({why}): a real ArduCopter cruises at {cap:.2f} m/s; {plan}",
        markup=False,
        highlight=False,
    )


@app.command("compile")
def compile_cmd(
    scenario: ScenarioArg,
    output: Annotated[
        Path,
        typer.Option(
            "-o",
            "--output",
            help="Mission file to write (.waypoints, .plan, .geojson or .kml).",
            show_default=False,
        ),
    ],
    route: Annotated[
        str | None, typer.Option("--route", help="Comma-separated node ids, e.g. A,B,C,D,C,B.")
    ] = None,
    from_dir: Annotated[
        Path | None, typer.Option("--from", help="A train --out folder holding route.json.")
    ] = None,
    fmt: Annotated[
        FormatChoice | None,
        typer.Option("--format", help="File format (default: by extension)."),
    ] = None,
    laps: Annotated[
        int | None,
        typer.Option(
            "--laps", min=1, help="Laps of the mission: times the cycle is flown (default 10)."
        ),
    ] = None,
    duration_s: Annotated[
        float | None,
        typer.Option("--duration-s", min=0.0, help="Fly as many laps as fit, return included."),
    ] = None,
    end: EndOpt = EndChoice.rtl,
    acceptance_radius_m: Annotated[
        float, typer.Option("--acceptance-radius-m", min=0.01, help="Waypoint acceptance radius.")
    ] = DEFAULT_ACCEPTANCE_RADIUS_M,
    kinematics: KinematicsOpt = DEFAULT_KINEMATICS,
    wpnav_radius_m: WpnavRadiusOpt = None,
    vehicle: VehicleOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite OUTPUT if it exists.")] = False,
    as_json: JsonOpt = False,
    uavs: UavsOpt = None,
    separation_m: Annotated[
        float, typer.Option("--separation-m", help="Fleet: altitude step between vehicles (m).")
    ] = DEFAULT_SEPARATION_M,
) -> None:
    """Compile a route into a MAVLink waypoint mission file (ArduPilot DO_JUMP laps).

    The lap time, mission time, AD and ``--duration-s`` lap count follow ``--kinematics``.
    With --uavs K, OUTPUT NAME.<ext> gives NAME-1.<ext> … NAME-K.<ext> and NAME.fleet.json
    (--route: one route shared at even offsets, or K routes separated by ';'; without
    it the fleet strategy with the lowest AD); see docs/fleet.md."""
    if from_dir is None:
        sc0 = scenario_of(scenario, vehicle)
        if (k := fleet_size(sc0, uavs, kinematics_of(kinematics))) is not None:
            return compile_fleet_cmd(
                sc0, k, output, route, fmt=fmt.value if fmt else None, laps=laps,
                duration_s=duration_s, end=end.value, separation_m=separation_m, force=force,
                as_json=as_json, acceptance_radius_m=acceptance_radius_m,
            )  # fmt: skip
    elif uavs is not None:
        raise MavferryError("--uavs takes --route (or none), not --from TRAIN_DIR")
    if (route is None) == (from_dir is None):
        raise MavferryError("give exactly one of --route A,B,... or --from TRAIN_DIR")
    if laps is not None and duration_s is not None:
        raise MavferryError("give either --laps or --duration-s, not both")
    kind = format_for(output, fmt.value if fmt else None)
    check_new_file(output, force)
    sc = scenario_of(scenario, vehicle)
    if route is not None:
        r = Route.parse(route)
    else:
        assert from_dir is not None
        r = route_from_dir(from_dir)
    kin = kinematics_of(kinematics)
    profile = vehicle_profile(sc, wpnav_radius_m)
    compiled = compile_mission(
        sc,
        r,
        laps=laps,
        duration_s=duration_s,
        end=end.value,
        acceptance_radius_m=acceptance_radius_m,
        kinematics=kin,
        profile=profile,
    )
    warn_cap(sc, profile, kin)
    write_mission(compiled, output, kind, force=True)
    hover = sc.uav.hover_s
    if hover != int(hover):
        err_console.print(
            f"note: ArduCopter keeps a waypoint hold in whole seconds: hover_s = {hover:g} "
            f"is flown as {int(hover)} s there (the plan and the stub use {hover:g} s)",
            markup=False,
            highlight=False,
        )
    summary = {
        "output": str(output),
        "format": kind,
        **compiled.summary(),
        "kinematics": kin,
        "cruise_m_s": compiled.cruise_m_s,
        "speed_cap_m_s": profile.cap_m_s,
        "wpnav_radius_m": profile.radius_m,
    }
    if as_json:
        emit_json(summary)
        return
    con = out_console(as_json)
    con.print(
        table(
            f"{sc.name}: mission {output} ({kind})",
            ["", "value"],
            [
                ["route flown", ",".join(compiled.route.nodes)],
                ["laps", compiled.laps],
                ["items", len(compiled.mission)],
                [
                    "DO_JUMP",
                    "-"
                    if compiled.jump_seq is None
                    else f"seq {compiled.jump_seq} → seq {compiled.first_wp_seq}, "
                    f"repeat {compiled.laps - 1}",
                ],
                ["approach m", compiled.approach_m],
                ["lap length m", compiled.lap_length_m],
                ["kinematics", kin],
                ["cruise m/s", compiled.cruise_m_s],
                ["lap time s", compiled.lap_time_s],
                ["total mission time s", compiled.total_time_s],
                ["analytic AD s", compiled.analytic_ad_s],
            ],
        )
    )
