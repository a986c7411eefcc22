"""Fly a sortie plan and prove the delay it delivers, swaps included (issue 16); and the
battery ``run`` plans with (:func:`run_battery`: the scenario's pack, else the default one,
said so; :func:`power_model_use`: the power model's speeds against its fit).

Every sortie of a :class:`~mavferry.mission.sorties.SortiePlan` is uploaded,
flown and landed in turn on one autopilot (a ``sitl-stub`` started here, at the
``[sorties] base`` when the scenario names one, or ``connect``), with
:func:`mavferry.pipeline.validate.fly_mission`. The planned timeline is the plan's: sortie k
takes off ``touchdown + downtime`` after sortie k−1 took off (the downtime: ``swap_s``,
or the energy it used / ``charge_w``). The flown timeline keeps each sortie's flown visits (vehicle clock,
MISSION_ITEM_REACHED) aligned on its planned first visit, so the swaps and
the take-off to the first visit are the plan's (the time on the ground is the
plan's swap or charge; the legs in the air are measured). The same seeded messages are replayed
on both (:func:`mavferry.dtn.timelines.compare_timelines`): the AD with the
downtime, planned and flown, and the verdict of :mod:`mavferry.pipeline.validate`.
Before each sortie the battery is swapped (MAV_CMD_BATTERY_RESET), after it the
energy used is read from BATTERY_STATUS; a sortie cut short (a battery failsafe's
RTL) fails naming the sortie and the leg.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mavferry.core.errors import MavferryError
from mavferry.core.io import check_new_file
from mavferry.core.route import find_period
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import SITL_BATTERY_V, VehicleProfile
from mavferry.dtn.timelines import Visit, compare_timelines
from mavferry.link.driver import VehicleLink
from mavferry.link.stub import LocalStub
from mavferry.mission.checks import (
    MAX_PLANNED_ITEMS,
    check_airspace,
    check_flight_size,
    check_flyable,
    check_track,
    check_waypoints_near_nodes,
)
from mavferry.mission.fence import scenario_fence
from mavferry.mission.formats import write_mission
from mavferry.mission.interpret import timeline
from mavferry.mission.items import Mission, mavlink
from mavferry.mission.sorties import (
    SortiePlan,
    check_energy,
    check_reach,
    items_energy_wh,
    pack_words,
    sortie_scenario,
    touchdown_s,
)
from mavferry.mission.visits import label_nodes, planned_visits_for
from mavferry.pipeline.validate import (
    NODE_RADIUS_M,
    FlyOptions,
    Leg,
    ValidationResult,
    fly_mission,
    probe,
)
from mavferry.timing.cycles import analytic_ad_cycle
from mavferry.timing.flight import FlightModel, flight_or_constant
from mavferry.timing.wind import check_legs

#: The pack ``run --battery default`` plans with: the ArduCopter SITL quad's (issue 16), at
#: :data:`~mavferry.core.vehicle.SITL_BATTERY_V`.
DEFAULT_PACK_MAH = 5000.0
#: Cruise speeds the power model's fit covers (issue 16: the SITL quad from 5 to 15 m/s).
POWER_FIT_M_S = (5.0, 15.0)

BatteryChoice = Literal["auto", "default", "none"]
BatterySource = Literal["scenario", "default", "none"]


@dataclass(frozen=True)
class RunBattery:
    """The battery ``run`` plans with, where it comes from, and what it said about it."""

    source: BatterySource
    """``scenario``: its ``[vehicle]`` (or ``--vehicle FILE``) declares ``battery_mah``;
    ``default``: ``--battery default``, the SITL quad's :data:`DEFAULT_PACK_MAH`; ``none``: no
    pack declared (or ``--battery none``): energy ignored, no sorties."""
    profile: VehicleProfile
    """The profile to plan with: a pack, except for ``none`` (``battery_mah`` None)."""
    line: str
    """What ``run`` prints about it."""


def run_battery(profile: VehicleProfile, choice: BatteryChoice = "auto") -> RunBattery:
    """The one place the pack of a run is resolved (single ferry and fleet alike).

    ``auto``: the profile's pack when it declares one (``[vehicle] battery_mah``, or a
    ``--vehicle FILE``), else none: a bundled scenario runs as shipped, without energy,
    and says so. ``default``: the SITL quad's :data:`DEFAULT_PACK_MAH` pack (replacing a
    declared one, said so). ``none``: energy ignored even when a pack is declared."""
    bare = dataclasses.replace(profile, battery_mah=None)
    if choice == "none":
        return RunBattery(
            "none", bare,
            "battery: --battery none: energy ignored (no sorties, no reserve check)",
        )  # fmt: skip
    if choice == "default":
        p = dataclasses.replace(profile, battery_mah=DEFAULT_PACK_MAH, battery_v=SITL_BATTERY_V)
        was = (
            ""
            if profile.battery_mah is None
            else f" (replacing the scenario's {pack_words(profile)})"
        )
        return RunBattery(
            "default", p,
            f"battery: --battery default: the SITL quad's {pack_words(p)}{was}, "
            f"{p.downtime_words}",
        )  # fmt: skip
    if profile.battery_mah is not None:
        return RunBattery(
            "scenario",
            profile,
            f"battery: the scenario's {pack_words(profile)}, {profile.downtime_words}",
        )
    return RunBattery(
        "none", bare,
        "battery: none declared by the scenario: flying without energy (no sorties); "
        f"--battery default plans the SITL quad's {DEFAULT_PACK_MAH:g} mAh pack",
    )  # fmt: skip


@dataclass(frozen=True)
class PowerModelUse:
    """At which cruise speeds the power model is used, against the speeds it was fitted on."""

    planned_speed_m_s: float
    """The plan's energy: the multicopter cruise speed, min(commanded, the vehicle's cap)."""
    flown_speed_m_s: float
    """The speed the plan's timing flies (and the stub draws its power at): the commanded
    speed under ``constant``, the capped one under ``multicopter``."""
    fit_m_s: tuple[float, float] = POWER_FIT_M_S

    @property
    def extrapolated(self) -> bool:
        """True when either speed lies outside the fit."""
        lo, hi = self.fit_m_s
        return not all(lo <= v <= hi for v in (self.planned_speed_m_s, self.flown_speed_m_s))

    @property
    def line(self) -> str:
        """One line on it, for ``run``'s output."""
        lo, hi = self.fit_m_s
        fit = f"the fit covers {lo:g}-{hi:g} m/s"
        planned = f"planned energy at {self.planned_speed_m_s:.2f} m/s (multicopter cruise)"
        if not self.extrapolated:
            return f"power model: {planned}; {fit}"
        flown = (
            ""
            if self.flown_speed_m_s == self.planned_speed_m_s
            else f", flown at {self.flown_speed_m_s:g} m/s (the stub draws its power there)"
        )
        return f"power model EXTRAPOLATED: {planned}{flown}; {fit}"

    def to_json(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "planned_speed_m_s": self.planned_speed_m_s,
            "flown_speed_m_s": self.flown_speed_m_s,
            "fit_m_s": list(self.fit_m_s),
            "power_model_extrapolated": self.extrapolated,
        }


