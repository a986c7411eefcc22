"""The ``run`` job: learn a route, compile it, fly it in SITL, replay the traffic, report.

:func:`run` returns a :class:`RunReport`; :mod:`mavferry.pipeline.report` renders it
(``report.md``, ``report.json``) and the CLI prints it. Progress goes to the
``log`` and ``on_visit`` callbacks the caller gives.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from mavferry.core.errors import MavferryError
from mavferry.core.io import path_inside, safe_folder_name
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.mission.compiler import CompiledMission, compile_mission
from mavferry.mission.formats import write_mission
from mavferry.pipeline import adaptive_report, plots
from mavferry.pipeline.report import cap_warning, with_operator, write_report
from mavferry.pipeline.sorties import BatteryChoice, prepare_battery
from mavferry.pipeline.train import (
    OUT_FILES,
    TrainReport,
    output_files,
    save_outputs,
    train_and_compare,
)
from mavferry.pipeline.validate import FlyOptions, ValidationResult, validate_mission
from mavferry.planners.compare import planner_label
from mavferry.timing.flight import (
    ConstantFlight,
    FlightModel,
    MulticopterFlight,
    flight_or_constant,
)

#: Files a run writes besides the learner's model and :data:`~mavferry.pipeline.train.OUT_FILES`.
RUN_FILES = (
    "mission.waypoints",
    "mission.plan",
    "route.geojson",
    "route.kml",
    "route_map.png",
    "ad_vs_baselines.png",
    "report.md",
    "report.json",
    adaptive_report.PLOT_FILE,
)
MISSION_FILES = RUN_FILES[:4]


class RouteRefused(MavferryError):
    """The learned route is not a settled cycle over every node, and no fallback was asked."""

    exit_code = 1


def flown_ad(train: TrainReport) -> float:
    """Analytic AD of the route the run flies (the learned one, or the fallback's)."""
    flown = [r for r in train.rows if r.get("flown")]
    return float((flown[0] if flown else train.rows[0])["ad_s"])


def run_files(algo: str) -> tuple[str, ...]:
    """Every file ``run`` writes into its folder for ``algo`` (``--force`` guards them)."""
    return (*output_files(algo), *RUN_FILES)


#: The folder every default run folder is made in.
RUNS_DIR = Path("runs")


def default_out_dir(scenario: Scenario, algo: str, seed: int) -> Path:
    """``runs/<scenario name>-<algo>-<seed>/``, the name made a safe single folder name
    (``name = "../../x"`` or an absolute name cannot lead out of ``runs/``)."""
    return path_inside(
        RUNS_DIR, f"{safe_folder_name(scenario.name)}-{safe_folder_name(algo)}-{seed}"
    )


@dataclass(frozen=True)
class RunReport:
    """Everything ``mavferry run`` found, typed; :meth:`to_json` is ``report.json``."""

    scenario: Scenario
    train: TrainReport
    compiled: CompiledMission
    files: list[str]
    validation: ValidationResult
    both_models: list[dict[str, Any]]
    """Lap and AD of every planner's route under both timing models."""
    out_dir: Path
    report_md: Path
    wall_s: float
    sorties: dict[str, Any] | None = None
    """The sortie plan and its flights (issue 16); None with ``--battery none``."""
    energy: dict[str, Any] | None = None
    """The pack planned with and its source (:func:`mavferry.pipeline.sorties.energy_summary`)."""
    adaptive: dict[str, Any] | None = None
    """The comparison of online controllers (issue 18, :mod:`mavferry.pipeline.adaptive_report`)."""
    warnings: tuple[str, ...] = ()
    """Warnings of the run (the speed cap) that the report carries."""

    @property
    def passed(self) -> bool:
        """The flight delivered the planned AD within tolerance."""
        return self.validation.passed

    @property
    def verdict(self) -> str:
        """PASS or FAIL."""
        return self.validation.verdict

    def to_json(self) -> dict[str, Any]:
        """The run document (``report.json``; keys in :func:`mavferry.pipeline.report.write_report`)."""
        doc = with_operator(self.out_dir, self.document())
        return doc if self.adaptive is None else doc | {"adaptive": self.adaptive}

    def document(self) -> dict[str, Any]:
        """The JSON document of the run, as written before the operator's section."""
        sc, cm, val, energy = self.scenario, self.compiled, self.validation, self.energy
        return {
            "warnings": list(self.warnings),
            "battery_source": None if energy is None else energy["battery_source"],
            "power_model_extrapolated": None if energy is None
            else energy["power_model_extrapolated"],
            "energy": energy,
            "sorties": self.sorties,
            "scenario": scenario_json(sc),
            "train": self.train.to_json(),
            "kinematics": self.train.kinematics,
            "routes": self.train.rows,
            "lower_bound_s": self.train.lower_bound_s,
            "both_models": self.both_models,
            "mission": {
                "route_flown": list(cm.route.nodes), "laps": cm.laps, "items": len(cm.mission),
                "lap_length_m": cm.lap_length_m, "lap_time_s": cm.lap_time_s,
                "total_time_s": cm.total_time_s, "files": self.files, "summary": cm.summary(),
                "cruise_m_s": cm.cruise_m_s,
            },
            "validation": val.to_json(),
            "verdict": val.verdict,
            "out_dir": str(self.out_dir),
            "wall_s": self.wall_s,
        }  # fmt: skip


def scenario_json(sc: Scenario) -> dict[str, Any]:
    """The ``scenario`` section of a run document."""
    return {
        "name": sc.name, "file": sc.source, "nodes": sc.n, "speed_m_s": sc.uav.speed_m_s,
        "altitude_m": sc.uav.altitude_m, "hover_s": sc.uav.hover_s, "total_rate": sc.total_rate,
    }  # fmt: skip


@dataclass(frozen=True)
class RunOptions:
    """What ``mavferry run`` was asked for (one ferry), besides the scenario and the model."""

    algo: str = "td0"
    seed: int = 0
    episodes: int | None = None
    """Training episodes (None: the learner's default)."""
    laps: int = 20
    end: Literal["rtl", "land"] = "rtl"
    connect: str | None = None
    """Fly on this autopilot instead of a stub started here."""
    speedup: float = 0.0
    tolerance: float = 0.02
    scenario_arg: str = ""
    """The SCENARIO argument as given (recorded with the training outputs)."""
    force: bool = False
    fallback: Literal["best-cycle"] | None = None
    battery: BatteryChoice = "auto"
    adaptive: adaptive_report.AdaptiveRequest | None = None

    @property
    def fly(self) -> FlyOptions:
        """How the run's missions are flown (``validate``'s options)."""
        return FlyOptions(self.connect, self.speedup, self.seed, self.tolerance)


@dataclass(frozen=True)
class _Job:
    """One run under way: what every step reads."""

    sc: Scenario
    out: Path
    opts: RunOptions
    flight: FlightModel
    """The model of the pack flown (the battery's profile)."""
    log: Callable[[str], None]
    on_visit: Callable[[str, int, float], None] | None
    t0: float
    energy: dict[str, Any] | None
    warnings: tuple[str, ...]


def run(
    scenario: Scenario,
    out: Path,
    opts: RunOptions | None = None,
    *,
    flight: FlightModel | None = None,
    log: Callable[[str], None] = lambda msg: None,
    on_visit: Callable[[str, int, float], None] | None = None,
    progress: bool = False,
) -> RunReport:
    """Learn, compile, fly, replay, report: the whole pipeline into ``out``.

    The caller has checked that ``out``'s files may be written (:func:`run_files`).
    ``flight`` is the run's flight model (default: constant, the scenario's ``[vehicle]``);
    training and every score use it. The mission is planned, written and flown as
    sorties (``mission-s01.waypoints``, ..., one file per distinct sortie:
    :func:`mavferry.pipeline.sorties.write_sortie_files`; ``force`` lets them replace
    earlier files) on the profile's pack, or the SITL quad's default pack with
    ``battery="default"`` (said so in the log and the report:
    :func:`mavferry.pipeline.sorties.run_battery`), and the validated AD includes the
    swaps (:mod:`mavferry.pipeline.sorties`); without a pack (``battery="none"``, or
    ``auto`` and none declared) it flies one mission and ignores energy.

    A learned route that misses nodes or never settled into a cycle is not flown:
    without ``fallback`` the run stops with a :class:`RouteRefused` (exit 1) after
    saving the training outputs; with ``fallback="best-cycle"`` it compiles and flies
    the search's best cycle (under multicopter, ``best-cycle-mc``) instead, named as
    such in the report (``train.fallback``) and every table.

    ``adaptive`` (:func:`mavferry.pipeline.adaptive_report.plan`): after the report, fly
    the comparison of online controllers and add it to the report (``adaptive``,
    ``ad_over_time.png``).
    """
    opts = opts or RunOptions()
    t0 = time.monotonic()
    flight = flight_or_constant(scenario, flight)
    sc = scenario
    # the battery (issue 16): sorties on the scenario's pack or the default one, said so;
    # --battery none: one mission, energy ignored. A node out of the pack's reach: exit 2 now
    bat, _, energy = prepare_battery(sc, flight, opts.battery, log)
    warns = tuple(w for w in [cap_warning(sc, bat.profile, flight.kinematics)] if w)
    train, route, label = _learn(sc, out, opts, flight, log, progress)
    both = _both_models(sc, flight, train, route)
    # 2. compile
    laps = opts.laps
    what = f"a {laps}-lap mission" if bat.source == "none" else f"sorties ({laps} laps)"
    log(f"[2/4] compiling {route} into {what}")
    bat_flight = flight.with_profile(bat.profile)
    cm = compile_mission(sc, route, laps=laps, end=opts.end, flight=bat_flight)
    job = _Job(sc, out, opts, bat_flight, log, on_visit, t0, energy, warns)
    if bat.source != "none":
        rep = _run_sorties(job, train, both, label, cm)
    else:
        rep = _run_one(dataclasses.replace(job, flight=flight), train, both, label, cm)
    return _with_adaptive(rep, opts.adaptive, log, flight)


def _learn(
    sc: Scenario,
    out: Path,
    opts: RunOptions,
    flight: FlightModel,
    log: Callable[[str], None],
    progress: bool,
) -> tuple[TrainReport, Route, str]:
    """Step 1: learn on the model's leg durations (multicopter: corner-aware steps), score
    every planner under it, save the outputs; the route to fly and its label (the
    fallback's when the learned route is refused and ``fallback`` asks for one)."""
    kinematics = flight.kinematics
    model_txt = "" if kinematics == "constant" else f", {kinematics} kinematics"
    log(f"[1/4] training {opts.algo} on {sc.name} (seed {opts.seed}{model_txt})")
    train = learn_and_score(sc, opts, flight, progress)
    route, rows = train.route, train.rows
    warning = train.warning()
    label = planner_label(rows[0])
    if "route_from" in rows[0]:  # the acceptance test kept the reference route (issue 12)
        log(f"note: route from {train.how()}")
    scenario_arg = opts.scenario_arg or sc.source
    if warning is not None:
        log(warning)
        if opts.fallback is None:
            save_outputs(out, train, scenario_arg=scenario_arg)
            raise RouteRefused(
                f"{warning}; not compiled or flown (training outputs in {out}/). Retrain "
                "(more --episodes, another --seed) or pass --fallback best-cycle to fly the "
                "search's route instead"
            )
        names = {r["name"] for r in rows}
        name = "best-cycle-mc" if "best-cycle-mc" in names else "best-cycle"
        route = Route(tuple(next(r for r in rows if r["name"] == name)["route"]))
        fell = f"{name} (fallback: {warning.removeprefix('warning: ')})"
        rows = [r | {"flown": r["name"] == name} for r in rows]
        train = dataclasses.replace(train, rows=rows, fallback=fell)
        log(f"        flying the {name} route {route} instead (--fallback best-cycle)")
        label = f"{name} (fallback)"
    save_outputs(out, train, scenario_arg=scenario_arg)  # with the fallback, if any
    return train, route, label


def learn_and_score(
    sc: Scenario, opts: RunOptions, flight: FlightModel, progress: bool
) -> TrainReport:
    """Learn on the model's leg durations (multicopter: corner-aware steps) and score the
    learned route and every planner under it (400 laps), as ``run`` and ``run --uavs``
    both do."""
    return train_and_compare(
        sc, opts.algo, episodes=opts.episodes, seed=opts.seed, laps=400, flight=flight,
        progress=progress, with_greedy=True,
    )  # fmt: skip


def _both_models(
    sc: Scenario, flight: FlightModel, train: TrainReport, learned: Route
) -> list[dict[str, Any]]:
    """Lap and AD of every planner's route under both timing models (the run's vehicle and
    wind: ``flight``'s)."""
    prof, wind = flight.profile, flight.wind
    constant, multicopter = ConstantFlight(prof, wind), MulticopterFlight(prof, wind)
    routes = [(r["name"], Route(tuple(r["route"]))) for r in train.rows]
    return [
        {
            "name": name,
            "route": list(r.nodes),
            "constant_lap_s": constant.lap_s(sc, r),
            "constant_ad_s": constant.ad(sc, r),
            "multicopter_lap_s": multicopter.lap_s(sc, r),
            "multicopter_ad_s": multicopter.ad(sc, r),
        }
        for name, r in routes
        if set(r.nodes) == set(sc.ids)  # a route that misses nodes has no lap to time
    ]


def _run_one(
    job: _Job, train: TrainReport, both: list[dict[str, Any]], label: str, cm: CompiledMission
) -> RunReport:
    """Steps 2–4 of :func:`run` without a pack: one mission, energy ignored."""
    out, o = job.out, job.opts
    files = [write_mission(cm, out / name, force=True).name for name in MISSION_FILES]
    _drop_other_naming(job, sorties=False)
    job.log(
        f"[3/4] flying it in {'sitl-stub' if o.connect is None else o.connect} and replaying "
        "the traffic"
    )
    val = validate_mission(
        job.sc,
        cm.mission,
        o.fly,
        where=str(out / "mission.waypoints"),
        on_visit=job.on_visit,
        flight=job.flight,
        check_pack=False,
    )
    title = f"{label} route {cm.route} (average delay {flown_ad(train):.1f} s)"
    return _finish(job, train, both, cm, files, val, None, title)


def _drop_other_naming(job: _Job, *, sorties: bool) -> None:
    """Remove an earlier run's missions of the other naming from the run folder, so that no
    stale mission lies beside this run's: a sortie run's ``mission.waypoints``/``.plan`` (run
    files, which the claim of the folder let this run replace), or a one-mission run's
    ``mission-sNN`` files (not run files: removed with ``--force`` only, else named in a note)."""
    from mavferry.pipeline.sorties import stale_sortie_files

    exts = (".waypoints", ".plan")
    if sorties:
        stale = [job.out / f"mission{e}" for e in exts if (job.out / f"mission{e}").is_file()]
    else:
        try:
            stale = stale_sortie_files(job.out / "mission.waypoints", exts, set())
        except MavferryError as exc:  # not a regular file: not this run's to remove
            job.log(f"note: {exc}")
            return
        if stale and not job.opts.force:
            job.log(
                f"note: {stale[0].name} in {job.out} is an earlier plan's sortie file, not "
                "this run's mission (--force removes it)"
            )
            return
    for path in stale:
        path.unlink()
    if stale:
        names = ", ".join(p.name for p in stale)
        job.log(f"note: removed {names} of an earlier run (this run's mission is in other files)")


def _finish(
    job: _Job,
    train: TrainReport,
    both: list[dict[str, Any]],
    cm: CompiledMission,
    files: list[str],
    val: ValidationResult,
    sorties: dict[str, Any] | None,
    map_title: str,
) -> RunReport:
    """Step 4 of :func:`run`: the pictures, ``report.md``/``report.json``, the report."""
    sc, out = job.sc, job.out
    job.log("[4/4] writing the report")
    plots.route_map(sc, cm.route, out / "route_map.png", title=f"{sc.name}: {map_title}")
    plots.ad_bars(train.rows, train.lower_bound_s, out / "ad_vs_baselines.png",
                  title=f"{sc.name}: average delay by planner")  # fmt: skip
    rep = RunReport(
        sc,
        train,
        cm,
        files,
        val,
        both,
        out,
        out / "report.md",
        time.monotonic() - job.t0,
        sorties,
        job.energy,
        warnings=job.warnings,
    )
    md, _ = write_report(out, rep.document())
    return dataclasses.replace(rep, report_md=md, wall_s=time.monotonic() - job.t0)


def _with_adaptive(
    rep: RunReport,
    req: adaptive_report.AdaptiveRequest | None,
    log: Callable[[str], None],
    flight: FlightModel,
) -> RunReport:
    """``rep`` with the comparison of online controllers added (its report rewritten), its
    legs timed by the run's ``flight`` model (:func:`adaptive_report.compare`)."""
    if req is None:
        return rep
    section = adaptive_report.compare(rep.scenario, req, out=rep.out_dir, log=log, flight=flight)
    rep = dataclasses.replace(rep, adaptive=section, wall_s=rep.wall_s + section["wall_s"])
    write_report(rep.out_dir, rep.to_json())
    return rep


def _run_sorties(
    job: _Job, train: TrainReport, both: list[dict[str, Any]], label: str, cm: CompiledMission
) -> RunReport:
    """Steps 2–4 of :func:`run` for a vehicle with a battery: sorties, swaps in the AD; one
    file per distinct sortie (``mission-s01.waypoints`` and ``.plan``), flown in order."""
    from mavferry.mission.sorties import plan_sorties
    from mavferry.pipeline.sorties import validate_sorties, write_sortie_files

    out, o, log, flight = job.out, job.opts, job.log, job.flight
    plan = plan_sorties(job.sc, cm.route, laps=o.laps, flight=flight)
    count = len(plan.sorties)
    sf = write_sortie_files(plan, out / "mission.waypoints", (".waypoints", ".plan"), force=o.force)
    maps = [
        write_mission(plan.sorties[0].compiled, out / n, force=True).name for n in MISSION_FILES[2:]
    ]
    files = [*(p.name for p in sf.written), *maps]
    _drop_other_naming(job, sorties=True)
    base = "" if plan.base is None else f", based at {plan.base}"
    log(
        f"        {count} sorties of {plan.cycle} ({plan.usable_wh:.1f} Wh usable each, "
        f"{plan.downtime_words}{base}): long-run AD {plan.ad_s:.2f} s with the time on the "
        f"ground, {plan.ad_without_swaps_s:.2f} s without"
    )
    log(
        f"[3/4] flying the sorties in {'sitl-stub' if o.connect is None else o.connect} and "
        "replaying the traffic across the time on the ground"
    )
    flown = validate_sorties(
        plan, files=[str(p) for p in sf.flown], fly=o.fly, flight=flight, on_visit=job.on_visit
    )
    val, flights = flown.validation, flown.flights
    profile = flight.profile
    assert job.energy is not None
    sorties = {
        "count": count,
        "capacity_wh": profile.capacity_wh,
        "usable_wh": plan.usable_wh,
        "reserve_pct": profile.reserve_pct,
        "swap_s": None if plan.charge_w is not None else plan.swap_s,
        "charge_w": plan.charge_w,
        "base": plan.base,
        "battery_source": job.energy["battery_source"],
        "energy_wh": plan.energy_wh,
        "ad_with_swaps_s": plan.ad_s,
        "ad_without_swaps_s": plan.ad_without_swaps_s,
        "split": [
            {"label": c.label, "pattern": plan.describe(c), "ad_s": c.ad_s} for c in plan.choices
        ],
        "flights": [f.to_json() for f in flights],
    }
    title = (
        f"{label} route {cm.route}, {count} sorties (average delay {plan.ad_s:.1f} s with "
        "the swaps)"
    )
    return _finish(job, train, both, cm, files, val, sorties, title)


__all__ = ["MISSION_FILES", "OUT_FILES", "RUN_FILES", "RunOptions", "RunReport", "run", "run_files"]
