"""Mission commands: ``mavferry compile``."""

from __future__ import annotations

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
    WindOpt,
    flight_of,
    kinematics_of,
    scenario_of,
)
from mavferry.cli.plan import UavsOpt
from mavferry.core.errors import MavferryError
from mavferry.core.io import read_user_json
from mavferry.core.route import Route, RouteError
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.compiler import DEFAULT_ACCEPTANCE_RADIUS_M, DEFAULT_LAPS, compile_mission
from mavferry.mission.fence import scenario_fence
from mavferry.mission.fleet import DEFAULT_SEPARATION_M
from mavferry.mission.formats import format_for, write_fence, write_mission
from mavferry.mission.sorties import (
    EnergyError,
    check_energy,
    mission_energy_wh,
    pack_words,
    plan_sorties,
)
from mavferry.pipeline.report import cap_note, cap_warning
from mavferry.timing.flight import FlightModel
from mavferry.timing.wind import check_legs, wind_note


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


def warn_cap(scenario: Scenario, profile: VehicleProfile, kinematics: str) -> None:
    """Say so on stderr when the commanded speed is above what the vehicle can fly
    (:func:`mavferry.pipeline.report.cap_warning`; ``run`` carries it into its report)."""
    line = cap_warning(scenario, profile, kinematics) or cap_note(scenario, profile, kinematics)
    if line is not None:
        err_console.print(line, markup=False, highlight=False, soft_wrap=True)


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
            "--laps",
            min=1,
            help="Laps of the mission: times the cycle is flown (default 20, as run).",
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
    sorties: Annotated[
        bool,
        typer.Option(
            "--sorties",
            help="Split the mission into sorties the [vehicle] battery can fly: OUTPUT-s01.EXT, "
            "OUTPUT-s02.EXT, ... (each takes off, flies on from where the last stopped, RTL).",
        ),
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite OUTPUT if it exists.")] = False,
    fence: Annotated[
        Path | None,
        typer.Option(
            "--fence",
            help="Also write the scenario's no-fly zones and operating area as a fence file "
            "(QGC WPL 110 fence items: MAVProxy's `fence load`; docs/airspace.md).",
            show_default=False,
        ),
    ] = None,
    as_json: JsonOpt = False,
    uavs: UavsOpt = None,
    separation_m: Annotated[
        float, typer.Option("--separation-m", help="Fleet: altitude step between vehicles (m).")
    ] = DEFAULT_SEPARATION_M,
    wind: WindOpt = None,
) -> None:
    """Compile a route into a MAVLink waypoint mission file (ArduPilot DO_JUMP laps).

    The lap time, mission time, AD and ``--duration-s`` lap count follow ``--kinematics``.
    With --uavs K, OUTPUT NAME.<ext> gives NAME-1.<ext> … NAME-K.<ext> and NAME.fleet.json
    (--route: one route shared at even offsets, or K routes separated by ';'; without
    it the fleet strategy with the lowest AD); see docs/fleet.md. With a [vehicle]
    battery_mah, a mission the pack cannot fly with its reserve is refused unless
    ``--sorties`` splits it (energy: mavferry.timing.energy)."""
    if sorties and uavs is not None:
        raise MavferryError("give either --sorties or --uavs, not both")
    if from_dir is None:
        sc0 = scenario_of(scenario, vehicle, wind)
        if (k := fleet_size(sc0, uavs)) is not None:
            return compile_fleet_cmd(
                sc0, k, output, route, fmt=fmt.value if fmt else None, laps=laps,
                duration_s=duration_s, end=end.value, separation_m=separation_m, force=force,
                as_json=as_json, acceptance_radius_m=acceptance_radius_m,
                flight=flight_of(sc0, kinematics_of(kinematics), wpnav_radius_m),
            )  # fmt: skip
    elif uavs is not None:
        raise MavferryError("--uavs takes --route (or none), not --from TRAIN_DIR")
    if (route is None) == (from_dir is None):
        raise MavferryError("give exactly one of --route A,B,... or --from TRAIN_DIR")
    if laps is not None and duration_s is not None:
        raise MavferryError("give either --laps or --duration-s, not both")
    kind = format_for(output, fmt.value if fmt else None)
    if not sorties:
        check_new_file(output, force)
    sc = scenario_of(scenario, vehicle, wind)
    if fence is not None:
        if not scenario_fence(sc):
            raise MavferryError(f"--fence: scenario {sc.name!r} declares no zone nor area")
        check_new_file(fence, force)
    if route is not None:
        r = Route.parse(route)
    else:
        assert from_dir is not None
        r = route_from_dir(from_dir)
    kin = kinematics_of(kinematics)
    flight = flight_of(sc, kin, wpnav_radius_m)
    profile = flight.profile
    check_legs(sc, profile, flight.wind)
    if (wnote := wind_note(flight.wind, kin)) is not None:
        err_console.print(wnote, markup=False, highlight=False, soft_wrap=True)
    if sorties:
        if duration_s is not None or end != EndChoice.rtl:
            raise MavferryError("--sorties: give --laps (every sortie returns home: --end rtl)")
        _compile_sorties(
            sc, r, output, kind, laps or DEFAULT_LAPS, acceptance_radius_m, flight, force,
            as_json=as_json,
        )  # fmt: skip
        return
    compiled = compile_mission(
        sc,
        r,
        laps=laps,
        duration_s=duration_s,
        end=end.value,
        acceptance_radius_m=acceptance_radius_m,
        flight=flight,
    )
    energy_wh = mission_energy_wh(compiled)
    usable = profile.usable_wh
    check_energy(energy_wh, profile, where=str(output))
    warn_cap(sc, profile, flight.kinematics)
    write_mission(compiled, output, kind, force=True)
    if fence is not None:
        write_fence(scenario_fence(sc), fence, force=True)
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
        "kinematics": flight.kinematics,
        "wind": flight.wind.to_json(),
        "cruise_m_s": compiled.cruise_m_s,
        "speed_cap_m_s": profile.cap_m_s,
        "wpnav_radius_m": profile.radius_m,
        "energy_wh": energy_wh,
        "usable_wh": usable,
        "reserve_pct_left": _reserve_left(profile, energy_wh),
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
                ["kinematics", flight.kinematics],
                ["wind", flight.wind.words],
                ["cruise m/s", compiled.cruise_m_s],
                ["lap time s", compiled.lap_time_s],
                ["total mission time s", compiled.total_time_s],
                ["analytic AD s", compiled.analytic_ad_s],
                ["energy Wh", energy_wh],
                ["usable Wh", usable],
                ["reserve left %", summary["reserve_pct_left"]],
            ],
        )
    )