def power_model_use(scenario: Scenario, flight: FlightModel) -> PowerModelUse:
    """The cruise speeds a plan of ``scenario`` uses the power model at (:class:`PowerModelUse`)."""
    planned = flight.profile.cruise_m_s(scenario.uav.speed_m_s)
    flown = planned if flight.kinematics == "multicopter" else scenario.uav.speed_m_s
    return PowerModelUse(planned, flown)


def energy_summary(battery: RunBattery, power: PowerModelUse, scenario: Scenario) -> dict[str, Any]:
    """``report.json``'s ``energy``: the pack planned with, where it came from, the power
    model's speeds against its fit; with ``--battery none`` just that energy was ignored."""
    p = battery.profile
    if battery.source == "none":
        return {"battery_source": "none", "energy": "ignored", "power_model_extrapolated": None,
                "line": battery.line}  # fmt: skip
    return {
        "battery_source": battery.source,
        "energy": "planned",
        "battery_mah": p.battery_mah,
        "battery_v": p.battery_v,
        "capacity_wh": p.capacity_wh,
        "usable_wh": p.usable_wh,
        "reserve_pct": p.reserve_pct,
        "swap_s": None if p.charge_w is not None else p.swap_s,
        "charge_w": p.charge_w,
        "base": scenario.base,
        "power_model": power.to_json(),
        "power_model_extrapolated": power.extrapolated,
        "line": battery.line,
        "power_line": power.line,
    }


