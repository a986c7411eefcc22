"""``mavferry run``: the whole pipeline — learn, compile, fly in SITL, replay the traffic, report."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from mavferry.cli.common import app, check_new_file, emit_json, out_console, table
from mavferry.cli.mission import WpnavRadiusOpt, vehicle_profile, warn_cap
from mavferry.cli.plan import VehicleOpt, with_vehicle
from mavferry.cli.validate import AutoKinematicsOpt, kinematics_of
from mavferry.core.errors import MavferryError
from mavferry.core.vehicle import Kinematics

RUN_FILES = (
    "mission.waypoints",
    "mission.plan",
    "route.geojson",
    "route.kml",
    "route_map.png",
    "ad_vs_baselines.png",
    "report.md",
    "report.json",
)


@app.command("run")
def run_cmd(
    scenario: Annotated[
        str,
        typer.Argument(help="Scenario TOML file or bundled name.", show_default=True),
    ] = "network1",
    algo: Annotated[str, typer.Option("--algo", help="Learner: td0 or dqn.")] = "td0",
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder (default runs/<scenario>-<algo>-<seed>/)."),
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of training, simulation and replay.", min=0)] = 0,
    episodes: Annotated[
        int | None, typer.Option(help="Training episodes (default: the learner's).", min=1)
    ] = None,
    laps: Annotated[int, typer.Option(help="Laps of the compiled mission.", min=3)] = 20,
    end: Annotated[str, typer.Option(help="After the last lap: rtl or land.")] = "rtl",
    connect: Annotated[
        str | None,
        typer.Option(help="Validate on this autopilot instead of a sitl-stub started here."),
    ] = None,
    speedup: Annotated[
        float, typer.Option(help="Stub speed-up (0 = as fast as possible).", min=0)
    ] = 0.0,
    tolerance: Annotated[
        float, typer.Option(help="Validation tolerance (relative).", min=0)
    ] = 0.02,
    kinematics: AutoKinematicsOpt = None,
    wpnav_radius_m: WpnavRadiusOpt = None,
    vehicle: VehicleOpt = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite an earlier run's files.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print report.json on stdout.")] = False,
) -> None:
    """Learn a route, compile it, fly it in SITL and write report.md/report.json + pictures."""
    from mavferry.cli.plan import route_row
    from mavferry.cli.train import (
        ALGOS,
        OUT_FILES,
        peak_rss_mb,
        resolve_scenario,
        run_training,
        save_outputs,
    )
    from mavferry.cli.validate import flight_progress, print_validation
    from mavferry.learners import registry
    from mavferry.mission.compiler import compile_mission
    from mavferry.mission.formats import write_mission
    from mavferry.pipeline import plots
    from mavferry.pipeline.report import write_report
    from mavferry.pipeline.validate import choose_kinematics, probe_url, validate_mission
    from mavferry.planners.baselines import best_cycle, greedy, round_robin, tsp
    from mavferry.timing.legs import analytic_ad_under, lap_time_under, lower_bound_under
    from mavferry.timing.search import best_cycle_under

    t0 = time.monotonic()
    if algo not in ALGOS:
        raise MavferryError(f"--algo {algo!r}: choose one of {', '.join(ALGOS)}")
    if end not in ("rtl", "land"):
        raise MavferryError(f"--end {end!r}: choose rtl or land")
    sc = with_vehicle(resolve_scenario(scenario), vehicle)
    profile = vehicle_profile(sc, wpnav_radius_m)
    out = out or Path("runs") / f"{sc.name}-{algo}-{seed}"
    for name in (*registry.get(algo).model_files, *OUT_FILES, *RUN_FILES):
        check_new_file(out / name, force)
    con = out_console(as_json)
    log = (lambda msg: print(msg, file=sys.stderr)) if as_json else con.print
    kin: Kinematics = kinematics_of(kinematics) or "constant"
    if connect is not None:  # plan (and train) with the vehicle's own parameters
        facts = probe_url(connect, profile, speed_m_s=sc.uav.speed_m_s)
        profile, kin = facts.profile, choose_kinematics(kinematics_of(kinematics), facts)
        for note in facts.notes:
            log(f"note: {note}")
    warn_cap(sc, profile, kin)

    # 1. learn on the chosen model's leg durations (multicopter: corner-aware steps), score under it
    model_txt = "" if kin == "constant" else f", {kin} kinematics"
    log(f"[1/4] training {algo} on {sc.name} (seed {seed}{model_txt})")
    res = run_training(
        sc,
        algo,
        episodes=episodes,
        seed=seed,
        progress=True,
        kinematics=kin,
        profile=None if kin == "constant" else profile,
    )
    rss = peak_rss_mb()
    route = res.route
    plans = {
        "round-robin": round_robin(sc),
        "tsp": tsp(sc),
        "greedy": greedy(sc),
        "best-cycle": best_cycle(sc),
    }
    if kin == "multicopter":
        plans["best-cycle-mc"] = best_cycle_under(
            sc, "multicopter", starts=[route], profile=profile
        )
    row_kw: dict[str, Any] = {"seed": seed, "laps": 400, "kinematics": kin, "profile": profile}
    rows = [route_row(sc, algo, route, **row_kw) | {"learned": True}]
    rows += [route_row(sc, k, r, **row_kw) for k, r in plans.items()]
    lb = lower_bound_under(sc, kin, profile)
    both = [
        {
            "name": name,
            "route": list(r.nodes),
            "constant_lap_s": lap_time_under(sc, r, "constant"),
            "constant_ad_s": analytic_ad_under(sc, r, "constant"),
            "multicopter_lap_s": lap_time_under(sc, r, "multicopter", profile),
            "multicopter_ad_s": analytic_ad_under(sc, r, "multicopter", profile),
        }
        for name, r in [(algo, route), *plans.items()]
    ]
    train_doc: dict[str, Any] = {
        "scenario": sc.name, "algo": algo, "seed": seed, "route": list(route.nodes),
        "ad_s": rows[0]["ad_s"], "sim_ad_s": rows[0]["sim_ad_s"], "sim_ci95_s": rows[0]["sim_ci95_s"],
        "extraction": res.extraction.how, "train_s": res.train_s, "peak_rss_mb": rss,
        "lower_bound_s": lb, "episodes": res.config["episodes"], "steps": res.steps, "routes": rows,
        "kinematics": kin,
    }  # fmt: skip
    save_outputs(out, res, train_doc, scenario_arg=scenario)

    # 2. compile
    log(f"[2/4] compiling {route} into a {laps}-lap mission")
    cm = compile_mission(
        sc,
        route,
        laps=laps,
        end="land" if end == "land" else "rtl",
        kinematics=kin,
        profile=profile,
    )
    files = []
    for name in ("mission.waypoints", "mission.plan", "route.geojson", "route.kml"):
        files.append(write_mission(cm, out / name, force=True).name)

    # 3. fly and validate
    log(
        f"[3/4] flying it in {'sitl-stub' if connect is None else connect} and replaying the traffic"
    )
    with flight_progress(enabled=True) as on_visit:
        val = validate_mission(
            sc, cm.mission, where=str(out / "mission.waypoints"), connect=connect,
            speedup=speedup, seed=seed, tolerance=tolerance, on_visit=on_visit,
            kinematics=kin, profile=profile,
        )  # fmt: skip

    # 4. report
    log("[4/4] writing the report")
    plots.route_map(sc, cm.route, out / "route_map.png",
                    title=f"{sc.name}: {algo} route {cm.route} (AD {rows[0]['ad_s']:.1f} s)")  # fmt: skip
    plots.ad_bars(
        rows, lb, out / "ad_vs_baselines.png", title=f"{sc.name}: average delay by planner"
    )
    s = cm.summary()
    doc = {
        "scenario": {
            "name": sc.name, "file": sc.source, "nodes": sc.n, "speed_m_s": sc.uav.speed_m_s,
            "altitude_m": sc.uav.altitude_m, "hover_s": sc.uav.hover_s, "total_rate": sc.total_rate,
        },
        "train": train_doc,
        "kinematics": kin,
        "routes": rows,
        "lower_bound_s": lb,
        "both_models": both,
        "mission": {
            "route_flown": list(cm.route.nodes), "laps": cm.laps, "items": len(cm.mission),
            "lap_length_m": cm.lap_length_m, "lap_time_s": cm.lap_time_s,
            "total_time_s": cm.total_time_s, "files": files, "summary": s,
        },
        "validation": val.to_json(),
        "verdict": val.verdict,
        "out_dir": str(out),
        "wall_s": time.monotonic() - t0,
    }  # fmt: skip
    md, _ = write_report(out, doc)
    if as_json:
        emit_json(doc)
    else:
        con.print(
            table(
                f"{sc.name}: {algo} route vs baselines (lower bound {lb:.2f} s)",
                ["planner", "route", "AD s", "AD/LB"],
                [[r["name"], ",".join(r["route"]), r["ad_s"], r["vs_lower_bound"]] for r in rows],
            )
        )
        print_validation(val, as_json=False)
        con.print(f"report: {md}  ({time.monotonic() - t0:.1f} s)")
    if not val.passed:
        raise typer.Exit(1)
