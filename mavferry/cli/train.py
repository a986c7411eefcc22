"""``mavferry train``: learn a route with td0 or dqn, compare it with the baselines, save it.

torch is imported only for ``--algo dqn`` (or ``--from`` of a dqn model).
``--kinematics multicopter`` trains the learners on the multicopter step
durations (:class:`mavferry.dtn.env.FerryEnv`) and scores every route under
that model; the saved model records it and ``--from`` re-extracts under it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from mavferry.cli.common import app, emit_json, err_console, out_console, say, table
from mavferry.cli.mission import warn_cap
from mavferry.cli.options import (
    DEFAULT_ALGO,
    AlgoOpt,
    EpisodesOpt,
    JsonOpt,
    KinematicsChoice,
    SimLapsOpt,
    UavsOpt,
    VehicleOpt,
    WindOpt,
    WpnavRadiusOpt,
    deprecated,
    either,
    flight_of,
    kinematics_of,
    scenario_of,
)
from mavferry.core.errors import MavferryError
from mavferry.core.io import check_new_file
from mavferry.core.vehicle import Kinematics
from mavferry.pipeline.train import (
    load_saved,
    output_files,
    reextract_and_compare,
    save_outputs,
    train_and_compare,
    train_fleet,
)
from mavferry.planners.compare import planner_label, sim_laps_note
from mavferry.timing.wind import wind_note

if TYPE_CHECKING:
    from mavferry.pipeline.fleet_learn import FleetComparison
    from mavferry.pipeline.train import TrainReport

TrainKinematicsOpt = Annotated[
    KinematicsChoice | None,
    typer.Option(
        "--kinematics",
        help="Timing model the learners train on and the routes are scored under: constant "
        "velocity, or the multicopter of the scenario's [vehicle] (default constant; with "
        "--from, the model's own).",
        show_default=False,
    ),
]


LoadOpt = Annotated[
    Path | None,
    typer.Option(
        "--from",
        help="A train --out folder: re-extract the route of its model.",
        show_default=False,
    ),
]


@app.command("train")
def train_cmd(
    scenario: Annotated[
        str | None,
        typer.Argument(
            help="Scenario TOML file or bundled name (network1); optional with --from.",
            show_default=False,
        ),
    ] = None,
    algo_opt: AlgoOpt = DEFAULT_ALGO,
    episodes: EpisodesOpt = None,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of training and evaluation.", min=0)
    ] = 0,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Folder to write the model, route.json, metrics.json, PNG."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite files in --out.")] = False,
    as_json: JsonOpt = False,
    load: LoadOpt = None,
    old_load: Annotated[Path | None, deprecated("--load", "--from")] = None,
    polish_opt: Annotated[
        bool,
        typer.Option("--polish", help="Also report a local search from the learned route."),
    ] = False,
    sim_laps: SimLapsOpt = 400,
    kinematics: TrainKinematicsOpt = None,
    vehicle: VehicleOpt = None,
    wpnav_radius_m: WpnavRadiusOpt = None,
    uavs: UavsOpt = None,
    wind: WindOpt = None,
) -> None:
    """Train a learner, extract its route and compare it with the baselines (with --uavs K:
    td0 for K ferries against every fleet strategy)."""
    algo = algo_opt.value
    load = either(load, old_load, "--from", "--load", None)
    kin_opt = None if kinematics is None else kinematics_of(kinematics)
    if (k := _fleet_k(scenario, uavs, load, vehicle)) is not None:
        refuse_fleet_options(k, algo=algo, out=out, polish=polish_opt, kinematics=kin_opt)
        assert scenario is not None
        _print_fleet(
            train_fleet(scenario_of(scenario, vehicle), k, episodes=episodes, seed=seed,
                        laps=sim_laps, progress=True),
            as_json, sim_laps,
        )  # fmt: skip
        return
    if load is not None:
        saved = load_saved(load, scenario)
        sc = scenario_of(saved.scenario_arg, vehicle, wind)
        # the model's own profile unless the command line gives one
        own = vehicle is None and wpnav_radius_m is None
        flight = None if own else flight_of(sc, kin_opt or "constant", wpnav_radius_m)
        rep = reextract_and_compare(
            saved, sc, seed=seed, laps=sim_laps, kinematics=kin_opt, flight=flight,
            polish_route=polish_opt,
        )  # fmt: skip
        algo = saved.algo
    else:
        if scenario is None:
            raise MavferryError("missing SCENARIO (a TOML file or a bundled name)")
        sc = scenario_of(scenario, vehicle, wind)
        kin: Kinematics = kin_opt or "constant"
        model = flight_of(sc, kin, wpnav_radius_m)
        say(err_console, wind_note(model.wind, kin))
        if out is not None:
            for name in output_files(algo):
                check_new_file(out / name, force)
        if kin == "multicopter":
            warn_cap(sc, model.profile, kin)
        rep = train_and_compare(
            sc, algo, episodes=episodes, seed=seed, laps=sim_laps, flight=model,
            polish_route=polish_opt, progress=True,
        )  # fmt: skip
        if out is not None:
            save_outputs(out, rep, scenario_arg=scenario)
    _print_train(rep, sc.name, algo, seed, sim_laps, out if load is None else None, as_json)


def _print_train(
    rep: TrainReport,
    name: str,
    algo: str,
    seed: int,
    sim_laps: int,
    wrote: Path | None,
    as_json: bool,
) -> None:
    """``train``'s table: the learned route against the baselines, then its cost (or the
    JSON); ``wrote``: the --out folder written."""
    warning = rep.warning()
    note = sim_laps_note(rep.rows, sim_laps)
    if as_json:
        say(err_console, warning, note)
        emit_json(rep.to_json())
        return
    con = out_console(as_json)
    say(con, warning)
    model_txt = "" if rep.kinematics == "constant" else f", {rep.kinematics} kinematics"
    lb = rep.lower_bound_s
    con.print(
        table(
            f"{name}: {algo} (seed {seed}) vs baselines, direct-flight lower bound LB {lb:.2f} s{model_txt}",
            ["planner", "route", "AD s", "sim AD s (±95%)", "AD/LB", "lap s"],
            [
                [
                    planner_label(r),
                    ",".join(r["route"]),
                    r["ad_s"],
                    f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}",
                    r["vs_lower_bound"],
                    r["lap_s"],
                ]
                for r in rep.rows
            ],
        )
    )
    say(con, note)
    train_txt = "-" if rep.train_s is None else f"{rep.train_s:.1f} s"
    con.print(
        f"route from {rep.how()}; train wall time {train_txt}; peak RSS {rep.peak_rss_mb:.0f} MB"
    )
    if wrote is not None:
        con.print(f"wrote {wrote}/ ({', '.join(output_files(algo))})")


def _fleet_k(
    scenario: str | None, uavs: int | None, load: Path | None, vehicle: Path | None
) -> int | None:
    """K for ``train --uavs K`` (or the scenario's ``[fleet] uavs``), None for today's
    single-ferry train (K = 1)."""
    if load is not None or scenario is None:
        if uavs is not None and uavs != 1:
            raise MavferryError(f"--uavs {uavs}: not with --from (train --uavs saves no model)")
        return None
    from mavferry.pipeline.run_fleet import fleet_run_size

    return fleet_run_size(scenario_of(scenario, vehicle), uavs)


def refuse_fleet_options(
    k: int, *, algo: str, out: Path | None, polish: bool, kinematics: Kinematics | None
) -> None:
    """One line (exit 2) for what ``train --uavs K`` does not do."""
    who = f"{k} ferries (--uavs or the scenario's [fleet] uavs; --uavs 1 trains one)"
    if algo != "td0":
        raise MavferryError(f"{who}: only --algo td0 learns for a fleet ({algo} does not)")
    for flag, given in (("--out", out is not None), ("--polish", polish)):
        if given:
            raise MavferryError(f"{who}: {flag} is not supported for a fleet yet")
    if kinematics not in (None, "constant"):
        raise MavferryError(
            f"{who}: fleet plans are scored on the constant model only "
            "(--kinematics multicopter is not supported for fleets yet)"
        )


def _print_fleet(rep: FleetComparison, as_json: bool, sim_laps: int) -> None:
    learned = rep.learned
    warning = learned["warning"]
    rows = [learned, *rep.planners]
    note = sim_laps_note([r | {"name": r["strategy"]} for r in rows if "sim_laps" in r], sim_laps)
    if as_json:
        say(err_console, warning, note)
        emit_json(rep.to_json())
        return
    con = out_console(as_json)
    say(con, warning, note)
    best = min(r["ad_s"] for r in rep.planners)

    def sim(r: dict[str, Any]) -> str:
        return "-" if r["sim_ad_s"] is None else f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}"

    con.print(
        table(
            f"{rep.scenario.name}: td0 for {rep.uavs} ferries (seed {rep.seed}) vs the fleet "
            f"strategies, K-ferry lower bound LB_K {rep.lower_bound_s:.2f} s (direct flight + the least wait)",
            ["strategy", "routes", "phase s", "AD s", "sim AD s (±95%)", "AD/LB_K",
             "AD/best planner", "plan s"],
            [
                [r["strategy"], " | ".join(",".join(x) for x in r["routes"]),
                 ",".join(f"{x:.1f}" for x in r["offsets_s"]), f"{r['ad_s']:.2f}", sim(r),
                 f"{r['vs_lower_bound']:.2f}", f"{r['ad_s'] / best:.3f}", f"{r['plan_s']:.1f}"]
                for r in rows
            ],
        )
    )  # fmt: skip
    say(con,
        f"learned plan: {learned['extraction']}; warm start {learned['reference']['strategy']} "
        f"{learned['reference_ad_s']:.2f} s (learned/warm start {learned['vs_reference']:.3f}); "
        f"train wall time {learned['train_s']:.1f} s (warm-start planning included)",
    )  # fmt: skip