def prepare_battery(
    scenario: Scenario,
    flight: FlightModel,
    choice: BatteryChoice,
    log: Callable[[str], None],
) -> tuple[RunBattery, PowerModelUse, dict[str, Any]]:
    """``run``'s battery before it trains: the pack (:func:`run_battery`, logged), the power
    model's speeds (logged when extrapolated), the report's ``energy``; EnergyError (exit 2)
    when a node is out of the pack's reach, with what to change."""
    bat = run_battery(flight.profile, choice)
    power = power_model_use(scenario, flight.with_profile(bat.profile))
    log(bat.line)
    if bat.source != "none":
        if power.extrapolated:
            log(power.line)
        which = "the default pack" if bat.source == "default" else "the pack"
        check_reach(
            scenario, flight.with_profile(bat.profile),
            hint=f"{which} cannot serve this network: declare [vehicle] battery_mah (a larger "
            "pack), or a [sorties] base nearer, or pass --battery none",
        )  # fmt: skip
    return bat, power, energy_summary(bat, power, scenario)


def sortie_path(out: Path, number: int, count: int) -> Path:
    """``OUT-s01.EXT``: the file of distinct sortie ``number`` of ``count`` (two digits at
    least; the one naming rule of ``compile --sorties`` and ``run``)."""
    width = max(2, len(str(count)))
    return out.with_name(f"{out.stem}-s{number:0{width}d}{out.suffix}")


@dataclass(frozen=True)
class SortieFiles:
    """The files of a sortie plan: one per distinct sortie, flown in the plan's order.

    Sorties whose missions are the same item for item are one file flown again (issue 27:
    twenty identical files were "fly s01 twenty times")."""

    flown: tuple[Path, ...]
    """The file each sortie of the plan flies, in flying order (a file may repeat)."""
    written: tuple[Path, ...]
    """Every file written: each distinct sortie in every format asked for."""
    removed: tuple[Path, ...] = ()
    """Sortie files of an earlier plan under the same name (``OUT-sNN.EXT`` beyond this
    plan's), removed with ``force`` so that no stale sortie reads as part of this plan."""

    @property
    def order(self) -> list[tuple[Path, int, int, int]]:
        """Consecutive sorties flying the same file, as (file, times, first, last sortie)."""
        out: list[tuple[Path, int, int, int]] = []
        for k, f in enumerate(self.flown, start=1):
            if out and out[-1][0] == f:
                out[-1] = (f, out[-1][1] + 1, out[-1][2], k)
            else:
                out.append((f, 1, k, k))
        return out


