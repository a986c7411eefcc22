"""Mission commands: ``mavferry compile``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from mavferry.cli.common import app, console, emitted, err_console, note, say, table
from mavferry.cli.fleet import fleet_size, print_fleet_compiled
from mavferry.cli.options import (
    DEFAULT_KINEMATICS,
    EndChoice,
    EndOpt,
    FormatChoice,
    JsonOpt,
    KinematicsOpt,
    RouteOpt,
    ScenarioArg,
    UavsOpt,
    VehicleOpt,
    WindOpt,
    WpnavRadiusOpt,
    flight_of,
    kinematics_of,
    scenario_of,
)
from mavferry.core.errors import MavferryError
from mavferry.core.io import read_user_json
from mavferry.core.route import Route, RouteError
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.compiler import DEFAULT_ACCEPTANCE_RADIUS_M
from mavferry.mission.fleet import DEFAULT_SEPARATION_M
from mavferry.mission.formats import format_for
from mavferry.mission.sorties import Sortie, pack_words
from mavferry.pipeline.compile import (
    CompileOptions,
    CompileResult,
    SortiesResult,
    compile_fleet_files,
    compile_one,
    compile_sorties,
)
from mavferry.pipeline.report import cap_note, cap_warning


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


def warn_cap(scenario: Scenario, profile: VehicleProfile, kinematics: str) -> None:
    """Say so on stderr when the commanded speed is above what the vehicle can fly
    (:func:`mavferry.pipeline.report.cap_warning`; ``run`` carries it into its report)."""
    line = cap_warning(scenario, profile, kinematics) or cap_note(scenario, profile, kinematics)
    say(err_console, line)


OutputOpt = Annotated[
    Path,
    typer.Option("-o", "--output", show_default=False,
                 help="Mission file to write (.waypoints, .plan, .geojson or .kml)."),
]  # fmt: skip
CompileLapsOpt = Annotated[
    int | None,
    typer.Option("--laps", min=1,
                 help="Laps of the mission: times the cycle is flown (default 20, as run)."),
]  # fmt: skip
DurationSOpt = Annotated[
    float | None,
    typer.Option("--duration-s", min=0.0, help="Fly as many laps as fit, return included."),
]
SortiesOpt = Annotated[
    bool,
    typer.Option(
        "--sorties",
        help="Split the mission into sorties the [vehicle] battery can fly: OUTPUT-s01.EXT, "
        "OUTPUT-s02.EXT, ... (each takes off, flies on from where the last stopped, RTL).",
    ),
]
FenceOpt = Annotated[
    Path | None,
    typer.Option(
        "--fence",
        help="Also write the scenario's no-fly zones and operating area as a fence file "
        "(QGC WPL 110 fence items: MAVProxy's `fence load`; docs/airspace.md).",
        show_default=False,
    ),
]


@app.command("compile")
def compile_cmd(
    scenario: ScenarioArg,
    output: OutputOpt,
    route: RouteOpt = None,
    from_dir: Annotated[
        Path | None, typer.Option("--from", help="A train --out folder holding route.json.")
    ] = None,
    fmt: Annotated[
        FormatChoice | None, typer.Option("--format", help="File format (default: by extension).")
    ] = None,
    laps: CompileLapsOpt = None,
    duration_s: DurationSOpt = None,
    end: EndOpt = EndChoice.rtl,
    acceptance_radius_m: Annotated[
        float, typer.Option("--acceptance-radius-m", min=0.01, help="Waypoint acceptance radius.")
    ] = DEFAULT_ACCEPTANCE_RADIUS_M,
    kinematics: KinematicsOpt = DEFAULT_KINEMATICS,
    wpnav_radius_m: WpnavRadiusOpt = None,
    vehicle: VehicleOpt = None,
    sorties: SortiesOpt = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite OUTPUT if it exists.")] = False,
    fence: FenceOpt = None,
    as_json: JsonOpt = False,
    uavs: UavsOpt = None,
    separation_m: Annotated[
        float, typer.Option("--separation-m", help="Fleet: altitude step between vehicles (m).")
    ] = DEFAULT_SEPARATION_M,
    wind: WindOpt = None,
) -> None:
    """Compile a route into a MAVLink waypoint mission file (ArduPilot DO_JUMP laps).

    The lap time, mission time, AD and ``--duration-s`` lap count follow ``--kinematics``.
    With --uavs K, OUTPUT NAME.<ext> gives NAME-1.<ext> … NAME-K.<ext> and plan.json
    (--route: one route shared at even offsets, or K routes separated by ';'; without
    it the fleet strategy with the lowest AD); see docs/fleet.md. With a [vehicle]
    battery_mah, a mission the pack cannot fly with its reserve is refused unless
    ``--sorties`` splits it (energy: mavferry.timing.energy)."""
    if sorties and uavs is not None:
        raise MavferryError("give either --sorties or --uavs, not both")
    if laps is not None and duration_s is not None:
        raise MavferryError("give either --laps or --duration-s, not both")
    sc = scenario_of(scenario, vehicle, wind)
    flight = flight_of(sc, kinematics_of(kinematics), wpnav_radius_m)
    opts = CompileOptions(
        output, format_for(output, fmt.value if fmt else None), laps=laps, duration_s=duration_s,
        end="land" if end is EndChoice.land else "rtl", acceptance_radius_m=acceptance_radius_m,
        fence=fence, force=force,
    )  # fmt: skip
    if from_dir is not None and uavs is not None:
        raise MavferryError("--uavs takes --route (or none), not --from TRAIN_DIR")
    if from_dir is None and (k := fleet_size(sc, uavs)) is not None:
        res = compile_fleet_files(sc, k, route, flight, opts, note, separation_m=separation_m)
        print_fleet_compiled(res, as_json=as_json)
        return
    if (route is None) == (from_dir is None):
        raise MavferryError("give exactly one of --route A,B,... or --from TRAIN_DIR")
    r = Route.parse(route) if route is not None else route_from_dir(from_dir)  # type: ignore[arg-type]
    if sorties:
        print_sorties(compile_sorties(sc, r, flight, opts, note), as_json=as_json)
    else:
        print_compiled(compile_one(sc, r, flight, opts, note), as_json=as_json)


def print_compiled(res: CompileResult, *, as_json: bool) -> None:
    """``compile``'s table of one mission (or its JSON)."""
    if emitted(res, as_json):
        return
    cm, flight = res.compiled, res.flight
    jump = "-" if cm.jump_seq is None else (
        f"seq {cm.jump_seq} → seq {cm.first_wp_seq}, repeat {cm.laps - 1}"
    )  # fmt: skip
    rows: list[list[Any]] = [
        ["route flown", ",".join(cm.route.nodes)], ["laps", cm.laps], ["items", len(cm.mission)],
        ["DO_JUMP", jump], ["approach m", cm.approach_m], ["lap length m", cm.lap_length_m],
        ["kinematics", flight.kinematics], ["wind", flight.wind.words],
        ["cruise m/s", cm.cruise_m_s], ["lap time s", cm.lap_time_s],
        ["total mission time s", cm.total_time_s], ["analytic AD s", cm.analytic_ad_s],
        ["energy Wh", res.energy_wh], ["usable Wh", res.usable_wh],
        ["energy left at landing %", res.energy_left_pct],
    ]  # fmt: skip
    console.print(
        table(f"{res.scenario.name}: mission {res.output} ({res.kind})", ["", "value"], rows)
    )


