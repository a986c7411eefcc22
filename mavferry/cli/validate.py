"""``mavferry validate``: fly a mission (stub or real autopilot) and prove its delay."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any

import typer

from mavferry.cli.common import app, emitted, note, out_console, table
from mavferry.cli.fleet import fleet_size, validate_fleet_cmd
from mavferry.cli.options import (
    AutoKinematicsOpt,
    FlightConnectOpt,
    HeartbeatTimeoutOpt,
    JsonOpt,
    NodeRadiusOpt,
    OldTimeoutOpt,
    ScenarioArg,
    StubSpeedupOpt,
    ToleranceOpt,
    UavsOpt,
    VehicleOpt,
    WindOpt,
    WpnavRadiusOpt,
    auto_kinematics,
    flight_of,
    heartbeat_timeout_s,
    scenario_of,
    with_wpnav,
)
from mavferry.core.errors import MavferryError
from mavferry.core.progress import progress_bar
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics
from mavferry.mission.checks import check_flyable
from mavferry.mission.formats import read_mission
from mavferry.pipeline.fleet import is_sortie_plan, manifest_uavs, plan_manifest_uavs
from mavferry.pipeline.sorties import SortiesFlown, fly_sorties, specs_of_files
from mavferry.pipeline.validate import (
    NODE_RADIUS_M,
    FlyOptions,
    ValidationResult,
    validate_mission,
)


def _sample_words(messages: int, share: float) -> str:
    """``1,234 simulated messages`` and the share when the replay was thinned."""
    thin = "" if share >= 1.0 else f" ({100 * share:.3g} % sample of the traffic)"
    return f"{messages:,} simulated messages{thin}; the ADs are exact"


def print_validation(res: ValidationResult, *, as_json: bool) -> None:
    """The validation table (or one JSON object)."""
    if emitted(res, as_json):
        return
    con = out_console(as_json)
    gap = f"{100 * res.gap:+.2f} % (tolerance ±{100 * res.tolerance:g} %)"
    con.print(
        table(
            f"{res.scenario}: route {','.join(res.route)} flown on {res.autopilot}",
            ["figure", "value"],
            [
                ["plan kinematics", res.kinematics],
                ["planned wind", res.wind.words],
                ["laps flown / planned", f"{res.laps_flown} / {res.laps_planned}"],
                ["flown AD s (±95%)", f"{res.flown_ad_s:.2f} ± {res.flown_ci95_s:.2f}"],
                ["CI from", _sample_words(res.sim_messages, res.sim_share)],
                ["planned AD s", res.planned_ad_s],
                ["analytic AD s", res.analytic_ad_s],
                ["flown vs planned", gap],
                ["delivery ratio", f"{100 * res.delivery_ratio:.1f} %"],
                ["flight (vehicle time) s", res.flight_s],
                ["wall time s", res.wall_s],
            ],
        )
    )
    con.print(
        table(
            "legs (mean over laps)",
            ["leg", "planned s", "flown s", "error"],
            [
                [f"{g.node_from}→{g.node_to}", g.planned_s, g.flown_s, f"{100 * g.error:+.2f} %"]
                for g in res.legs
            ],
        )
    )
    for line in res.notes:
        con.print(f"note: {line}")
    con.print(f"verdict: {res.verdict}", style="bold green" if res.passed else "bold red")


@contextlib.contextmanager
def flight_progress(*, enabled: bool) -> Iterator[Callable[[str, int, float], None]]:
    """A progress bar on stderr (lap, node, vehicle time), created at the first visit (off
    a terminal one line when the flight ends: :mod:`mavferry.core.progress`)."""
    bars: list[Any] = []
    lap = {"n": 0, "first": -1}

    def on_visit(node: str, seq: int, t: float) -> None:
        if not bars:  # created at the first visit, so that errors before it print alone
            bars.append(
                progress_bar(desc="flight", unit="visit", enabled=enabled, leave=False,
                             mininterval=0.5)
            )  # fmt: skip
        if lap["first"] < 0:
            lap["first"] = seq
        if seq == lap["first"]:
            lap["n"] += 1
        bars[0].update(1)
        bars[0].set_postfix_str(f"lap {lap['n']} node {node} t={t:.0f}s", refresh=False)

    try:
        yield on_visit
    finally:
        for bar in bars:
            bar.close()


def run_validation(
    scenario_arg: str,
    mission_path: Path,
    fly: FlyOptions,
    *,
    laps: int | None,
    kinematics: Kinematics | None = "constant",
    wpnav_radius_m: float | None = None,
    vehicle_path: Path | None = None,
    expect_route: str | None = None,
    wind: str | None = None,
) -> ValidationResult:
    """Load both files, fly with a progress bar on stderr, return the result."""
    sc = scenario_of(scenario_arg, vehicle_path, wind, connect=fly.connect)
    flight = flight_of(sc, kinematics or "constant", wpnav_radius_m)
    mission = read_mission(mission_path)
    expect = Route.parse(expect_route) if expect_route is not None else None
    check_flyable(mission, where=str(mission_path), laps=laps)  # before anything interprets it
    with flight_progress(enabled=True) as on_visit:
        return validate_mission(
            sc, mission, dataclasses.replace(fly, laps=laps, auto_kinematics=kinematics is None),
            where=str(mission_path), on_visit=on_visit, flight=flight, expect_route=expect,
        )  # fmt: skip


def validate_sortie_files(
    scenario_arg: str,
    paths: list[Path],
    fly: FlyOptions,
    *,
    kinematics: Kinematics,
    wpnav_radius_m: float | None,
    vehicle_path: Path | None,
    wind: str | None = None,
) -> SortiesFlown:
    """``validate SCEN FILE FILE...``: the sortie files flown in order (mavferry.pipeline.sorties)."""
    sc = scenario_of(scenario_arg, vehicle_path, wind, connect=fly.connect)
    flight = flight_of(sc, kinematics, wpnav_radius_m)
    missions = [(read_mission(p), str(p)) for p in paths]
    specs = specs_of_files(sc, missions, flight=flight, radius_m=fly.radius_m)
    with flight_progress(enabled=True) as on_visit:
        return fly_sorties(sc, specs, fly, flight=flight, on_visit=on_visit)


def validate_plan_cmd(
    scenario: Scenario,
    path: Path,
    fly: FlyOptions,
    *,
    kinematics: Kinematics | None,
    as_json: bool,
    periods: int = 3,
) -> bool:
    """``validate --plan plan.json``: fly ``periods`` periods of the plan
    (mavferry.pipeline.plan); True on PASS."""
    from mavferry.pipeline.plan import validate_plan

    with flight_progress(enabled=not as_json) as on_visit:
        val = validate_plan(scenario, path, fly, kinematics=kinematics, periods=periods,
                            note=note, on_visit=on_visit)  # fmt: skip
    if emitted(val, as_json):
        return val.passed
    res, loaded = val.flown, val.loaded
    out_console(as_json).print(
        table(
            f"{scenario.name}: {path} flown ({loaded.plan.k} vehicles, {res.periods} periods each)",
            ["vehicle", "autopilot", "sorties", "visits flown", "AD s planned / flown (alone)"],
            [
                [v.vehicle, v.validation.autopilot, len(v.flights),
                 f"{sum(f.visits_flown for f in v.flights)}/{sum(f.visits_planned for f in v.flights)}",
                 f"{v.validation.planned_ad_s:.2f} / {v.validation.flown_ad_s:.2f}"]
                for v in res.vehicles
            ],
        )
    )  # fmt: skip
    out_console(as_json).print(
        f"fleet AD: flown {res.flown.ad_s:.2f} ± {res.flown.ci95_s:.2f} s, planned "
        f"{res.planned.ad_s:.2f} s (referee {res.referee_ad_s:.2f} s, manifest "
        f"{loaded.manifest_ad_s:.2f} s), gap {100 * res.gap:+.2f} % (tolerance "
        f"±{100 * fly.tolerance:g} %)\nverdict: {res.verdict}",
        markup=False, highlight=False,
    )  # fmt: skip
    return val.passed


def print_sorties(flown: SortiesFlown, *, as_json: bool) -> None:
    """The validation of sortie files: the usual figures, then energy per sortie."""
    if emitted(flown, as_json):
        return
    print_validation(flown.validation, as_json=False)
    out_console(as_json).print(
        table(
            "sorties (energy planned vs BATTERY_STATUS)",
            ["sortie", "file", "visits", "planned Wh", "used Wh", "energy left at landing % (plan)"],
            [[f.number, f.file, f"{f.visits_flown}/{f.visits_planned}", f.energy_planned_wh,
              f.energy_used_wh, f.reserve_pct_left_planned] for f in flown.flights],
        )
    )  # fmt: skip


MissionsArg = Annotated[
    list[Path] | None,
    typer.Argument(
        help="Mission file (.waypoints, .plan, .geojson, .kml); several: sortie files "
        "(compile --sorties), flown in order with a battery swap between them.",
        show_default=False,
    ),
]
FlyLapsOpt = Annotated[
    int | None,
    typer.Option(
        "--fly-laps",
        help="Fly and compare only the first K laps of the mission (default all); with "
        "--plan, the periods of every vehicle's sorties flown (default 3).",
        min=1,
        show_default=False,
    ),
]
ExpectRouteOpt = Annotated[
    str | None,
    typer.Option(
        "--expect-route",
        help="Refuse (before flying) a mission whose lap is not this cycle, e.g. A,B,C,D,C,B "
        "(up to rotation).",
    ),
]
PlanOpt = Annotated[
    Path | None,
    typer.Option(
        "--plan",
        help="A plan.json that run --uavs K or compile --uavs K wrote: fly the whole "
        "operation, every vehicle's sorties and swaps (3 periods each, --fly-laps N: N) or "
        "its K missions together, on stubs or on the autopilots of --connect URL1;URL2;… "
        "(one per vehicle, in order).",
        show_default=False,
    ),
]


WPNAV_REFUSED = (
    "--wpnav-radius-m: --plan flies the plan.json's own timing, planned with the "
    "scenario's WPNAV radius; give the radius in the scenario's [vehicle] radius_m"
)


def _what_to_fly(
    plan: Path | None,
    missions: list[Path] | None,
    uavs: int | None,
    expect_route: str | None,
    wpnav_radius_m: float | None,
) -> tuple[list[Path], int | None]:
    """The files ``validate`` flies and the fleet size: with ``--plan``, the one manifest
    (and its vehicles, read here: its errors name the file), else MISSION...."""
    if plan is not None:
        if wpnav_radius_m is not None:
            raise MavferryError(WPNAV_REFUSED)
        if missions or uavs is not None or expect_route is not None:
            raise MavferryError("--plan flies the plan's own files: give no MISSION, --uavs "
                                "or --expect-route")  # fmt: skip
        return [plan], plan_manifest_uavs(plan)
    if not missions:
        raise MavferryError(
            "Missing argument MISSION (a mission file, sortie files, or --plan PLAN.json)"
        )
    return missions, uavs


TrafficSeedOpt = Annotated[int, typer.Option(help="Seed of the replayed traffic.", min=0)]


def _scenario(
    scenario: str, vehicle: Path | None, wind: str | None, plan: Path | None, uavs: int | None
) -> Scenario:
    """The scenario flown; ``--wind vehicle`` is refused for a fleet (``--plan``, ``--uavs``)."""
    wind_vehicle = wind is not None and wind.strip().lower() == "vehicle"
    sc0 = scenario_of(scenario, vehicle, None if wind_vehicle else wind)
    if wind_vehicle and (plan is not None or fleet_size(sc0, uavs) is not None):
        raise MavferryError(
            "--wind vehicle reads one autopilot's WIND estimate, and a fleet (--plan, --uavs) "
            "is planned for one wind: give --wind SPEED@FROM (or calm)"
        )
    return sc0


@app.command()
def validate(
    scenario: ScenarioArg,
    missions: MissionsArg = None,
    connect: FlightConnectOpt = None,
    speedup: StubSpeedupOpt = 0.0,
    fly_laps: FlyLapsOpt = None,
    seed: TrafficSeedOpt = 0,
    tolerance: ToleranceOpt = 0.02,
    node_radius_m: NodeRadiusOpt = NODE_RADIUS_M,
    timeout_s: HeartbeatTimeoutOpt = None,
    old_timeout: OldTimeoutOpt = None,
    kinematics: AutoKinematicsOpt = None,
    wpnav_radius_m: WpnavRadiusOpt = None,
    vehicle: VehicleOpt = None,
    expect_route: ExpectRouteOpt = None,
    as_json: JsonOpt = False,
    uavs: UavsOpt = None,
    wind: WindOpt = None,
    plan: PlanOpt = None,
) -> None:
    """Upload, fly and follow a mission; compare the flown AD with the planned one (exit 1 on FAIL).

    The plan follows ``--kinematics``; a stub started here flies the same model. With
    --connect the vehicle's ANGLE_MAX and WPNAV_* parameters are read and planned with
    (one note per difference from the [vehicle] profile). With --uavs K, MISSION is the
    plan.json that compile --uavs K wrote (or an older NAME.fleet.json), flown on K stubs or on the K autopilots of
    --connect URL1;URL2;… (one per vehicle, in order; docs/fleet.md). With --plan PLAN.json,
    the whole operation: every vehicle's sorties and swaps (docs/fleet.md)."""
    fly = FlyOptions(connect, speedup, seed, tolerance, node_radius_m,
                     heartbeat_timeout_s(timeout_s, old_timeout))  # fmt: skip
    sc0 = _scenario(scenario, vehicle, wind, plan, uavs)
    missions, uavs = _what_to_fly(plan, missions, uavs, expect_route, wpnav_radius_m)
    kin = auto_kinematics(kinematics)
    sortie_plan = plan is None and len(missions) == 1 and is_sortie_plan(missions[0])
    if uavs is None and plan is None and len(missions) == 1 and not sortie_plan:
        uavs = manifest_uavs(missions[0])  # a mission set's plan.json: its vehicles are K
    if (plan is not None and uavs is None) or sortie_plan:
        if wpnav_radius_m is not None:
            raise MavferryError(WPNAV_REFUSED)
        periods = 3 if fly_laps is None else fly_laps
        passed = validate_plan_cmd(
            sc0, missions[0], fly, kinematics=kin, as_json=as_json, periods=periods
        )
    elif (k := fleet_size(sc0, uavs)) is not None:
        if fly_laps is not None or expect_route is not None or len(missions) > 1:
            raise MavferryError(
                f"--uavs {k}: one fleet manifest; --fly-laps and --expect-route are for one vehicle"
            )
        sc0 = with_wpnav(sc0, wpnav_radius_m)
        flight = None if kin is None else flight_of(sc0, kin)
        passed = validate_fleet_cmd(sc0, k, missions[0], fly, as_json=as_json, flight=flight)
    elif len(missions) > 1:
        if fly_laps is not None:
            raise MavferryError("--fly-laps: sortie files are flown whole")
        flown = validate_sortie_files(
            scenario, missions, fly, kinematics=kin or "constant",
            wpnav_radius_m=wpnav_radius_m, vehicle_path=vehicle, wind=wind,
        )  # fmt: skip
        print_sorties(flown, as_json=as_json)
        passed = flown.passed
    else:
        res = run_validation(
            scenario, missions[0], fly, laps=fly_laps, kinematics=kin,
            wpnav_radius_m=wpnav_radius_m, vehicle_path=vehicle, expect_route=expect_route,
            wind=wind,
        )  # fmt: skip
        print_validation(res, as_json=as_json)
        passed = res.passed
    if not passed:
        raise typer.Exit(1)
