"""Fly a :class:`~mavferry.dtn.plan.Plan` with sorties: K vehicles, each its sorties and swaps.

- :func:`write_plan` compiles nothing new: it writes every vehicle's sorties of one
  period (``v1-s01.waypoints`` … in flying order) and **one manifest**, ``plan.json``:
  the plan (:meth:`~mavferry.dtn.plan.Plan.to_json`: offsets, period, every vehicle's
  visit timeline and sorties, the referee's AD) and the pack it was planned with; with
  no-fly zones or an operating area, also the fence every vehicle flies with
  (:data:`FENCE_FILE`, QGC WPL 110 fence items as ``mavferry mission --fence`` writes,
  named by the manifest's ``fence``; docs/airspace.md).
- :func:`load_plan` reads a manifest back; each sortie's planned visits come from its
  own file's items (the plan is the files'), its downtime from the manifest.
- :func:`fly_plan` flies ``periods`` periods of every vehicle's sorties, each vehicle on
  its own autopilot (a stub started here, or the URL given for it), one vehicle after
  the other: a vehicle's flight does not depend on the others', so its timeline is the
  same flown alone or together. Each sortie's flown visits are placed on the plan's
  clock at its planned first visit (the vehicle flies the legs; the time on the ground,
  swaps included, is the plan's, as for one ferry: :mod:`mavferry.pipeline.sorties`),
  shifted by the vehicle's offset. The planned and flown AD are the fleet referee's closed
  form over each timeline with hand-overs, the CIs the same seeded (bounded) messages
  replayed on both (:func:`mavferry.dtn.fleet.fleet_figures`), over the window where every vehicle is on
  its schedule less one period for the last deliveries; PASS when the flown AD is within
  ``tolerance`` of the planned one and every sortie of every vehicle flew all its visits.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, get_args

from mavferry.core.errors import MavferryError
from mavferry.core.io import check_new_file, dumps_json, read_user_json
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.core.wind import CALM, Wind, WindSource, make_wind
from mavferry.dtn.fleet import FleetSimResult
from mavferry.dtn.plan import Plan, SortieSlot, VehiclePlan, plan_ad
from mavferry.mission.fence import scenario_fence
from mavferry.mission.formats import read_mission, write_fence, write_mission
from mavferry.mission.items import Mission
from mavferry.mission.plan import BatteryFleet
from mavferry.pipeline.fleet import MANIFEST, FleetTimeline, split_connect
from mavferry.pipeline.sorties import (
    SortieFlight,
    SortieSpec,
    fly_sorties,
    planned_timeline,
    specs_of_files,
)
from mavferry.pipeline.validate import FlyOptions, ValidationResult
from mavferry.timing.flight import FlightModel, flight_model

#: The manifest of a plan (``validate --plan``): the one manifest name (:data:`MANIFEST`).
PLAN_MANIFEST = MANIFEST
#: The fence of a plan's scenario, next to its manifest (written only when it has one).
FENCE_FILE = "fence.waypoints"
#: Pack fields a manifest records (the plan's own pack, replayed by ``validate --plan``).
PACK_FIELDS = ("battery_mah", "battery_v", "reserve_pct", "swap_s", "charge_w")


def sortie_file(vehicle: int, number: int) -> str:
    """The file of vehicle ``vehicle``'s sortie ``number`` of a period (the one naming rule)."""
    return f"v{vehicle}-s{number:02d}.waypoints"


def plan_files(plan: Plan) -> list[str]:
    """Every sortie file of ``plan`` and the manifest."""
    return [
        *(sortie_file(v.vehicle, s.number) for v in plan.vehicles for s in v.sorties),
        PLAN_MANIFEST,
    ]