def write_sortie_files(
    plan: SortiePlan, out: Path, exts: Sequence[str], *, force: bool, kind: str | None = None
) -> SortieFiles:
    """One file per distinct sortie of ``plan``, ``OUT-s01.EXT`` … (:func:`sortie_path`), in
    each of ``exts`` (the first names :attr:`SortieFiles.flown`); ``kind`` forces the format
    of a one-extension call. Nothing is overwritten without ``force``; every path is
    checked before any is written. Sortie files of an earlier, longer plan under the same
    name are refused without ``force`` and removed with it (:attr:`SortieFiles.removed`)."""
    distinct: list[Mission] = []
    index: list[int] = []
    for s in plan.sorties:
        m = s.compiled.mission
        if m not in distinct:
            distinct.append(m)
        index.append(distinct.index(m))
    count = len(distinct)
    paths = [
        [sortie_path(out.with_suffix(ext), d + 1, count) for ext in exts] for d in range(count)
    ]
    for row in paths:
        for path in row:
            check_new_file(path, force)
    stale = stale_sortie_files(out, exts, {p for row in paths for p in row})
    if stale and not force:
        raise MavferryError(
            f"{stale[0]}: a sortie file of an earlier plan (this plan has {count}); "
            "it would read as part of this one: remove it or use --force"
        )
    for path in stale:
        path.unlink()
    for d, row in enumerate(paths):
        s = plan.sorties[index.index(d)]
        for path in row:
            write_mission(s.compiled, path, kind, force=True)
    return SortieFiles(
        tuple(paths[d][0] for d in index), tuple(p for row in paths for p in row), tuple(stale)
    )


def stale_sortie_files(out: Path, exts: Sequence[str], keep: set[Path]) -> list[Path]:
    """Regular files named like :func:`sortie_path` of ``out`` in one of ``exts`` (any number,
    any width) that are not in ``keep``: the sorties of an earlier plan."""
    found: list[Path] = []
    if not out.parent.is_dir():
        return found
    for ext in exts:
        pattern = re.compile(rf"{re.escape(out.stem)}-s\d+{re.escape(ext)}")
        for path in sorted(out.parent.iterdir()):
            if pattern.fullmatch(path.name) and path not in keep:
                if path.is_symlink() or not path.is_file():
                    raise MavferryError(f"{path}: not a regular file; remove it by hand")
                found.append(path)
    return found


@dataclass(frozen=True)
class SortieFlight:
    """One flown sortie."""

    number: int
    file: str
    visits_planned: int
    visits_flown: int
    energy_planned_wh: float
    energy_used_wh: float | None
    """From BATTERY_STATUS after touchdown (energy_consumed, or current_consumed × the
    nominal voltage where the vehicle reports no energy); None without a reading."""
    reserve_pct_left_planned: float | None
    first_s: float
    """Planned completion of its first visit on the plan's clock (s)."""
    touchdown_s: float
    """Planned touchdown on the plan's clock (s)."""
    flown: tuple[Visit, ...] = ()
    """Its flown visits on the plan's clock (its first visit at the planned time: the vehicle
    flies the legs, the time on the ground is the plan's)."""

    def to_json(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "number": self.number,
            "file": self.file,
            "visits_planned": self.visits_planned,
            "visits_flown": self.visits_flown,
            "energy_planned_wh": self.energy_planned_wh,
            "energy_used_wh": self.energy_used_wh,
            "reserve_pct_left_planned": self.reserve_pct_left_planned,
            "first_visit_s": self.first_s,
            "touchdown_s": self.touchdown_s,
        }


@dataclass(frozen=True)
class SortiesFlown:
    """What :func:`fly_sorties` returns: the validation of the sorties flown in order (the AD
    with the time on the ground) and each sortie's own figures."""

    validation: ValidationResult
    flights: tuple[SortieFlight, ...]

    @property
    def passed(self) -> bool:
        """The validation's verdict."""
        return self.validation.passed

    def to_json(self) -> dict[str, Any]:
        """``validate SCEN FILE FILE...``'s JSON: the validation, its AD, every sortie."""
        v = self.validation
        return v.to_json() | {"ad_s": v.flown_ad_s, "sorties": [f.to_json() for f in self.flights]}


@dataclass(frozen=True)
class SortieSpec:
    """One sortie to fly: its mission (nodes labelled) and what the plan says of it."""

    number: int
    where: str
    mission: Mission
    nodes: tuple[str, ...]
    """Node of each planned visit, in order."""
    visit_done_s: tuple[float, ...]
    """Planned completion of each visit, from the start of the take-off."""
    touchdown_s: float
    energy_wh: float
    reserve_pct_left: float | None
    downtime_s: float
    """Time on the ground after it (swap, or the charge of ``energy_wh``)."""


