"""``mavferry run --uavs K``: the whole pipeline for a fleet of K ferries (issue 17).

1. **train** the learner exactly as the single-ferry run does and score its route
   against the baselines (the same rows as ``run``); the learned route becomes one
   candidate, ``shared (learned <algo> route)``: K ferries on it at even offsets;
2. **plan** every fleet strategy of :data:`mavferry.planners.fleet.FLEET_STRATEGIES`
   for K (from the baselines' best cycle), score each with the fleet referee
   (:func:`mavferry.planners.fleet.fleet_row`: AD, simulated AD, the K-ferry lower
   bound) and choose the lowest AD (ties: the first listed, the learned route first);
   plan the same for K = 1, 2, 3 (no flights) for the table of AD against K;
3. **compile** the chosen plan into ``mission-1.waypoints`` … ``mission-K.waypoints`` and
   the manifest ``mission.fleet.json`` (:func:`mavferry.mission.fleet.compile_fleet`:
   altitudes 10 m apart, system ids, timed starts);
4. **fly** the mission set on one ``sitl-stub`` per vehicle, read back from the files
   (:func:`mavferry.pipeline.fleet.load_fleet`, :func:`~mavferry.pipeline.fleet.validate_fleet`),
   replaying the same messages with hand-overs on the planned and the flown timelines;
5. **report**: ``fleet_map.png`` (every vehicle's route in its colour), ``report.md`` and
   ``report.json`` (key ``fleet``).

K = 1 is not run here: ``run`` without ``--uavs`` (or with ``--uavs 1``) is the
single-ferry pipeline, unchanged.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from mavferry.core.errors import MavferryError
from mavferry.core.io import check_new_file, dumps_json, path_inside, safe_folder_name
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.dtn.fleet import FleetPlan, fleet_ad, fleet_lower_bound_s
from mavferry.mission.fleet import DEFAULT_SEPARATION_M, FleetVehicle, compile_fleet
from mavferry.mission.formats import write_mission
from mavferry.pipeline import plots
from mavferry.pipeline.fleet import FleetValidation, load_fleet, manifest_path, validate_fleet
from mavferry.pipeline.report import write_report
from mavferry.pipeline.train import (
    TrainReport,
    compare,
    output_files,
    peak_rss_mb,
    run_training,
    save_outputs,
)
from mavferry.planners.fleet import (
    FLEET_STRATEGIES,
    check_fleet_size,
    even_offsets,
    fleet_count,
    fleet_row,
)
from mavferry.timing.flight import FlightModel, flight_or_constant

#: The fleet sizes of the report's AD-against-K table (those ≤ N).
PER_K = (1, 2, 3)
#: The manifest of the mission set (``compile --uavs`` names it after ``-o``).
MANIFEST = "mission.fleet.json"
#: The map of every vehicle's route.
FLEET_MAP = "fleet_map.png"
#: Laps of the event simulation in each strategy's row.
SIM_LAPS = 200


def mission_names(k: int) -> list[str]:
    """``mission-1.waypoints`` … ``mission-K.waypoints``."""
    return [f"mission-{f + 1}.waypoints" for f in range(k)]


def fleet_run_files(algo: str, k: int) -> tuple[str, ...]:
    """Every file ``run --uavs K`` writes into its folder (``--force`` guards them)."""
    return (
        *output_files(algo),
        *mission_names(k),
        MANIFEST,
        FLEET_MAP,
        "ad_vs_baselines.png",
        "report.md",
        "report.json",
    )


def fleet_out_dir(scenario: Scenario, algo: str, seed: int, k: int) -> Path:
    """``runs/<scenario>-<algo>-<seed>-uavs<K>/`` (a safe single folder name)."""
    name = f"{safe_folder_name(scenario.name)}-{safe_folder_name(algo)}-{seed}-uavs{k}"
    return path_inside(Path("runs"), name)


def fleet_run_size(scenario: Scenario, uavs: int | None) -> int | None:
    """K of ``run``: ``--uavs``, else the scenario's ``[fleet] uavs``; None for one ferry
    (the single-ferry run, unchanged). FleetError (exit 2) unless 1 ≤ K ≤ N."""
    k = fleet_count(scenario, uavs)
    return None if k == 1 else k


def fleet_profile(profile: VehicleProfile, battery: str) -> VehicleProfile:
    """The profile a fleet flies: ``battery="none"`` drops a declared pack (energy ignored,
    as the single-ferry ``run --battery none``); ``"auto"`` keeps it, and
    :func:`check_fleet_run` refuses a pack (fleet sorties are not supported yet)."""
    return dataclasses.replace(profile, battery_mah=None) if battery == "none" else profile


def check_fleet_run(
    scenario: Scenario,
    k: int,
    *,
    kinematics: str,
    connect: str | None,
    profile: VehicleProfile,
    fallback: str | None,
) -> None:
    """One line (exit 2) for what ``run --uavs K`` does not support, before any training."""
    check_fleet_size(scenario, k)
    if kinematics != "constant":
        raise MavferryError(
            f"--uavs {k} --kinematics {kinematics}: fleets are planned and flown under the "
            "constant-velocity model only (compile/validate --uavs K --kinematics multicopter "
            "plan and fly multicopter fleets)"
        )
    if connect is not None:
        raise MavferryError(
            f"--uavs {k}: run --connect takes one autopilot; run flies a fleet on stubs started "
            "here (validate --uavs K --connect 'URL1;URL2' flies K autopilots)"
        )
    if profile.usable_wh is not None:
        raise MavferryError(
            f"{scenario.source}: [vehicle] declares a battery: sorties for a fleet (--uavs {k}) "
            "are not supported yet (pass --battery none to fly the fleet with energy ignored)"
        )
    if fallback is not None:
        raise MavferryError(
            f"--uavs {k} --fallback: a fleet flies the strategy with the lowest AD; the learned "
            "route is one candidate among them (left out, and said so, when it is not a cycle)"
        )


#: Said on every fleet run: ``run`` plans sorties for one ferry only (issue 16 x 17).
FLEET_ENERGY_NOTE = (
    "energy ignored: a fleet is planned and flown without a battery (sorties for a fleet "
    "are not supported yet), as --battery none"
)


def learned_label(algo: str) -> str:
    """The strategy name of K ferries on the learned route."""
    return f"shared (learned {algo} route)"


def _candidates(
    scenario: Scenario, k: int, best: Route, learned: Route | None, algo: str, seed: int
) -> list[tuple[FleetPlan, float]]:
    """(plan, planning s) of the learned shared route (when given) and every fleet strategy."""
    out: list[tuple[FleetPlan, float]] = []
    if learned is not None:
        out.append(
            (FleetPlan((learned,) * k, even_offsets(learned, scenario, k), learned_label(algo)),
             0.0)
        )  # fmt: skip
    for name in FLEET_STRATEGIES:
        t0 = time.perf_counter()
        plan = FLEET_STRATEGIES[name](scenario, k, seed=seed, best=best)
        out.append((plan, time.perf_counter() - t0))
    return out


def choose(rows: list[dict[str, Any]]) -> tuple[int, str]:
    """Index of the row with the lowest fleet AD (the first of equals) and why, in words."""
    best = min(range(len(rows)), key=lambda p: (rows[p]["ad_s"], p))
    ad = rows[best]["ad_s"]
    ties = [
        r["strategy"]
        for p, r in enumerate(rows)
        if p != best and math.isclose(r["ad_s"], ad, rel_tol=1e-9, abs_tol=1e-9)
    ]
    nxt = sorted(
        (r["ad_s"], r["strategy"])
        for r in rows
        if not math.isclose(r["ad_s"], ad, rel_tol=1e-9, abs_tol=1e-9)
    )
    why = f"lowest fleet-referee AD, {ad:.2f} s"
    if ties:
        why += f" (equal to {', '.join(ties)}: the first listed is kept)"
    if nxt:
        why += f"; next {nxt[0][1]} at {nxt[0][0]:.2f} s ({100 * (nxt[0][0] / ad - 1):+.1f} %)"
    return best, why


def exchange_nodes(plan: FleetPlan) -> list[str]:
    """Nodes that vehicles with different routes both visit (none on one shared route)."""
    if len({r.canonical() for r in plan.routes}) == 1:
        return []
    seen: dict[str, int] = {}
    for r in {r.canonical() for r in plan.routes}:
        for node in set(r.nodes):
            seen[node] = seen.get(node, 0) + 1
    return sorted(node for node, count in seen.items() if count > 1)


def per_k_rows(
    scenario: Scenario,
    best: Route,
    learned: Route | None,
    *,
    algo: str,
    seed: int,
    single_best_s: float,
    flown: tuple[int, dict[str, Any], float],
) -> list[dict[str, Any]]:
    """The best strategy's AD for each K of :data:`PER_K` (≤ N): planning and the referee only.
    ``flown`` = (K, the chosen row, the s it took to plan every strategy) of the run itself,
    reused for its K. ``plan_s``: planning every candidate (the best-cycle search they start
    from is the baselines', not counted; nor is the scoring)."""
    rows = []
    for k in PER_K:
        if k > scenario.n:
            continue
        if k == flown[0]:
            row = flown[1]
            plan_doc = {key: row[key] for key in ("strategy", "routes", "offsets_s")}
            ad, plan_s = row["ad_s"], flown[2]
        else:
            cands = _candidates(scenario, k, best, learned, algo, seed)
            plan_s = sum(t for _, t in cands)
            scored = [(fleet_ad(scenario, p).ad_s, q, p) for q, (p, _) in enumerate(cands)]
            ad, _, plan = min(scored, key=lambda x: (x[0], x[1]))
            plan_doc = plan.to_json()
        lb = fleet_lower_bound_s(scenario, k)
        rows.append(
            {
                "uavs": k,
                **plan_doc,
                "ad_s": ad,
                "lower_bound_s": lb,
                "vs_lower_bound": ad / lb,
                "vs_single_best": ad / single_best_s,
                "flown": k == flown[0],
                "plan_s": plan_s,
            }
        )
    return rows


@dataclass(frozen=True)
class FleetRunReport:
    """Everything ``mavferry run --uavs K`` found; :meth:`to_json` is ``report.json``."""

    scenario: Scenario
    train: TrainReport
    uavs: int
    plan: FleetPlan
    """The chosen plan (compiled and flown)."""
    doc: dict[str, Any]
    """The run document (``report.json``)."""
    vehicles: tuple[FleetVehicle, ...]
    validation: FleetValidation
    out_dir: Path
    report_md: Path
    wall_s: float

    @property
    def fleet(self) -> dict[str, Any]:
        """The document's ``fleet`` section."""
        result: dict[str, Any] = self.doc["fleet"]
        return result

    @property
    def passed(self) -> bool:
        """Every vehicle flew and the fleet's flown AD is within tolerance of the plan."""
        return self.validation.passed

    @property
    def verdict(self) -> str:
        """PASS, FAIL, or FAIL naming the vehicles that failed."""
        return self.validation.verdict

    def to_json(self) -> dict[str, Any]:
        """The run document."""
        return self.doc


def _mission_laps(
    scenario: Scenario, plan: FleetPlan, laps: int, end: Literal["rtl", "land"]
) -> tuple[tuple[FleetVehicle, ...], dict[str, Any]]:
    """The plan compiled with ``laps`` laps per vehicle; when the vehicles' laps differ,
    recompiled for the longest vehicle's mission time so that every vehicle flies as long
    (the hand-over comparison needs them in the air together)."""
    vehicles = compile_fleet(scenario, plan, laps=laps, end=end, separation_m=DEFAULT_SEPARATION_M)
    laps_s = {round(v.compiled.lap_time_s, 6) for v in vehicles}
    if len(laps_s) == 1:
        return vehicles, {"laps": laps, "duration_s": None}
    duration = max(v.compiled.total_time_s for v in vehicles)
    vehicles = compile_fleet(
        scenario, plan, duration_s=duration, end=end, separation_m=DEFAULT_SEPARATION_M
    )
    return vehicles, {"laps": None, "duration_s": duration}


def run_fleet(
    scenario: Scenario,
    out: Path,
    k: int,
    *,
    algo: str = "td0",
    seed: int = 0,
    episodes: int | None = None,
    laps: int = 20,
    end: Literal["rtl", "land"] = "rtl",
    speedup: float = 0.0,
    tolerance: float = 0.02,
    flight: FlightModel | None = None,
    scenario_arg: str = "",
    log: Callable[[str], None] = lambda msg: None,
    progress: bool = False,
    force: bool = False,
) -> FleetRunReport:
    """Train, plan every fleet strategy, compile K missions, fly them, report (module
    docstring). The caller has checked the input (:func:`check_fleet_run`)."""
    t0 = time.monotonic()
    sc = scenario
    model = flight_or_constant(sc, flight)
    prof = model.profile
    check_fleet_run(sc, k, kinematics=model.kinematics, connect=None, profile=prof, fallback=None)
    for name in fleet_run_files(algo, k):
        check_new_file(out / name, force)

    # 1. learn and score exactly as the single-ferry run does (constant model)
    log(f"[1/5] training {algo} on {sc.name} (seed {seed})")
    res = run_training(sc, algo, episodes=episodes, seed=seed, progress=progress, flight=model)
    rss = peak_rss_mb()
    rows, _ = compare(sc, algo, res.extraction, seed=seed, laps=400, flight=model, with_greedy=True)
    lb1 = model.lower_bound_s(sc)
    train = TrainReport(
        sc, algo, seed, "constant", res.extraction, rows, lb1, res.train_s, rss, res
    )
    save_outputs(out, train, scenario_arg=scenario_arg or sc.source)
    single = min((r for r in rows if math.isfinite(r["ad_s"])), key=lambda r: r["ad_s"])
    best = Route(tuple(next(r for r in rows if r["name"] == "best-cycle")["route"]))
    notes: list[str] = [FLEET_ENERGY_NOTE]
    log(f"note: {FLEET_ENERGY_NOTE}")
    warning = train.warning()
    learned: Route | None = train.route
    if warning is not None:
        log(warning)
        notes.append(
            f"{learned_label(algo)} is not a candidate: {warning.removeprefix('warning: ')}"
        )
        learned = None

    # 2. plan every strategy for K, choose by the fleet referee
    log(f"[2/5] planning {k} ferries: every fleet strategy, scored by the fleet referee")
    cands = _candidates(sc, k, best, learned, algo, seed)
    strategy_rows = []
    for plan, plan_s in cands:
        row = fleet_row(sc, plan, single_best_s=single["ad_s"], seed=seed, laps=SIM_LAPS,
                        plan_s=plan_s)  # fmt: skip
        strategy_rows.append(row | {"learned": plan.strategy == learned_label(algo)})
    pick, why = choose(strategy_rows)
    strategy_rows = [r | {"chosen": p == pick} for p, r in enumerate(strategy_rows)]
    plan = cands[pick][0]
    chosen = strategy_rows[pick]
    log(f"        chosen: {plan.strategy}, {why}")
    per_k = per_k_rows(
        sc, best, learned, algo=algo, seed=seed, single_best_s=single["ad_s"],
        flown=(k, chosen, sum(t for _, t in cands)),
    )  # fmt: skip

    # 3. compile K missions and the manifest
    log(f"[3/5] compiling {k} missions ({plan.strategy})")
    vehicles, span = _mission_laps(sc, plan, laps, end)
    names = mission_names(k)
    for v, name in zip(vehicles, names, strict=True):
        write_mission(v.compiled, out / name, force=True)
    manifest = {
        "scenario": sc.name,
        **plan.to_json(),
        "ad_s": chosen["ad_s"],
        "separation_m": DEFAULT_SEPARATION_M,
        "vehicles": [
            {
                "vehicle": v.vehicle, "sysid": v.sysid, "mission": name, "altitude_m": v.altitude_m,
                "start_s": v.start_s, "route": list(v.compiled.route.nodes),
                "laps": v.compiled.laps, "lap_time_s": v.compiled.lap_time_s,
                "total_time_s": v.compiled.total_time_s,
            }
            for v, name in zip(vehicles, names, strict=True)
        ],
    }  # fmt: skip
    man_file = manifest_path(out / "mission.waypoints")
    assert man_file.name == MANIFEST
    man_file.write_text(dumps_json(manifest, indent=2) + "\n")

    # 4. fly the files as written, one stub per vehicle
    log(f"[4/5] flying the {k} missions on sitl-stub (one per vehicle) and replaying the traffic")
    specs = load_fleet(man_file, sc, k)
    val = validate_fleet(sc, specs, speedup=speedup, seed=seed, tolerance=tolerance)
    log(f"        {val.verdict}: flown {val.flown.ad_s:.2f} s vs planned {val.planned.ad_s:.2f} s")

    # 5. report
    log("[5/5] writing the report")
    exch = exchange_nodes(plan)
    plots.fleet_map(
        sc, plan.routes, plan.offsets_s, plan.strategy, out / FLEET_MAP, exchange=exch,
        title=f"{sc.name}: {k} ferries, {plan.strategy} (fleet AD {chosen['ad_s']:.1f} s)",
    )  # fmt: skip
    plots.ad_bars(rows, lb1, out / "ad_vs_baselines.png",
                  title=f"{sc.name}: average delay by planner (one ferry)")  # fmt: skip
    fleet_doc = {
        "uavs": k,
        **plan.to_json(),
        "ad_s": chosen["ad_s"],
        "lower_bound_s": fleet_lower_bound_s(sc, k),
        "chosen_because": why,
        "single_best": {
            "planner": single["name"],
            "ad_s": single["ad_s"],
            "route": single["route"],
        },
        "exchange_nodes": exch,
        "strategies": strategy_rows,
        "per_k": per_k,
        "missions": {
            "manifest": MANIFEST,
            "files": names,
            "separation_m": DEFAULT_SEPARATION_M,
            **span,
            "vehicles": manifest["vehicles"],
        },
        "flights": val.to_json(),
        "map": FLEET_MAP,
        "notes": notes,
    }
    doc = {
        "scenario": {
            "name": sc.name, "file": sc.source, "nodes": sc.n, "speed_m_s": sc.uav.speed_m_s,
            "altitude_m": sc.uav.altitude_m, "hover_s": sc.uav.hover_s, "total_rate": sc.total_rate,
        },
        "train": train.to_json(),
        "kinematics": "constant",
        "battery_source": "none",
        "energy": {"energy": "ignored", "why": FLEET_ENERGY_NOTE},
        "routes": rows,
        "lower_bound_s": lb1,
        "fleet": fleet_doc,
        "verdict": val.verdict,
        "out_dir": str(out),
        "wall_s": time.monotonic() - t0,
    }  # fmt: skip
    md, _ = write_report(out, doc)
    return FleetRunReport(sc, train, k, plan, doc, vehicles, val, out, md, time.monotonic() - t0)


__all__ = [
    "FleetRunReport",
    "check_fleet_run",
    "choose",
    "exchange_nodes",
    "fleet_out_dir",
    "fleet_run_files",
    "fleet_run_size",
    "mission_names",
    "per_k_rows",
    "run_fleet",
]
