"""``mavferry run``: the whole pipeline — learn, compile, fly in SITL, replay the traffic, report."""

from __future__ import annotations

import dataclasses
import sys
import time
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import typer

from mavferry.cli.common import app, console, emitted, err_console, out_console, table
from mavferry.cli.mission import warn_cap
from mavferry.cli.options import (
    DEFAULT_ALGO,
    AlgoOpt,
    AutoKinematicsOpt,
    EndChoice,
    EndOpt,
    EpisodesOpt,
    FallbackOpt,
    FlightConnectOpt,
    JsonOpt,
    StubSpeedupOpt,
    ToleranceOpt,
    UavsOpt,
    VehicleOpt,
    WindOpt,
    WpnavRadiusOpt,
    auto_kinematics,
    deprecated,
    either,
    flight_of,
    scenario_of,
)
from mavferry.cli.run_fleet import run_fleet_cmd
from mavferry.cli.simulate import ControllerChoice, KnowledgeChoice
from mavferry.core.runfolder import claim_run_folder
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics
from mavferry.planners.compare import planner_label
from mavferry.timing.flight import FlightModel
from mavferry.timing.wind import wind_note

if TYPE_CHECKING:
    from mavferry.pipeline.run import RunOptions, RunReport


class BatteryChoice(StrEnum):
    """``--battery``: the scenario's pack if it declares one, the SITL quad's, or none."""

    auto = "auto"
    default = "default"
    none = "none"


#: ``run --battery`` (issue 16).
BatteryOpt = Annotated[
    BatteryChoice,
    typer.Option(
        "--battery",
        help="auto: sorties on the scenario's [vehicle] pack when it declares one, else no "
        "energy (said so); default: the SITL quad's 5000 mAh 12.6 V pack; none: one mission, "
        "energy ignored.",
    ),
]


def _battery(choice: BatteryChoice) -> Literal["auto", "default", "none"]:
    """The pipeline's battery choice of ``--battery``."""
    if choice is BatteryChoice.none:
        return "none"
    return "default" if choice is BatteryChoice.default else "auto"


RunScenarioArg = Annotated[
    str,
    typer.Argument(
        help="Scenario TOML file, or the name of a bundled one (network1, network1-quad, ...: "
        "`mavferry scenarios` lists them).",
        show_default=True,
    ),
]
RunLapsOpt = Annotated[
    int,
    typer.Option(
        "--laps",
        help="Laps of the mission: times the cycle is flown (default 20, as compile; at "
        "least 3 here).",
        min=3,
    ),
]
#: The comparison of online controllers (issue 18, :mod:`mavferry.pipeline.adaptive_report`).
CompareControllerOpt = Annotated[
    ControllerChoice | None,
    typer.Option(
        "--controller",
        help="Compare the online controllers and highlight this one: fixed (oracle cycle), "
        "replan, or a learner's state-feedback policy.",
        show_default=False,
    ),
]
CompareKnowledgeOpt = Annotated[
    KnowledgeChoice | None,
    typer.Option(
        "--knowledge",
        help="Compare the online controllers; this knowledge is highlighted and plotted "
        "over time (default beacons).",
        show_default=False,
    ),
]
AdaptiveOpt = Annotated[
    bool | None,
    typer.Option(
        "--adaptive/--no-adaptive",
        help="Compare the online controllers under every knowledge (default: when the "
        "traffic is not stationary Poisson).",
        show_default=False,
    ),
]
AdaptiveHoursOpt = Annotated[
    float | None,
    typer.Option(
        "--adaptive-duration-h",
        help="Simulated hours of each flight of the comparison (default 10).",
        min=0.01,
        show_default=False,
    ),
]
AdaptiveEpisodesOpt = Annotated[
    int | None,
    typer.Option(
        "--adaptive-episodes",
        help="Training episodes of every learner of the comparison (default td0 its own, dqn 40).",
        min=1,
        show_default=False,
    ),
]