def _sortie_mission(
    mission: Mission, scenario: Scenario, *, where: str, radius_m: float = NODE_RADIUS_M
) -> Mission:
    """Each NAV_WAYPOINT labelled with its node, a sortie being allowed to visit only some
    nodes (a part lap on a small pack): :func:`_check_covers` checks the sorties together.
    MavferryError (exit 2) for a waypoint far from every node that is no turn point of the
    legs around the zones (:func:`check_waypoints_near_nodes`), and for a leg that crosses
    a zone or leaves the area (:func:`check_airspace`, one line per crossing): refused
    before anything flies, as one mission is by ``validate``."""
    labelled = label_nodes(mission, scenario, tol_m=radius_m)
    check_waypoints_near_nodes(labelled, scenario, where=where, radius_m=radius_m)
    check_airspace(labelled, scenario, where=where)
    return labelled


def _check_covers(specs: list[SortieSpec], scenario: Scenario) -> None:
    """MavferryError (exit 2) when the sorties together never visit some node."""
    visited = {n for s in specs for n in s.nodes}
    missing = [n.id for n in scenario.nodes if n.id not in visited]
    if missing:
        names = ", ".join(s.where for s in specs)
        raise MavferryError(
            f"{names}: the sorties never visit {', '.join(missing)} of scenario {scenario.name!r}"
        )


def specs_of_plan(plan: SortiePlan, files: list[str]) -> list[SortieSpec]:
    """The sorties of a plan, named by ``files``."""
    out = []
    for s, where in zip(plan.sorties, files, strict=True):
        m = len(s.compiled.route)
        nodes = tuple(s.compiled.route.nodes[k % m] for k in range(s.visits))
        out.append(
            SortieSpec(
                s.number,
                where,
                _sortie_mission(s.compiled.mission, plan.scenario, where=where),
                nodes,
                s.visit_done_s,
                s.touchdown_s,
                s.energy_wh,
                s.reserve_pct_left,
                s.downtime_s,
            )
        )
    _check_covers(out, plan.scenario)
    return out


def specs_of_files(
    scenario: Scenario,
    missions: list[tuple[Mission, str]],
    *,
    flight: FlightModel,
    radius_m: float = NODE_RADIUS_M,
) -> list[SortieSpec]:
    """Sortie files read back (``mavferry validate SCEN FILE...``): planned visits from
    their items, touchdown and energy as the planner has them."""
    out = []
    profile = flight.profile
    cap = profile.capacity_wh
    for k, (mission, where) in enumerate(missions, start=1):
        labelled = _sortie_mission(mission, scenario, where=where, radius_m=radius_m)
        check_flyable(labelled, where=where)
        planned = planned_visits_for(
            labelled, scenario, tol_m=radius_m, flight=flight, max_items=MAX_PLANNED_ITEMS
        )
        check_flight_size(labelled, planned, where=where, laps=None)
        if not planned:
            raise MavferryError(f"{where}: the mission visits no node of {scenario.name}")
        tl = timeline(labelled, speed_m_s=scenario.uav.speed_m_s, flight=flight)
        energy = items_energy_wh(labelled, scenario, profile)
        check_energy(energy, profile, where=where, hint="refused before take-off")
        out.append(
            SortieSpec(
                k,
                where,
                labelled,
                tuple(v.node_id for v in planned),
                tuple(v.done_s for v in planned),
                touchdown_s(tl, flight, scenario.uav.altitude_m),
                energy,
                None if cap is None else 100.0 * (1.0 - energy / cap),
                profile.downtime_s(energy),
            )
        )
    _check_covers(out, scenario)
    return out