def write_plan(
    out: Path,
    fleet: BatteryFleet,
    profile: VehicleProfile,
    *,
    wind: Wind = CALM,
    force: bool = False,
) -> Plan:
    """The sortie files and ``plan.json`` into ``out`` (module docstring); the plan returned
    names its files, the manifest records the ``wind`` it was planned in (``load_plan``
    flies it in that wind). Nothing is overwritten without ``force``."""
    plan = fleet.plan
    fence = scenario_fence(fleet.sortie_plans[0].scenario) if fleet.sortie_plans else ()
    for name in [*plan_files(plan), *([FENCE_FILE] if fence else [])]:
        check_new_file(out / name, force)
    out.mkdir(parents=True, exist_ok=True)
    if fence:
        write_fence(fence, out / FENCE_FILE, force=True)
    vehicles = []
    for v, sorties in zip(plan.vehicles, fleet.sorties, strict=True):
        slots = []
        for slot, s in zip(v.sorties, sorties, strict=True):
            name = sortie_file(v.vehicle, slot.number)
            write_mission(s.compiled, out / name, force=True)
            slots.append(dataclasses.replace(slot, mission=name))
        vehicles.append(dataclasses.replace(v, sorties=tuple(slots)))
    named = dataclasses.replace(plan, vehicles=tuple(vehicles))
    doc = {
        **named.to_json(),
        "ad_s": fleet.ad.ad_s,
        "periodic": fleet.ad.periodic,
        "pack": {f: getattr(profile, f) for f in PACK_FIELDS},
        "wind": wind.to_json(),
        **({"fence": FENCE_FILE} if fence else {}),
    }
    (out / PLAN_MANIFEST).write_text(dumps_json(doc, indent=2) + "\n")
    return named


def _field(doc: dict[str, Any], key: str, kind: type | tuple[type, ...], where: str) -> Any:
    """``doc[key]`` when it is a ``kind`` (a bool is no number), else one line naming it."""
    value = doc.get(key)
    if not isinstance(value, kind) or isinstance(value, bool):
        name = kind.__name__ if isinstance(kind, type) else "number"
        raise MavferryError(f"{where}: {key} must be a {name}")
    return value


@dataclass(frozen=True)
class LoadedPlan:
    """A manifest read back: the plan (its visits from the files' items) and the missions."""

    plan: Plan
    missions: tuple[tuple[Mission, ...], ...]
    """Per vehicle, its sorties' missions in flying order."""
    manifest_ad_s: float
    flight: FlightModel
    """The plan's model: its kinematics and pack, in the wind the manifest records."""
    notes: tuple[str, ...] = ()
    """What differs from the scenario (the wind), in words."""


def load_plan(
    path: Path, scenario: Scenario, *, kinematics: str | None = None, radius_m: float = 30.0
) -> LoadedPlan:
    """Read ``plan.json`` and its sortie files (module docstring); one clear line naming the
    file and field for bad input. ``kinematics`` None: the manifest's."""
    doc = read_user_json(path, "plan manifest")
    where = str(path)
    if not isinstance(doc, dict):
        raise MavferryError(f"{where}: a plan manifest is a JSON object")
    pack = _field(doc, "pack", dict, where)
    unknown = set(pack) - set(PACK_FIELDS)
    if unknown:
        raise MavferryError(f"{where}: pack.{sorted(unknown)[0]} is not a pack field")
    try:
        profile = dataclasses.replace(scenario.vehicle, **pack)
    except TypeError as exc:
        raise MavferryError(f"{where}: pack: {exc}") from None
    kin = kinematics or _field(doc, "kinematics", str, where)
    wind, wind_notes = _plan_wind(doc, scenario.wind, where)
    try:
        flight = flight_model(kin, profile, wind)
    except ValueError as exc:
        raise MavferryError(f"{where}: {exc}") from None
    vehicles, missions = [], []
    for q, vd in enumerate(_field(doc, "vehicles", list, where)):
        at = f"{where}: vehicles[{q}]"
        if not isinstance(vd, dict):
            raise MavferryError(f"{at} must be an object")
        alt = float(_field(vd, "altitude_m", (int, float), at))
        sc_v = dataclasses.replace(scenario, uav=dataclasses.replace(scenario.uav, altitude_m=alt))
        entries = _field(vd, "sorties", list, at)
        if not entries:
            raise MavferryError(f"{at}.sorties: a vehicle of a plan flies at least one sortie")
        files = []
        for j, sd in enumerate(entries):
            if not isinstance(sd, dict):
                raise MavferryError(f"{at}.sorties[{j}] must be an object")
            files.append(
                (path.parent / _field(sd, "mission", str, f"{at}.sorties[{j}]"),
                 float(_field(sd, "downtime_s", (int, float), f"{at}.sorties[{j}]")))
            )  # fmt: skip
        read = [(read_mission(p), str(p)) for p, _ in files]
        specs = specs_of_files(sc_v, read, flight=flight, radius_m=radius_m)
        specs = [
            dataclasses.replace(s, downtime_s=d) for s, (_, d) in zip(specs, files, strict=True)
        ]
        vehicles.append(
            vehicle_of_specs(
                int(_field(vd, "vehicle", int, at)), specs,
                Route(tuple(_field(vd, "route", list, at))),
                offset_s=float(_field(vd, "offset_s", (int, float), at)),
                sysid=int(_field(vd, "sysid", int, at)), altitude_m=alt,
            )
        )  # fmt: skip
        missions.append(tuple(s.mission for s in specs))
    periods = {round(v.period_s, 6) for v in vehicles}
    notes = () if len(periods) == 1 else ("the vehicles' periods differ: not a locked plan",)
    plan = Plan(scenario.name, tuple(vehicles), str(doc.get("strategy", "given")), kin, notes)
    return LoadedPlan(
        plan, tuple(missions), float(_field(doc, "ad_s", (int, float), where)), flight,
        wind_notes,
    )  # fmt: skip