@app.command("run")
def run_cmd(
    scenario: RunScenarioArg = "network1",
    algo_opt: AlgoOpt = DEFAULT_ALGO,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder (default runs/<scenario>-<algo>-<seed>/)."),
    ] = None,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of training, simulation and replay.", min=0)
    ] = 0,
    episodes: EpisodesOpt = None,
    laps: RunLapsOpt = 20,
    end: EndOpt = EndChoice.rtl,
    connect: FlightConnectOpt = None,
    speedup: StubSpeedupOpt = 0.0,
    tolerance: ToleranceOpt = 0.02,
    kinematics: AutoKinematicsOpt = None,
    wpnav_radius_m: WpnavRadiusOpt = None,
    vehicle: VehicleOpt = None,
    fallback: FallbackOpt = None,
    uavs: UavsOpt = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite an earlier run's files.")
    ] = False,
    battery: BatteryOpt = BatteryChoice.auto,
    as_json: JsonOpt = False,
    # ---- issue 18: the comparison of online controllers (mavferry.pipeline.adaptive_report)
    controller: CompareControllerOpt = None,
    knowledge: CompareKnowledgeOpt = None,
    adaptive: AdaptiveOpt = None,
    adaptive_duration_h: AdaptiveHoursOpt = None,
    old_adaptive_hours: Annotated[
        float | None, deprecated("--adaptive-hours", "--adaptive-duration-h", min=0.01)
    ] = None,
    adaptive_episodes: AdaptiveEpisodesOpt = None,
    wind: WindOpt = None,
) -> None:
    """Learn a route, compile it, fly it in SITL and write report.md/report.json + pictures;
    on traffic that changes (or when asked), compare the online controllers too."""
    from mavferry.pipeline import adaptive_report
    from mavferry.pipeline.run import RunOptions, default_out_dir
    from mavferry.pipeline.run_fleet import fleet_run_size

    t0 = time.monotonic()
    algo = algo_opt.value
    sc = scenario_of(scenario, vehicle, wind, connect=connect)
    k = fleet_run_size(sc, uavs)
    compare = adaptive_report.plan(
        sc, controller=None if controller is None else str(controller.value),
        knowledge=None if knowledge is None else knowledge.value, adaptive=adaptive,
        hours=either(adaptive_duration_h, old_adaptive_hours, "--adaptive-duration-h",
                     "--adaptive-hours", None),
        episodes=adaptive_episodes, seed=seed,
        uavs=None if uavs is None else (k or 1),
    )  # fmt: skip
    kin: Kinematics = auto_kinematics(kinematics) or "constant"
    flight = flight_of(sc, kin, wpnav_radius_m)
    opts = RunOptions(
        algo=algo, seed=seed, episodes=episodes, laps=laps,
        end="land" if end is EndChoice.land else "rtl", connect=connect, speedup=speedup,
        tolerance=tolerance, scenario_arg=scenario, force=force,
        fallback=None if fallback is None else "best-cycle", battery=_battery(battery),
        adaptive=compare,
    )  # fmt: skip
    if k is not None:  # K ferries (issue 17, docs/fleet.md)
        return run_fleet_cmd(sc, k, opts, flight, out, as_json=as_json)
    rep = _run_single(sc, out or default_out_dir(sc, algo, seed), opts, flight, kinematics,
                      as_json=as_json)  # fmt: skip
    if not emitted(rep, as_json):
        print_run(rep, seed, time.monotonic() - t0)
    if not rep.passed:
        raise typer.Exit(1)


def _run_single(
    sc: Scenario,
    out: Path,
    opts: RunOptions,
    flight: FlightModel,
    kinematics: AutoKinematicsOpt,
    *,
    as_json: bool,
) -> RunReport:
    """One ferry: the vehicle's parameters with ``--connect``, the notes, the folder taken
    first (one run at a time; an interrupted run's files are replaced), the job."""
    from mavferry.cli.validate import flight_progress
    from mavferry.pipeline.mission_link import connected_flight
    from mavferry.pipeline.run import run, run_files
    from mavferry.pipeline.sorties import run_battery

    con = out_console(as_json)
    if opts.connect is not None:  # plan (and train) with the vehicle's own parameters (issue 13)
        flight, notes = connected_flight(
            opts.connect, flight, auto_kinematics(kinematics), speed_m_s=sc.uav.speed_m_s
        )
        for note in notes:
            (err_console if as_json else con).print(f"note: {note}", markup=False)
    # the pack the run will fly (a chosen pack makes it a vehicle, no longer the ideal ferry)
    warn_cap(sc, run_battery(flight.profile, opts.battery).profile, flight.kinematics)
    if (wnote := wind_note(flight.wind, flight.kinematics)) is not None:
        (err_console if as_json else con).print(wnote, markup=False, highlight=False)
    with (
        claim_run_folder(out, run_files(opts.algo), force=opts.force) as claim,
        flight_progress(enabled=True) as on_visit,
    ):
        return run(
            sc, out, dataclasses.replace(opts, force=opts.force or claim.incomplete),
            flight=flight, on_visit=on_visit, progress=True,
            log=(lambda msg: print(msg, file=sys.stderr)) if as_json else _plain(con),
        )  # fmt: skip