def _reserve_left(profile: VehicleProfile, energy_wh: float) -> float | None:
    cap = profile.capacity_wh
    return None if cap is None else 100.0 * (1.0 - energy_wh / cap)


def sortie_path(out: Path, number: int, count: int) -> Path:
    """``OUT-s01.EXT`` for sortie 1 of ``count`` (two digits at least)."""
    width = max(2, len(str(count)))
    return out.with_name(f"{out.stem}-s{number:0{width}d}{out.suffix}")


def _compile_sorties(
    sc: Scenario,
    route: Route,
    out: Path,
    kind: str,
    laps: int,
    acceptance_radius_m: float,
    flight: FlightModel,
    force: bool,
    *,
    as_json: bool,
) -> None:
    """``compile --sorties``: plan, refuse what exists, write one file per sortie, report."""
    from mavferry.pipeline.sorties import run_battery

    profile = flight.profile
    if run_battery(profile, "auto").source == "none":  # the one rule for the pack
        raise EnergyError(f"--sorties: {sc.source}: [vehicle] declares no battery_mah")
    plan = plan_sorties(
        sc,
        route,
        laps=laps,
        flight=flight,
        acceptance_radius_m=acceptance_radius_m,
    )
    count = len(plan.sorties)
    paths = [sortie_path(out, s.number, count) for s in plan.sorties]
    for path in paths:
        check_new_file(path, force)
    warn_cap(sc, profile, flight.kinematics)
    for s, path in zip(plan.sorties, paths, strict=True):
        write_mission(s.compiled, path, kind, force=True)
    rows = [
        {
            "file": str(path),
            "laps": s.laps,
            "visits": s.visits,
            "first": s.compiled.mission.items[s.compiled.first_wp_seq].node_id,
            "last": s.compiled.mission.items[s.compiled.last_wp_seq].node_id,
            "energy_wh": s.energy_wh,
            "reserve_pct_left": s.reserve_pct_left,
            "flight_s": s.touchdown_s,
        }
        for s, path in zip(plan.sorties, paths, strict=True)
    ]
    summary = {
        "scenario": sc.name,
        "format": kind,
        "route": list(plan.cycle.nodes),
        "laps": laps,
        "kinematics": flight.kinematics,
        "wind": flight.wind.to_json(),
        "energy_wh": plan.energy_wh,
        "capacity_wh": profile.capacity_wh,
        "usable_wh": plan.usable_wh,
        "swap_s": None if plan.charge_w is not None else plan.swap_s,
        "charge_w": plan.charge_w,
        "base": plan.base,
        "sorties": rows,
        "ad_with_swaps_s": plan.ad_s,
        "ad_without_swaps_s": plan.ad_without_swaps_s,
        "split": [
            {"label": c.label, "pattern": plan.describe(c), "ad_s": c.ad_s} for c in plan.choices
        ],
    }
    if as_json:
        emit_json(summary)
        return
    con = out_console(as_json)
    con.print(
        table(
            f"{sc.name}: {laps} laps of {plan.cycle} in {count} sorties "
            f"({plan.usable_wh:.1f} Wh usable each, {pack_words(profile)})",
            ["file", "laps", "visits", "from", "to", "energy Wh", "reserve left %", "flight s"],
            [
                [
                    r["file"],
                    r["laps"],
                    r["visits"],
                    r["first"],
                    r["last"],
                    r["energy_wh"],
                    r["reserve_pct_left"],
                    r["flight_s"],
                ]
                for r in rows
            ],
        )
    )
    con.print(
        table(
            f"sortie split (long-run AD with {plan.downtime_words}; without landing "
            f"{plan.ad_without_swaps_s:.2f} s)",
            ["split", "recurring sorties", "AD s"],
            [
                [("chosen: " if k == 0 else "") + c.label, plan.describe(c), c.ad_s]
                for k, c in enumerate(plan.choices)
            ],
        )
    )