def _plan_wind(
    doc: dict[str, Any], scenario_wind: Wind, where: str
) -> tuple[Wind, tuple[str, ...]]:
    """The wind a manifest was planned in (``wind``), and a note when it is not the
    scenario's; a manifest without one (written before it was recorded) flies the
    scenario's, said so."""
    wd = doc.get("wind")
    if wd is None:
        return scenario_wind, (
            f"{where} records no wind (an older manifest): flown in the scenario's, "
            f"{scenario_wind.words}",
        )
    if not isinstance(wd, dict):
        raise MavferryError(f"{where}: wind must be an object")
    speed = _field(wd, "speed_m_s", (int, float), f"{where}: wind")
    frm = wd.get("from_deg")
    if frm is not None and (not isinstance(frm, (int, float)) or isinstance(frm, bool)):
        raise MavferryError(f"{where}: wind.from_deg must be a number or null")
    gust = wd.get("gust_m_s")
    if gust is not None and (not isinstance(gust, (int, float)) or isinstance(gust, bool)):
        raise MavferryError(f"{where}: wind.gust_m_s must be a number or null")
    source = wd.get("source")
    wind = make_wind(
        float(speed), None if frm is None else float(frm),
        gust_m_s=None if gust is None else float(gust),
        source=source if source in get_args(WindSource) else "scenario",  # type: ignore[arg-type]
        where=f"{where}: wind",
    )  # fmt: skip
    same = (wind.speed_m_s, wind.from_deg, wind.any_direction, wind.gust_m_s) == (
        scenario_wind.speed_m_s, scenario_wind.from_deg, scenario_wind.any_direction,
        scenario_wind.gust_m_s,
    )  # fmt: skip
    if same or (wind.calm and scenario_wind.calm and wind.gust_m_s == scenario_wind.gust_m_s):
        return wind, ()
    return wind, (
        f"the plan was made in {wind.words} ({where}), the scenario says "
        f"{scenario_wind.words}: flown and scored in the plan's",
    )


def vehicle_of_specs(
    vehicle: int,
    specs: Sequence[SortieSpec],
    route: Route,
    *,
    offset_s: float,
    sysid: int,
    altitude_m: float | None,
) -> VehiclePlan:
    """A vehicle's period from its sorties to fly (each followed by its downtime)."""
    visits, starts = planned_timeline_ids(specs)
    slots = tuple(
        SortieSlot(k + 1, starts[k], s.nodes, s.visit_done_s, s.touchdown_s, s.downtime_s,
                   s.energy_wh, mission=Path(s.where).name)
        for k, s in enumerate(specs)
    )  # fmt: skip
    period = starts[-1] + specs[-1].touchdown_s + specs[-1].downtime_s
    return VehiclePlan(
        vehicle, route, tuple(visits), period, offset_s, sysid=sysid, altitude_m=altitude_m,
        sorties=slots,
    )  # fmt: skip


def planned_timeline_ids(
    specs: Sequence[SortieSpec],
) -> tuple[list[tuple[float, str]], list[float]]:
    """(t_s, node id) of every planned visit of ``specs`` flown back to back, and their take-offs."""
    out: list[tuple[float, str]] = []
    starts: list[float] = []
    t = 0.0
    for s in specs:
        starts.append(t)
        out += [(t + d, n) for n, d in zip(s.nodes, s.visit_done_s, strict=True)]
        t += s.touchdown_s + s.downtime_s
    return out, starts


