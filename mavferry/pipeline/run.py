"""The ``run`` job: learn a route, compile it, fly it in SITL, replay the traffic, report.

:func:`run` returns a :class:`RunReport`; :mod:`mavferry.pipeline.report` renders it
(``report.md``, ``report.json``) and the CLI prints it. Progress goes to the
``log`` and ``on_visit`` callbacks the caller gives.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from mavferry.core.io import path_inside, safe_folder_name
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics, VehicleProfile
from mavferry.mission.compiler import CompiledMission, compile_mission
from mavferry.mission.formats import write_mission
from mavferry.pipeline import plots
from mavferry.pipeline.report import write_report
from mavferry.pipeline.train import (
    OUT_FILES,
    TrainReport,
    baseline_plans,
    peak_rss_mb,
    run_training,
    save_outputs,
)
from mavferry.pipeline.validate import ValidationResult, validate_mission
from mavferry.planners.compare import route_row
from mavferry.timing.legs import analytic_ad_under, lap_time_under, lower_bound_under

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
)
MISSION_FILES = RUN_FILES[:4]


def run_files(algo: str) -> tuple[str, ...]:
    """Every file ``run`` writes into its folder for ``algo`` (``--force`` guards them)."""
    from mavferry.pipeline.train import output_files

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
        return run_document(
            self.scenario, self.train, self.compiled, self.files, self.validation,
            self.both_models, self.out_dir, self.wall_s,
        )  # fmt: skip


def run_document(
    sc: Scenario,
    train: TrainReport,
    cm: CompiledMission,
    files: list[str],
    val: ValidationResult,
    both: list[dict[str, Any]],
    out: Path,
    wall_s: float,
) -> dict[str, Any]:
    """The JSON document of a run."""
    return {
        "scenario": {
            "name": sc.name, "file": sc.source, "nodes": sc.n, "speed_m_s": sc.uav.speed_m_s,
            "altitude_m": sc.uav.altitude_m, "hover_s": sc.uav.hover_s, "total_rate": sc.total_rate,
        },
        "train": train.to_json(),
        "kinematics": train.kinematics,
        "routes": train.rows,
        "lower_bound_s": train.lower_bound_s,
        "both_models": both,
        "mission": {
            "route_flown": list(cm.route.nodes), "laps": cm.laps, "items": len(cm.mission),
            "lap_length_m": cm.lap_length_m, "lap_time_s": cm.lap_time_s,
            "total_time_s": cm.total_time_s, "files": files, "summary": cm.summary(),
        },
        "validation": val.to_json(),
        "verdict": val.verdict,
        "out_dir": str(out),
        "wall_s": wall_s,
    }  # fmt: skip


def run(
    scenario: Scenario,
    out: Path,
    *,
    algo: str = "td0",
    seed: int = 0,
    episodes: int | None = None,
    laps: int = 20,
    end: Literal["rtl", "land"] = "rtl",
    connect: str | None = None,
    speedup: float = 0.0,
    tolerance: float = 0.02,
    kinematics: Kinematics = "constant",
    profile: VehicleProfile | None = None,
    scenario_arg: str = "",
    log: Callable[[str], None] = lambda msg: None,
    on_visit: Callable[[str, int, float], None] | None = None,
    progress: bool = False,
) -> RunReport:
    """Learn, compile, fly, replay, report: the whole pipeline into ``out``.

    The caller has checked that ``out``'s files may be written (:func:`run_files`).
    ``profile`` is the multicopter's (default the scenario's ``[vehicle]``); training
    and every score use ``kinematics``.
    """
    t0 = time.monotonic()
    prof = profile if profile is not None else scenario.vehicle
    sc = scenario

    # 1. learn on the chosen model's leg durations (multicopter: corner-aware steps), score under it
    model_txt = "" if kinematics == "constant" else f", {kinematics} kinematics"
    log(f"[1/4] training {algo} on {sc.name} (seed {seed}{model_txt})")
    res = run_training(
        sc, algo, episodes=episodes, seed=seed, progress=progress, kinematics=kinematics,
        profile=None if kinematics == "constant" else prof,
    )  # fmt: skip
    rss = peak_rss_mb()
    route = res.route
    plans = baseline_plans(sc, kinematics, prof, learned=route, with_greedy=True)
    row_kw: dict[str, Any] = {"seed": seed, "laps": 400, "kinematics": kinematics, "profile": prof}
    rows = [route_row(sc, algo, route, **row_kw) | {"learned": True}]
    rows += [route_row(sc, k, r, **row_kw) for k, r in plans.items()]
    lb = lower_bound_under(sc, kinematics, prof)
    train = TrainReport(sc, algo, seed, kinematics, res.extraction, rows, lb, res.train_s, rss, res)
    both = [
        {
            "name": name,
            "route": list(r.nodes),
            "constant_lap_s": lap_time_under(sc, r, "constant"),
            "constant_ad_s": analytic_ad_under(sc, r, "constant"),
            "multicopter_lap_s": lap_time_under(sc, r, "multicopter", prof),
            "multicopter_ad_s": analytic_ad_under(sc, r, "multicopter", prof),
        }
        for name, r in [(algo, route), *plans.items()]
    ]
    save_outputs(out, train, scenario_arg=scenario_arg or sc.source)

    # 2. compile
    log(f"[2/4] compiling {route} into a {laps}-lap mission")
    cm = compile_mission(sc, route, laps=laps, end=end, kinematics=kinematics, profile=prof)
    files = [write_mission(cm, out / name, force=True).name for name in MISSION_FILES]

    # 3. fly and validate
    log(
        f"[3/4] flying it in {'sitl-stub' if connect is None else connect} and replaying the traffic"
    )
    val = validate_mission(
        sc, cm.mission, where=str(out / "mission.waypoints"), connect=connect, speedup=speedup,
        seed=seed, tolerance=tolerance, on_visit=on_visit, kinematics=kinematics, profile=prof,
    )  # fmt: skip

    # 4. report
    log("[4/4] writing the report")
    plots.route_map(sc, cm.route, out / "route_map.png",
                    title=f"{sc.name}: {algo} route {cm.route} (AD {rows[0]['ad_s']:.1f} s)")  # fmt: skip
    plots.ad_bars(rows, lb, out / "ad_vs_baselines.png",
                  title=f"{sc.name}: average delay by planner")  # fmt: skip
    doc = run_document(sc, train, cm, files, val, both, out, time.monotonic() - t0)
    md, _ = write_report(out, doc)
    wall = time.monotonic() - t0
    return RunReport(sc, train, cm, files, val, both, out, md, wall)


__all__ = ["MISSION_FILES", "OUT_FILES", "RUN_FILES", "RunReport", "run", "run_files"]