def print_sorties(res: SortiesResult, *, as_json: bool) -> None:
    """``compile --sorties``'s tables: each file in flying order with the times to fly it,
    then the splits compared (or the JSON)."""
    for f in res.files.removed:
        note(f"note: removed {f}, a sortie file of an earlier plan under this name (--force)")
    if emitted(res, as_json):
        return
    plan = res.plan
    by_file: dict[Path, Sortie] = {}
    for s, f in zip(plan.sorties, res.files.flown, strict=True):
        by_file.setdefault(f, s)
    rows = [
        [str(f), n, s.laps, s.visits, s.compiled.mission.items[s.compiled.first_wp_seq].node_id,
         s.compiled.mission.items[s.compiled.last_wp_seq].node_id, s.energy_wh,
         s.reserve_pct_left, s.touchdown_s]
        for f, n, _, _ in res.files.order
        for s in [by_file[f]]
    ]  # fmt: skip
    console.print(
        table(
            f"{res.scenario.name}: {res.laps} laps of {plan.cycle} in {len(plan.sorties)} "
            f"sorties ({plan.usable_wh:.1f} Wh usable each, {pack_words(res.flight.profile)})",
            ["file (in order)", "times to fly", "laps", "visits", "from", "to", "energy Wh",
             "energy left at landing %", "flight s"],
            rows,
        )
    )  # fmt: skip
    console.print(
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