@dataclass(frozen=True)
class VehicleFlight:
    """One vehicle's sorties flown."""

    vehicle: int
    validation: ValidationResult
    """Its own flights against its own plan (one ferry's replay across its swaps)."""
    flights: tuple[SortieFlight, ...]

    def to_json(self) -> dict[str, Any]:
        """JSON-ready."""
        v = self.validation
        return {
            "vehicle": self.vehicle,
            "autopilot": v.autopilot,
            "sorties_flown": len(self.flights),
            "visits_planned": sum(f.visits_planned for f in self.flights),
            "visits_flown": sum(f.visits_flown for f in self.flights),
            "planned_ad_s": v.planned_ad_s,
            "flown_ad_s": v.flown_ad_s,
            "gap": v.gap,
            "flights": [f.to_json() for f in self.flights],
        }


@dataclass(frozen=True)
class PlanFlight:
    """A plan flown: the fleet replay on the planned and the flown timelines."""

    plan: Plan
    referee_ad_s: float
    """The referee's exact AD of the plan (the time on the ground included)."""
    planned: FleetSimResult
    flown: FleetSimResult
    window_s: tuple[float, float]
    periods: int
    tolerance: float
    vehicles: tuple[VehicleFlight, ...]
    wall_s: float
    notes: tuple[str, ...] = ()

    @property
    def gap(self) -> float:
        """Flown vs planned replayed AD, relative."""
        return self.flown.ad_s / self.planned.ad_s - 1.0

    @property
    def passed(self) -> bool:
        """Every sortie flew all its visits and the flown AD is within tolerance."""
        complete = all(f.visits_flown == f.visits_planned for v in self.vehicles for f in v.flights)
        return complete and abs(self.gap) <= self.tolerance

    @property
    def verdict(self) -> str:
        """PASS or FAIL."""
        return "PASS" if self.passed else "FAIL"

    def to_json(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "verdict": self.verdict,
            "referee_ad_s": self.referee_ad_s,
            "planned_ad_s": self.planned.ad_s,
            "flown_ad_s": self.flown.ad_s,
            "flown_ci95_s": self.flown.ci95_s,
            "gap": self.gap,
            "tolerance": self.tolerance,
            "window_s": list(self.window_s),
            "periods_flown": self.periods,
            "messages": self.planned.messages,
            "sim_share": self.planned.share,
            "delivered_planned": self.planned.delivered,
            "delivered_flown": self.flown.delivered,
            "vehicles": [v.to_json() for v in self.vehicles],
            "wall_s": self.wall_s,
            "notes": list(self.notes),
        }


def fly_plan(
    scenario: Scenario,
    plan: Plan,
    missions: Sequence[Sequence[Mission]],
    flight: FlightModel,
    fly: FlyOptions = FlyOptions(),
    *,
    periods: int = 3,
    on_visit: Callable[[str, int, float], None] | None = None,
    log: Callable[[str], None] = lambda msg: None,
) -> PlanFlight:
    """Fly ``periods`` periods of every vehicle's sorties and compare (module docstring), on
    stubs or on the autopilots of ``fly.connect`` (``URL1;URL2;…``, one per vehicle). The
    window where every vehicle is on its schedule, less a period for the last deliveries,
    is checked before anything flies (MavferryError, exit 2, when it is empty: fly more
    periods)."""
    t_wall = time.monotonic()
    connect = None if fly.connect is None else split_connect(fly.connect, plan.k)
    seed = fly.seed
    p = plan.period_s
    planned_tl, flown_tl = FleetTimeline(), FleetTimeline()
    bounds = []
    todo = []
    for f, (v, ms) in enumerate(zip(plan.vehicles, missions, strict=True)):
        alt = v.altitude_m if v.altitude_m is not None else scenario.uav.altitude_m
        sc_v = dataclasses.replace(scenario, uav=dataclasses.replace(scenario.uav, altitude_m=alt))
        specs = [
            SortieSpec(
                r * len(v.sorties) + s.number, s.mission or f"vehicle {v.vehicle} sortie {s.number}",
                ms[s.number - 1], s.nodes, s.visit_done_s, s.touchdown_s, s.energy_wh,
                _reserve(flight.profile, s.energy_wh), s.downtime_s,
            )
            for r in range(periods)
            for s in v.sorties
        ]  # fmt: skip
        planned, _ = planned_timeline(sc_v, specs)
        for vis in planned:
            planned_tl.add(f, vis.node, v.offset_s + vis.time_s)
        bounds.append((v.offset_s + planned[0].time_s, v.offset_s + planned[-1].time_s))
        todo.append((v, sc_v, specs))
    start = max(b[0] for b in bounds)
    end = min(b[1] for b in bounds) - p
    if not end > start:
        raise MavferryError(
            f"{periods} period(s) of every vehicle's sorties overlap too little to compare the "
            "plan (the window where all are on their schedule, less one period, is empty): "
            "fly more periods (--fly-laps)"
        )
    results = []
    for f, (v, sc_v, specs) in enumerate(todo):
        url = None if connect is None else connect[f]
        log(
            f"        vehicle {v.vehicle}: {len(specs)} sorties ({periods} periods) on "
            f"{'sitl-stub' if url is None else url}"
        )
        t_v = time.monotonic()
        flown = fly_sorties(
            sc_v, specs, dataclasses.replace(fly, connect=url), flight=flight, on_visit=on_visit
        )
        val, flights = flown.validation, flown.flights
        results.append(VehicleFlight(v.vehicle, val, flights))
        log(f"        vehicle {v.vehicle}: {val.verdict} alone, {time.monotonic() - t_v:.1f} s")
        for fl in flights:
            for vis in fl.flown:
                flown_tl.add(f, vis.node, v.offset_s + vis.time_s)

    notes = [
        f"{plan.k} vehicles, each flown on its own autopilot one after the other; their "
        "timelines are joined on the plan's clock (offsets), the hand-overs replayed on the "
        "joined timeline; the time on the ground is the plan's"
    ]
    return PlanFlight(
        plan, plan_ad(scenario, plan).ad_s,
        planned_tl.replay(scenario, plan.k, start_s=start, end_s=end, seed=seed),
        flown_tl.replay(scenario, plan.k, start_s=start, end_s=end, seed=seed), (start, end), periods, fly.tolerance, tuple(results),
        time.monotonic() - t_wall, tuple(notes),
    )  # fmt: skip