def planned_timeline(
    scenario: Scenario, specs: list[SortieSpec]
) -> tuple[list[Visit], list[float]]:
    """Visit completions of all the sorties on one clock (t = 0 at the first take-off), and
    the take-off time of each sortie (after the previous one's touchdown and downtime)."""
    visits: list[Visit] = []
    starts: list[float] = []
    t = 0.0
    for s in specs:
        starts.append(t)
        visits += [Visit(scenario.index(n), t + d) for n, d in zip(s.nodes, s.visit_done_s,
                                                                     strict=True)]  # fmt: skip
        t += s.touchdown_s + s.downtime_s
    return visits, starts


def validate_sorties(
    plan: SortiePlan,
    *,
    files: list[str],
    fly: FlyOptions = FlyOptions(),
    flight: FlightModel | None = None,
    on_visit: Callable[[str, int, float], None] | None = None,
) -> SortiesFlown:
    """Fly every sortie of ``plan`` in order (module docstring); ``files`` name them."""
    return fly_sorties(
        plan.scenario,
        specs_of_plan(plan, files),
        fly,
        analytic_ad_s=plan.ad_s,
        flight=flight,
        on_visit=on_visit,
    )


def fly_sorties(
    sc: Scenario,
    specs: list[SortieSpec],
    fly: FlyOptions = FlyOptions(),
    *,
    analytic_ad_s: float | None = None,
    flight: FlightModel | None = None,
    on_visit: Callable[[str, int, float], None] | None = None,
) -> SortiesFlown:
    """Fly ``specs`` in order on one autopilot (module docstring; ``fly.connect``, ``.speedup``,
    ``.seed``, ``.tolerance``, the timeouts), from ``[sorties] base`` when the scenario names
    one. ``analytic_ad_s`` (the plan's long-run AD with the downtime) defaults to the
    analytic AD of these sorties repeated."""
    t_wall = time.monotonic()
    sc = sortie_scenario(sc)
    model = flight_or_constant(sc, flight)
    vehicle = model.profile
    check_legs(sc, vehicle, model.wind)  # a wind the vehicle cannot fly: refused before take-off
    plan_tl, starts = planned_timeline(sc, specs)
    loop = _Loop(scenario_fence(sc), [], fly, on_visit, vehicle)
    notes: list[str] = []
    with contextlib.ExitStack() as stack:
        link, autopilot = _sortie_link(stack, sc, model, fly)
        flights = [
            _fly_sortie(link, sc, s, start, loop, first=k == 0)
            for k, (s, start) in enumerate(zip(specs, starts, strict=True))
        ]
        if loop.fence or sc.geometry is not None:  # as validate does for one mission (issue 24)
            notes.append(check_track(sc, loop.track, loop.fence, link.fence_breach_count))
    flown = [v for f in flights for v in f.flown]
    nodes = [v.node for v in plan_tl]
    cycle = find_period(nodes, min_repeats=2) or nodes
    m = len(cycle)
    if analytic_ad_s is None:  # these sorties flown again and again
        times = [v.time_s for v in plan_tl]
        close = starts[-1] + specs[-1].touchdown_s + specs[-1].downtime_s + specs[0].visit_done_s[0]
        legs = np.diff([*times, close])
        analytic_ad_s = analytic_ad_cycle(legs, sc.rate_matrix, nodes)
    cmp = compare_timelines(sc, plan_tl, flown, lap_visits=m, seed=fly.seed)
    notes.insert(0, _downtime_note(sc, specs, vehicle))
    if [v.node for v in flown] != nodes:
        notes.append("the vehicle visited the nodes in another order than planned")
    result = ValidationResult(
        scenario=sc.name,
        route=tuple(sc.nodes[k].id for k in cycle),
        autopilot=autopilot,
        laps_planned=len(plan_tl) // m,
        laps_flown=len(flown) // m,
        flown_ad_s=cmp.flown.ad_s,
        flown_ci95_s=cmp.flown.ci95_s,
        planned_ad_s=cmp.planned.ad_s,
        analytic_ad_s=analytic_ad_s,
        delivery_ratio=cmp.flown_flight.delivery_ratio,
        compared_delivery_planned=cmp.planned.delivery_ratio,
        compared_delivery_flown=cmp.flown.delivery_ratio,
        tolerance=fly.tolerance,
        legs=_legs(sc, plan_tl, flown, _ground_legs(specs)),
        kinematics=model.kinematics,
        wind=model.wind,
        flight_s=flown[-1].time_s - flown[0].time_s,
        wall_s=time.monotonic() - t_wall,
        notes=tuple(notes),
        sim_messages=cmp.sim_messages,
        sim_share=cmp.sim_share,
    )
    return SortiesFlown(result, tuple(flights))


