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
   the manifest ``plan.json`` (:func:`mavferry.mission.fleet.compile_fleet`:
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
from mavferry.core.io import check_new_file, path_inside, safe_folder_name
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.fleet import FleetPlan, fleet_ad, fleet_lower_bound_s, plan_legs_s
from mavferry.dtn.plan import Plan, plan_of_fleet, simulate_plan
from mavferry.mission.fleet import DEFAULT_SEPARATION_M, FleetVehicle, compile_fleet
from mavferry.mission.formats import write_mission
from mavferry.mission.plan import BatteryFleet, battery_fleet
from mavferry.pipeline import plots
from mavferry.pipeline.compile import FleetCompileResult
from mavferry.pipeline.fleet import MANIFEST as FLEET_MANIFEST
from mavferry.pipeline.fleet import (
    FleetValidation,
    load_fleet,
    manifest_path,
    split_connect,
    validate_fleet,
)
from mavferry.pipeline.plan import (
    PLAN_MANIFEST,
    PlanFlight,
    fly_plan,
    periods_for,
    plan_files,
    write_plan,
)
from mavferry.pipeline.report import write_report
from mavferry.pipeline.run import RunOptions, learn_and_score, scenario_json
from mavferry.pipeline.sorties import prepare_battery
from mavferry.pipeline.train import (
    TrainReport,
    output_files,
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
#: The manifest of the mission set, as ``compile --uavs`` writes it (``plan.json``).
MANIFEST = FLEET_MANIFEST
#: The map of every vehicle's route.
FLEET_MAP = "fleet_map.png"
#: Laps of the event simulation in each strategy's row.
SIM_LAPS = 200
#: Periods of the event simulation in each row of a plan with sorties.
SIM_PERIODS = 100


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


def check_fleet_run(scenario: Scenario, k: int, *, fallback: str | None) -> None:
    """One line (exit 2) for what ``run --uavs K`` does not support, before any training."""
    check_fleet_size(scenario, k)
    if fallback is not None:
        raise MavferryError(
            f"--uavs {k} --fallback: a fleet flies the strategy with the lowest AD; the learned "
            "route is one candidate among them (left out, and said so, when it is not a cycle)"
        )


def learned_label(algo: str) -> str:
    """The strategy name of K ferries on the learned route."""
    return f"shared (learned {algo} route)"


def _candidates(
    scenario: Scenario,
    k: int,
    best: Route,
    learned: Route | None,
    algo: str,
    seed: int,
    flight: FlightModel,
) -> list[tuple[FleetPlan, float]]:
    """(plan, planning s) of the learned shared route (when given) and every fleet strategy,
    under ``flight``."""
    out: list[tuple[FleetPlan, float]] = []
    if learned is not None:
        offsets = even_offsets(learned, scenario, k, flight)
        out.append((FleetPlan((learned,) * k, offsets, learned_label(algo)), 0.0))
    for name in FLEET_STRATEGIES:
        t0 = time.perf_counter()
        plan = FLEET_STRATEGIES[name](scenario, k, seed=seed, best=best, flight=flight)
        out.append((plan, time.perf_counter() - t0))
    return out


def _battery_rows(
    scenario: Scenario,
    k: int,
    cands: list[tuple[FleetPlan, float]],
    flight: FlightModel,
    *,
    single_best_s: float,
    seed: int,
) -> tuple[list[dict[str, Any]], list[BatteryFleet], list[str]]:
    """Each candidate on one shared route as K vehicles with sorties, staggered
    (:func:`mavferry.mission.plan.battery_fleet`), scored by the referee on the plan's
    timelines with the time on the ground; candidates of several routes are no candidates
    with a pack (said so)."""
    rows, fleets, notes = [], [], []
    seen: dict[Route, BatteryFleet] = {}
    for plan, plan_s in cands:
        if len({r.canonical() for r in plan.routes}) > 1:
            notes.append(
                f"{plan.strategy} is not a candidate with a pack: sorties are planned for K "
                "vehicles on one shared route (docs/fleet.md)"
            )
            continue
        t0 = time.perf_counter()
        key = plan.routes[0].canonical()
        bf = seen.get(key) or battery_fleet(scenario, plan.routes[0], k, flight,
                                            strategy=plan.strategy)  # fmt: skip
        seen[key] = bf
        bf = dataclasses.replace(bf, plan=dataclasses.replace(bf.plan, strategy=plan.strategy))
        sim = simulate_plan(scenario, bf.plan, periods=SIM_PERIODS, seed=seed)
        lb = fleet_lower_bound_s(scenario, k)
        rows.append(
            {
                "strategy": plan.strategy,
                "routes": [list(v.route.nodes) for v in bf.plan.vehicles],
                "offsets_s": [v.offset_s for v in bf.plan.vehicles],
                "kinematics": flight.kinematics, "uavs": k, "ad_s": bf.ad.ad_s,
                "periodic": bf.ad.periodic, "spread_s": bf.ad.spread_s, "sim_ad_s": sim.ad_s,
                "sim_ci95_s": sim.ci95_s, "lower_bound_s": lb, "vs_lower_bound": bf.ad.ad_s / lb,
                "vs_single_best": bf.ad.ad_s / single_best_s,
                "plan_s": plan_s + time.perf_counter() - t0, "sim_laps": SIM_PERIODS,
                "period_s": bf.plan.period_s, "sorties_per_period": bf.plan.sorties,
                "airborne_always": bf.plan.airborne_always(),
            }
        )  # fmt: skip
        fleets.append(bf)
    return rows, fleets, notes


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


def _per_k_rows(
    scenario: Scenario,
    best: Route,
    lrn: _Learned,
    o: RunOptions,
    *,
    flown: tuple[int, dict[str, Any], float],
    flight: FlightModel,
    battery_route: Route | None = None,
) -> list[dict[str, Any]]:
    """The best strategy's AD for each K of :data:`PER_K` (≤ N): planning and the referee only.
    ``flown`` = (K, the chosen row, the s it took to plan every strategy) of the run itself,
    reused for its K. ``plan_s``: planning every candidate (the best-cycle search they start
    from is the baselines', not counted; nor is the scoring). With a pack
    (``battery_route``: the flown plan's route), K vehicles with sorties on that route."""
    learned, single_best_s = lrn.learned, lrn.single["ad_s"]
    rows = []
    for k in PER_K:
        if k > scenario.n:
            continue
        if k == flown[0]:
            row = flown[1]
            plan_doc = {key: row[key] for key in ("strategy", "routes", "offsets_s")}
            ad, plan_s = row["ad_s"], flown[2]
        elif battery_route is not None:
            t0 = time.perf_counter()
            bf = battery_fleet(scenario, battery_route, k, flight, strategy="shared")
            plan_s, ad = time.perf_counter() - t0, bf.ad.ad_s
            plan_doc = {
                "strategy": "shared", "routes": [list(battery_route.nodes)] * k,
                "offsets_s": [v.offset_s for v in bf.plan.vehicles],
            }  # fmt: skip
        else:
            cands = _candidates(scenario, k, best, learned, o.algo, o.seed, flight)
            plan_s = sum(t for _, t in cands)
            scored = [
                (fleet_ad(scenario, p, flight=flight).ad_s, q, p) for q, (p, _) in enumerate(cands)
            ]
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
    """The chosen strategy's routes and offsets."""
    doc: dict[str, Any]
    """The run document (``report.json``)."""
    vehicles: tuple[FleetVehicle, ...]
    """The missions of a fleet without a pack (none with sorties: ``flown_plan`` has them)."""
    validation: FleetValidation | PlanFlight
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
    scenario: Scenario,
    plan: FleetPlan,
    laps: int,
    end: Literal["rtl", "land"],
    flight: FlightModel,
) -> tuple[tuple[FleetVehicle, ...], dict[str, Any]]:
    """The plan compiled with ``laps`` laps per vehicle; when the vehicles' laps differ,
    recompiled for the longest vehicle's mission time so that every vehicle flies as long
    (the hand-over comparison needs them in the air together)."""
    vehicles = compile_fleet(
        scenario, plan, laps=laps, end=end, separation_m=DEFAULT_SEPARATION_M, flight=flight
    )
    laps_s = {round(v.compiled.lap_time_s, 6) for v in vehicles}
    if len(laps_s) == 1:
        return vehicles, {"laps": laps, "duration_s": None}
    duration = max(v.compiled.total_time_s for v in vehicles)
    vehicles = compile_fleet(
        scenario,
        plan,
        duration_s=duration,
        end=end,
        separation_m=DEFAULT_SEPARATION_M,
        flight=flight,
    )
    return vehicles, {"laps": None, "duration_s": duration}


def run_fleet(
    scenario: Scenario,
    out: Path,
    k: int,
    opts: RunOptions | None = None,
    *,
    flight: FlightModel | None = None,
    log: Callable[[str], None] = lambda msg: None,
    progress: bool = False,
) -> FleetRunReport:
    """Train, plan every fleet strategy, compile, fly, report (module docstring), under
    ``flight`` (default: constant, the scenario's ``[vehicle]``), on stubs or on the K
    autopilots of ``opts.connect`` (``URL1;URL2;…``). With a pack
    (:func:`mavferry.pipeline.sorties.run_battery`) every vehicle flies its sorties and
    swaps (:mod:`mavferry.pipeline.plan`). ``opts.adaptive`` is not for a fleet."""
    o = opts or RunOptions()
    algo = o.algo
    t0 = time.monotonic()
    sc = scenario
    check_fleet_run(sc, k, fallback=o.fallback)
    if o.connect is not None:  # a wrong count of autopilots: refused before training
        split_connect(o.connect, k)
    bat, _, energy = prepare_battery(sc, flight_or_constant(sc, flight), o.battery, log)
    model = flight_or_constant(sc, flight).with_profile(bat.profile)
    sorties = bat.source != "none"
    for name in output_files(algo) if sorties else fleet_run_files(algo, k):
        check_new_file(out / name, o.force)

    lrn = _learn(sc, out, o, model, sorties, log, progress)
    train, single = lrn.train, lrn.single
    c = _choose(sc, k, o, model, lrn, sorties, log)
    notes = lrn.notes + c.notes
    plan, chosen = c.plan, c.chosen
    val: FleetValidation | PlanFlight
    if c.fleet is not None:
        flown_doc, the_plan, val, vehicles = _fly_battery(sc, out, c.fleet, model, o, log)
    else:
        flown_doc, the_plan, val, vehicles = _fly_missions(sc, out, (plan, chosen), model, o, log)

    # 5. report
    log("[5/5] writing the report")
    exch = exchange_nodes(plan)
    plots.fleet_map(
        sc, plan.routes, plan.offsets_s, plan.strategy, out / FLEET_MAP, exchange=exch,
        title=f"{sc.name}: {k} ferries, {plan.strategy} (fleet AD {chosen['ad_s']:.1f} s)",
        starts_s=[v.start_s for v in vehicles] or None,  # a battery plan: phases (plan.json)
    )  # fmt: skip
    plots.ad_bars(train.rows, train.lower_bound_s, out / "ad_vs_baselines.png",
                  title=f"{sc.name}: average delay by planner (one ferry)")  # fmt: skip
    fleet_doc = {
        "uavs": k, **plan.to_json(), "offsets_s": chosen["offsets_s"], "ad_s": chosen["ad_s"],
        "lower_bound_s": fleet_lower_bound_s(sc, k), "chosen_because": c.why,
        "single_best": {"planner": single["name"], "ad_s": single["ad_s"],
                        "route": single["route"], "with_swaps": sorties},
        "exchange_nodes": exch, "strategies": c.rows, "per_k": c.per_k,
        **flown_doc, "map": FLEET_MAP, "notes": notes + list(the_plan.notes),
    }  # fmt: skip
    doc = {
        "scenario": scenario_json(sc),
        "train": train.to_json(),
        "kinematics": model.kinematics,
        "battery_source": bat.source,
        "energy": energy,
        "routes": train.rows,
        "lower_bound_s": train.lower_bound_s,
        "plan": the_plan.to_json(),
        "fleet": fleet_doc,
        "verdict": val.verdict,
        "out_dir": str(out),
        "wall_s": time.monotonic() - t0,
    }  # fmt: skip
    md, _ = write_report(out, doc)
    return FleetRunReport(sc, train, k, plan, doc, vehicles, val, out, md, time.monotonic() - t0)


def _learn(
    sc: Scenario,
    out: Path,
    o: RunOptions,
    model: FlightModel,
    sorties: bool,
    log: Callable[[str], None],
    progress: bool,
) -> _Learned:
    """Step 1: learn and score exactly as the single-ferry run does."""
    algo, seed = o.algo, o.seed
    log(f"[1/5] training {algo} on {sc.name} (seed {seed}, {model.kinematics} kinematics)")
    train = learn_and_score(sc, o, model, progress)
    save_outputs(out, train, scenario_arg=o.scenario_arg or sc.source)
    single = _single_best(sc, train.rows, model, sorties)
    warning = train.warning()
    if warning is None:
        return _Learned(train, single, train.route, [])
    log(warning)
    why = f"{learned_label(algo)} is not a candidate: {warning.removeprefix('warning: ')}"
    return _Learned(train, single, None, [why])


@dataclass(frozen=True)
class _Learned:
    """Step 1's outcome."""

    train: TrainReport
    single: dict[str, Any]
    """The best single-ferry row (:func:`_single_best`)."""
    learned: Route | None
    """The learned route, None when it is no candidate (``notes`` say why)."""
    notes: list[str]


@dataclass(frozen=True)
class _Choice:
    """Step 2's outcome: the chosen plan, its row and why, every strategy's row, the
    AD-against-K rows, the chosen fleet with sorties (with a pack) and the notes."""

    plan: FleetPlan
    chosen: dict[str, Any]
    why: str
    rows: list[dict[str, Any]]
    per_k: list[dict[str, Any]]
    fleet: BatteryFleet | None
    notes: list[str]


def _choose(
    sc: Scenario,
    k: int,
    o: RunOptions,
    model: FlightModel,
    lrn: _Learned,
    sorties: bool,
    log: Callable[[str], None],
) -> _Choice:
    """Step 2: plan every strategy for K (with a pack: K vehicles with sorties on each
    shared route), choose by the fleet referee; the rows of AD against K."""
    algo, seed, single, learned = o.algo, o.seed, lrn.single, lrn.learned
    best = Route(tuple(next(r for r in lrn.train.rows if r["name"] == "best-cycle")["route"]))
    what = "with sorties and swaps" if sorties else "every fleet strategy"
    log(f"[2/5] planning {k} ferries ({what}), scored by the fleet referee")
    cands = _candidates(sc, k, best, learned, algo, seed, model)
    fleets: list[BatteryFleet] = []
    notes: list[str] = []
    if sorties:
        rows, fleets, notes = _battery_rows(
            sc, k, cands, model, single_best_s=single["ad_s"], seed=seed
        )
        plans = [c for c, _ in cands if len({r.canonical() for r in c.routes}) == 1]
    else:
        rows = [
            fleet_row(sc, c, single_best_s=single["ad_s"], seed=seed, laps=SIM_LAPS,
                      plan_s=plan_s, flight=model)
            for c, plan_s in cands
        ]  # fmt: skip
        plans = [c for c, _ in cands]
    rows = [r | {"learned": r["strategy"] == learned_label(algo)} for r in rows]
    pick, why = choose(rows)
    rows = [r | {"chosen": p == pick} for p, r in enumerate(rows)]
    plan, chosen = plans[pick], rows[pick]
    log(f"        chosen: {plan.strategy}, {why}")
    per_k = _per_k_rows(
        sc, best, lrn, o, flown=(k, chosen, sum(t for _, t in cands)), flight=model,
        battery_route=plan.routes[0] if sorties else None,
    )  # fmt: skip
    return _Choice(plan, chosen, why, rows, per_k, fleets[pick] if sorties else None, notes)


def _single_best(
    scenario: Scenario, rows: list[dict[str, Any]], flight: FlightModel, sorties: bool
) -> dict[str, Any]:
    """The best single-ferry row; with a pack its AD is the one with the swaps (the ferry
    lands too), so that ``vs_single_best`` compares like with like."""
    single = min((r for r in rows if math.isfinite(r["ad_s"])), key=lambda r: r["ad_s"])
    if not sorties:
        return single
    route = Route(tuple(single["route"]))
    one = battery_fleet(scenario, route, 1, flight, strategy=single["name"])
    return single | {"ad_s": one.ad.ad_s, "ad_without_swaps_s": single["ad_s"]}


def _fly_missions(
    sc: Scenario,
    out: Path,
    chosen_plan: tuple[FleetPlan, dict[str, Any]],
    model: FlightModel,
    o: RunOptions,
    log: Callable[[str], None],
) -> tuple[dict[str, Any], Plan, FleetValidation, tuple[FleetVehicle, ...]]:
    """Steps 3-4 without a pack: K missions of the chosen plan (and its row) and their
    manifest, flown together on stubs or on the K autopilots of ``o.connect``."""
    plan, chosen = chosen_plan
    laps, end = o.laps, o.end
    k = plan.k
    log(f"[3/5] compiling {k} missions ({plan.strategy})")
    vehicles, span = _mission_laps(sc, plan, laps, end, model)
    names = mission_names(k)
    for v, name in zip(vehicles, names, strict=True):
        write_mission(v.compiled, out / name, force=True)
    man_file = manifest_path(out / "mission.waypoints")
    written = FleetCompileResult(sc, man_file, plan, vehicles, tuple(names), chosen["ad_s"],
                                 model.kinematics, DEFAULT_SEPARATION_M)  # fmt: skip
    manifest = written.write_manifest()
    where = "sitl-stub (one per vehicle)" if o.connect is None else "the K autopilots given"
    log(f"[4/5] flying the {k} missions on {where} and replaying the traffic")
    specs = load_fleet(man_file, sc, k)
    val = validate_fleet(sc, specs, o.fly, flight=model)
    log(f"        {val.verdict}: flown {val.flown.ad_s:.2f} s vs planned {val.planned.ad_s:.2f} s")
    the_plan = plan_of_fleet(sc, plan, plan_legs_s(sc, plan, model), model.kinematics)
    doc = {
        "missions": {"manifest": MANIFEST, "files": names, "separation_m": DEFAULT_SEPARATION_M,
                     **span, "vehicles": manifest["vehicles"]},
        "flights": val.to_json(),
    }  # fmt: skip
    return doc, the_plan, val, vehicles


def _fly_battery(
    sc: Scenario,
    out: Path,
    fleet: BatteryFleet,
    model: FlightModel,
    o: RunOptions,
    log: Callable[[str], None],
) -> tuple[dict[str, Any], Plan, PlanFlight, tuple[FleetVehicle, ...]]:
    """Steps 3-4 with a pack: every vehicle's sorties of one period and ``plan.json``; each
    vehicle's sorties flown ``periods`` periods (:func:`mavferry.pipeline.plan.fly_plan`)."""
    laps, force = o.laps, o.force
    profile = model.profile
    plan = fleet.plan
    log(
        f"[3/5] writing {plan.sorties} sorties of one {plan.period_s:.1f} s period "
        f"({', '.join(f'vehicle {v.vehicle} from {v.offset_s:.1f} s' for v in plan.vehicles)}) "
        f"and {PLAN_MANIFEST}"
    )
    named = write_plan(out, fleet, profile, wind=model.wind, force=force)
    periods = periods_for(named, laps)
    log(f"[4/5] flying {periods} periods of every vehicle's sorties and replaying the traffic")
    missions = [tuple(s.compiled.mission for s in v) for v in fleet.sorties]
    val = fly_plan(sc, named, missions, model, o.fly, periods=periods, log=log)
    log(f"        {val.verdict}: flown {val.flown.ad_s:.2f} s vs planned {val.planned.ad_s:.2f} s")
    doc = {
        "missions": {"manifest": PLAN_MANIFEST, "files": plan_files(named)[:-1],
                     "separation_m": DEFAULT_SEPARATION_M, "periods": periods},
        "flights": val.to_json() | {"kind": "sorties"},
    }  # fmt: skip
    return doc, named, val, ()


__all__ = [
    "FleetRunReport",
    "check_fleet_run",
    "choose",
    "exchange_nodes",
    "fleet_out_dir",
    "fleet_run_files",
    "fleet_run_size",
    "mission_names",
    "run_fleet",
]