@dataclass(frozen=True)
class PlanValidation:
    """``validate --plan``: the manifest read back and the plan flown."""

    loaded: LoadedPlan
    flown: PlanFlight

    @property
    def passed(self) -> bool:
        """The plan flew as planned (:attr:`PlanFlight.passed`)."""
        return self.flown.passed

    def to_json(self) -> dict[str, Any]:
        """``validate --plan --json``: the flights, the plan as read, its manifest AD and
        wind, every note (the manifest's first)."""
        doc = self.flown.to_json()
        return doc | {
            "plan": self.loaded.plan.to_json(),
            "manifest_ad_s": self.loaded.manifest_ad_s,
            "wind": self.loaded.flight.wind.to_json(),
            "notes": [*self.loaded.notes, *doc["notes"]],
        }


def validate_plan(
    scenario: Scenario,
    path: Path,
    fly: FlyOptions,
    *,
    kinematics: str | None = None,
    periods: int = 3,
    note: Callable[[str], None] = lambda line: None,
    on_visit: Callable[[str, int, float], None] | None = None,
) -> PlanValidation:
    """Read ``path`` (:func:`load_plan`; its notes reach ``note`` before anything flies) and
    fly ``periods`` periods of it (:func:`fly_plan`), on stubs or on the autopilots of
    ``fly.connect`` (``URL1;URL2;…``, one per vehicle)."""
    loaded = load_plan(path, scenario, kinematics=kinematics, radius_m=fly.radius_m)
    for line in loaded.notes:  # the plan's wind, when it is not the scenario's
        note(f"note: {line}")
    flown = fly_plan(
        scenario,
        loaded.plan,
        loaded.missions,
        loaded.flight,
        fly,
        periods=periods,
        on_visit=on_visit,
    )
    return PlanValidation(loaded, flown)


def _reserve(profile: VehicleProfile, energy_wh: float) -> float | None:
    cap = profile.capacity_wh
    return None if cap is None else 100.0 * (1.0 - energy_wh / cap)


def periods_for(plan: Plan, laps: int) -> int:
    """Periods that fly at least ``laps`` laps of every vehicle's route (at least 3)."""
    per = min(
        sum(len(s.nodes) for s in v.sorties) / len(v.route) for v in plan.vehicles if v.sorties
    )
    return max(3, math.ceil(laps / per))


__all__ = [
    "FENCE_FILE",
    "PLAN_MANIFEST",
    "LoadedPlan",
    "PlanFlight",
    "PlanValidation",
    "VehicleFlight",
    "fly_plan",
    "load_plan",
    "periods_for",
    "plan_files",
    "sortie_file",
    "validate_plan",
    "vehicle_of_specs",
    "write_plan",
]