def _downtime_note(sc: Scenario, specs: list[SortieSpec], vehicle: VehicleProfile) -> str:
    """The note that the AD includes the time on the ground, and what that time is."""
    charging = vehicle.charge_w is not None
    down = vehicle.downtime_words
    if charging:
        lo, hi = min(s.downtime_s for s in specs), max(s.downtime_s for s in specs)
        down += f" ({lo:.0f}–{hi:.0f} s on the ground)"
    where = f" at {sc.base}" if sc.base is not None else ""
    return (
        f"{len(specs)} sorties with {down}{where}: the AD includes the time on the ground; "
        f"the vehicle flies the legs, the {'charges' if charging else 'swaps'} are the plan's"
    )


def _sortie_link(
    stack: contextlib.ExitStack[Any],
    sc: Scenario,
    model: FlightModel,
    fly: FlyOptions,
) -> tuple[VehicleLink, str]:
    """The link to the one vehicle that flies the sorties (a stub started here at the base,
    with the pack, or ``fly.connect``) and the autopilot's description."""
    vehicle, connect = model.profile, fly.connect
    if connect is None:
        stub = stack.enter_context(
            LocalStub(
                speedup=fly.speedup, home=(sc.home_lat_deg, sc.home_lon_deg, 0.0),
                speed_m_s=sc.uav.speed_m_s, flight=model,
                extra_args=("--battery-mah", f"{vehicle.battery_mah:g}")
                if vehicle.battery_mah is not None else (),
            )
        )  # fmt: skip
        url, autopilot = stub.url, "sitl-stub (started here)"
    else:
        url, autopilot = connect, connect
    link = stack.enter_context(VehicleLink.connect(url, timeout=fly.timeout_s))
    if connect is not None:  # who flies it (the plan is the files', not re-planned)
        facts = probe(link, vehicle, speed_m_s=sc.uav.speed_m_s, read_params=False)
        autopilot = f"{facts.description} at {connect}"
    return link, autopilot


@dataclass(frozen=True)
class _Loop:
    """What every sortie of one flight shares."""

    fence: tuple[Any, ...]
    """The fence, uploaded and verified with the first sortie."""
    track: list[tuple[float, float, float]]
    """The flown track, every sortie's (checked against the zones at the end)."""
    fly: FlyOptions
    """Its idle and wall timeouts."""
    on_visit: Callable[[str, int, float], None] | None
    vehicle: VehicleProfile
    """Its profile (the nominal voltage of an energy read back in mAh)."""