def print_run(rep: RunReport, seed: int, wall_s: float) -> None:
    """``run``'s tables: the routes against the baselines, the energy, the validation, the
    online controllers, the report's path."""
    from mavferry.cli.validate import print_validation
    from mavferry.pipeline import adaptive_report

    con, sc, tr = console, rep.scenario, rep.train
    if tr.fallback is not None:
        con.print(f"not flown: {tr.algo}'s route; flown instead: {tr.fallback}")
    con.print(
        table(
            f"{sc.name}: {tr.algo} route vs baselines (direct-flight lower bound LB "
            f"{tr.lower_bound_s:.2f} s)",
            ["planner", "route", "AD s", "AD/LB"],
            [
                [
                    planner_label(r) + (" (flown)" if r.get("flown") else ""),
                    ",".join(r["route"]),
                    r["ad_s"],
                    r["vs_lower_bound"],
                ]
                for r in tr.rows
            ],
        )
    )
    if rep.energy is not None:  # the battery planned with (issue 16)
        con.print(table("energy", ["figure", "value"], _energy_rows(rep.energy, rep.sorties)))
    print_validation(rep.validation, as_json=False)
    if rep.adaptive is not None:
        ad = rep.adaptive
        con.print(table(f"{sc.name}: online controllers, {ad['hours']:g} h each, seed {seed} "
                        f"({ad['traffic']['model']} traffic; {ad['flights_note']}; compared {ad['why']})",
                        *adaptive_report.table_rows(ad)))  # fmt: skip
    con.print(f"report: {rep.report_md}  ({wall_s:.1f} s)")


def _energy_rows(energy: dict[str, Any], sorties: dict[str, Any] | None) -> list[list[Any]]:
    """The rows of run's energy table: the pack and its source, the sorties, the AD with and
    without the time on the ground, the power model's speeds."""
    if energy["energy"] == "ignored" or sorties is None:
        return [["battery_source", energy["battery_source"]], ["energy", "energy ignored"]]
    pm = energy["power_model"]
    down = f"{sorties['swap_s']:g} s swap" if sorties.get("charge_w") is None else (
        f"charge at {sorties['charge_w']:g} W"
    )  # fmt: skip
    return [
        ["battery_source", energy["battery_source"]],
        ["pack", f"{energy['battery_mah']:g} mAh at {energy['battery_v']:g} V, "
                 f"{energy['reserve_pct']:g} % reserve ({energy['usable_wh']:.1f} Wh usable)"],
        ["sorties", f"{sorties['count']} ({down} each"
                    + (f", based at {sorties['base']})" if sorties.get("base") else ")")],
        ["energy planned Wh", f"{sorties['energy_wh']:.1f}"],
        ["AD s with the time on the ground", f"{sorties['ad_with_swaps_s']:.2f}"],
        ["AD s if it never landed", f"{sorties['ad_without_swaps_s']:.2f}"],
        ["power model m/s planned / flown",
         f"{pm['planned_speed_m_s']:.2f} / {pm['flown_speed_m_s']:.2f} (fit "
         f"{pm['fit_m_s'][0]:g}-{pm['fit_m_s'][1]:g})"],
        ["power_model_extrapolated", str(energy["power_model_extrapolated"]).lower()],
    ]  # fmt: skip


def _plain(con: Any) -> Any:
    """``con.print`` without rich markup: log lines name ``[vehicle]`` keys literally."""
    return lambda msg: con.print(msg, markup=False, soft_wrap=True)  # a log line is not cut