def _fly_sortie(
    link: VehicleLink, sc: Scenario, s: SortieSpec, start: float, loop: _Loop, *, first: bool
) -> SortieFlight:
    """Swap the pack, fly sortie ``s`` (planned to take off at ``start``), read the energy
    used; its flown visits on the plan's clock. A sortie cut short fails (exit 1) naming
    the sortie and the leg."""
    mission = s.mission
    seqs = {q for q, it in enumerate(mission.items) if q > 0 and it.node_id}

    def visit_cb(seq: int, t: float) -> None:
        if loop.on_visit is not None:
            loop.on_visit(mission.items[seq].node_id or "?", seq, t)

    _swap(link)
    reached = fly_mission(
        link, mission, loop.fly, cycle_seqs=seqs, max_visits=None, on_visit=visit_cb,
        fence=loop.fence if first else (), track=loop.track,
    )  # fmt: skip
    said = link.last_text  # commands clear it
    used_wh = _energy_used(link, loop.vehicle)
    if len(reached) != len(s.nodes):
        done = s.nodes[: len(reached) + 1]
        leg = f"{done[-2]}→{done[-1]}" if len(done) > 1 else f"home→{done[-1]}"
        left = "" if link.battery is None else f", battery {link.battery[2]} % left"
        raise MavferryError(
            f"{s.where}: FAIL: sortie {s.number} ended on leg {leg} after "
            f"{len(reached)} of its {len(s.nodes)} visits (last vehicle text {said!r}{left})",
            exit_code=1,
        )
    t0 = reached[0][1]
    first_s = start + s.visit_done_s[0]
    mine = tuple(
        Visit(sc.index(mission.items[seq].node_id or ""), first_s + (t - t0)) for seq, t in reached
    )
    return SortieFlight(
        s.number, s.where, len(s.nodes), len(reached), s.energy_wh, used_wh,
        s.reserve_pct_left, first_s, start + s.touchdown_s, mine,
    )  # fmt: skip


def _swap(link: VehicleLink) -> None:
    """A fresh pack before a sortie: MAV_CMD_BATTERY_RESET to 100 % (SITL's swap); a vehicle
    that does not know the command keeps its battery (the energy read back then shows it)."""
    with contextlib.suppress(MavferryError):
        link.command(mavlink.MAV_CMD_BATTERY_RESET, 255, 100)


def _energy_used(link: VehicleLink, profile: VehicleProfile) -> float | None:
    """Energy of the sortie just flown, from a fresh BATTERY_STATUS (Wh)."""
    link.battery = None
    with contextlib.suppress(MavferryError):
        link.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS)
    deadline = time.monotonic() + 2.0
    while link.battery is None and time.monotonic() < deadline:
        link.pump(0.05)
    if link.battery is None:
        return None
    wh, mah, _ = link.battery
    return wh if math.isfinite(wh) else mah * profile.battery_v / 1000.0


def _ground_legs(specs: list[SortieSpec]) -> set[int]:
    """Visit indices k (over all the sorties) whose leg k → k+1 crosses a landing."""
    ends = np.cumsum([len(s.nodes) for s in specs]) - 1
    return {int(k) for k in ends}


def _legs(
    sc: Scenario, planned: list[Visit], flown: list[Visit], ground: set[int]
) -> tuple[Leg, ...]:
    """Mean planned and flown time of each node-to-node leg, the legs across a landing
    (``ground``: last visit → touchdown, the swap or charge, take-off → first visit) apart,
    their destination marked "(across the landing)"."""
    sums: dict[tuple[int, int, bool], list[float]] = {}
    for k in range(min(len(planned), len(flown)) - 1):
        key = (planned[k].node, planned[k + 1].node, k in ground)
        acc = sums.setdefault(key, [0.0, 0.0, 0.0])
        acc[0] += planned[k + 1].time_s - planned[k].time_s
        acc[1] += flown[k + 1].time_s - flown[k].time_s
        acc[2] += 1
    return tuple(
        Leg(sc.nodes[a].id, sc.nodes[b].id + (" (across the landing)" if g else ""), p / n, f / n)
        for (a, b, g), (p, f, n) in sums.items()
    )


__all__ = [
    "DEFAULT_PACK_MAH",
    "POWER_FIT_M_S",
    "BatteryChoice",
    "BatterySource",
    "PowerModelUse",
    "RunBattery",
    "SortieFiles",
    "SortieFlight",
    "SortieSpec",
    "SortiesFlown",
    "energy_summary",
    "fly_sorties",
    "planned_timeline",
    "power_model_use",
    "prepare_battery",
    "run_battery",
    "sortie_path",
    "specs_of_files",
    "specs_of_plan",
    "validate_sorties",
    "write_sortie_files",
]
