"""The ``compile`` job: a route into one mission file, or into sorties the pack can fly.

:func:`compile_one` and :func:`compile_sorties` check, compile and write, and return a
frozen result whose :meth:`to_json` is ``compile --json``; the CLI parses the flags,
calls one of them and prints the result. Notes and warnings reach the caller through
``note`` as they arise (a refusal that follows still comes after them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from mavferry.core.errors import MavferryError
from mavferry.core.io import check_new_file, dumps_json
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.mission.compiler import (
    DEFAULT_ACCEPTANCE_RADIUS_M,
    DEFAULT_LAPS,
    CompiledMission,
    compile_mission,
)
from mavferry.mission.fence import scenario_fence
from mavferry.mission.fleet import DEFAULT_SEPARATION_M, FleetVehicle, compile_fleet
from mavferry.mission.formats import write_fence, write_mission
from mavferry.mission.sorties import (
    EnergyError,
    SortiePlan,
    check_energy,
    mission_energy_wh,
    plan_sorties,
)
from mavferry.pipeline.report import cap_note, cap_warning
from mavferry.pipeline.sorties import SortieFiles, run_battery, write_sortie_files
from mavferry.planners.fleet import FleetPlan
from mavferry.timing.flight import FlightModel
from mavferry.timing.wind import check_legs, wind_note

Note = Callable[[str], None]


@dataclass(frozen=True)
class CompileOptions:
    """What ``compile`` was asked for, besides the scenario, the route and the model."""

    output: Path
    kind: str
    """The file format (:func:`mavferry.mission.formats.format_for` of the output)."""
    laps: int | None = None
    duration_s: float | None = None
    end: Literal["rtl", "land"] = "rtl"
    acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M
    fence: Path | None = None
    """Also write the scenario's zones as a fence file here."""
    force: bool = False


def energy_left_pct(capacity_wh: float | None, energy_wh: float) -> float | None:
    """Share of the whole pack left at landing (%), the reserve included; None without a pack.
    (Not "the reserve left": the reserve is the part of the pack the plan never uses.)"""
    return None if capacity_wh is None else 100.0 * (1.0 - energy_wh / capacity_wh)


def _start_notes(sc: Scenario, flight: FlightModel, note: Note) -> None:
    """The wind's note, and a refusal of a leg the wind makes unflyable."""
    check_legs(sc, flight.profile, flight.wind)
    if (line := wind_note(flight.wind, flight.kinematics)) is not None:
        note(line)


def _cap_note(sc: Scenario, flight: FlightModel, note: Note) -> None:
    """The speed cap's warning (or the ideal ferry's note), before anything is written."""
    p, kin = flight.profile, flight.kinematics
    if (line := cap_warning(sc, p, kin) or cap_note(sc, p, kin)) is not None:
        note(line)


@dataclass(frozen=True)
class CompileResult:
    """One mission compiled and written (``compile`` without ``--sorties``)."""

    scenario: Scenario
    output: Path
    kind: str
    compiled: CompiledMission
    flight: FlightModel
    energy_wh: float

    @property
    def usable_wh(self) -> float | None:
        """The pack's usable energy (None: no pack declared)."""
        return self.flight.profile.usable_wh

    @property
    def energy_left_pct(self) -> float | None:
        """The pack left at landing (%, reserve included)."""
        return energy_left_pct(self.flight.profile.capacity_wh, self.energy_wh)

    def to_json(self) -> dict[str, Any]:
        """``compile --json``."""
        cm, p = self.compiled, self.flight.profile
        return {
            "output": str(self.output),
            "format": self.kind,
            **cm.summary(),
            "kinematics": self.flight.kinematics,
            "wind": self.flight.wind.to_json(),
            "cruise_m_s": cm.cruise_m_s,
            "speed_cap_m_s": p.cap_m_s,
            "wpnav_radius_m": p.radius_m,
            "energy_wh": self.energy_wh,
            "usable_wh": self.usable_wh,
            "reserve_pct_left": self.energy_left_pct,
        }


def compile_one(
    sc: Scenario, route: Route, flight: FlightModel, opts: CompileOptions, note: Note
) -> CompileResult:
    """Compile ``route`` into ``opts.output`` (and the fence); refused (exit 2) when the pack
    declared cannot fly it with its reserve (``--sorties`` splits it)."""
    check_new_file(opts.output, opts.force)
    _check_fence(sc, opts)
    _start_notes(sc, flight, note)
    cm = compile_mission(
        sc, route, laps=opts.laps, duration_s=opts.duration_s, end=opts.end,
        acceptance_radius_m=opts.acceptance_radius_m, flight=flight,
    )  # fmt: skip
    energy_wh = mission_energy_wh(cm)
    check_energy(energy_wh, flight.profile, where=str(opts.output))
    _cap_note(sc, flight, note)
    write_mission(cm, opts.output, opts.kind, force=True)
    if opts.fence is not None:
        write_fence(scenario_fence(sc), opts.fence, force=True)
    hover = sc.uav.hover_s
    if hover != int(hover):
        note(
            f"note: ArduCopter keeps a waypoint hold in whole seconds: hover_s = {hover:g} "
            f"is flown as {int(hover)} s there (the plan and the stub use {hover:g} s)"
        )
    return CompileResult(sc, opts.output, opts.kind, cm, flight, energy_wh)


def _check_fence(sc: Scenario, opts: CompileOptions) -> None:
    if opts.fence is not None:
        if not scenario_fence(sc):
            raise MavferryError(f"--fence: scenario {sc.name!r} declares no zone nor area")
        check_new_file(opts.fence, opts.force)


@dataclass(frozen=True)
class SortiesResult:
    """``compile --sorties``: the plan and its files (one per distinct sortie)."""

    scenario: Scenario
    plan: SortiePlan
    files: SortieFiles
    kind: str
    laps: int
    flight: FlightModel

    def to_json(self) -> dict[str, Any]:
        """``compile --sorties --json``: ``sorties`` in flying order (a ``file`` repeats when
        a sortie flies the same file again), ``files`` the distinct files, ``order`` how
        many times to fly each, in order."""
        plan, p = self.plan, self.flight.profile
        return {
            "scenario": self.scenario.name,
            "format": self.kind,
            "route": list(plan.cycle.nodes),
            "laps": self.laps,
            "kinematics": self.flight.kinematics,
            "wind": self.flight.wind.to_json(),
            "energy_wh": plan.energy_wh,
            "capacity_wh": p.capacity_wh,
            "usable_wh": plan.usable_wh,
            "swap_s": None if plan.charge_w is not None else plan.swap_s,
            "charge_w": plan.charge_w,
            "base": plan.base,
            "sorties": [
                {
                    "file": str(path),
                    "laps": s.laps,
                    "visits": s.visits,
                    "first": s.compiled.mission.items[s.compiled.first_wp_seq].node_id,
                    "last": s.compiled.mission.items[s.compiled.last_wp_seq].node_id,
                    "energy_wh": s.energy_wh,
                    "reserve_pct_left": s.reserve_pct_left,
                    "flight_s": s.touchdown_s,
                }
                for s, path in zip(plan.sorties, self.files.flown, strict=True)
            ],
            "files": [str(f) for f in self.files.written],
            "removed": [str(f) for f in self.files.removed],
            "order": [
                {"file": str(f), "times": n, "sorties": [a, b]} for f, n, a, b in self.files.order
            ],
            "ad_with_swaps_s": plan.ad_s,
            "ad_without_swaps_s": plan.ad_without_swaps_s,
            "split": [
                {"label": c.label, "pattern": plan.describe(c), "ad_s": c.ad_s}
                for c in plan.choices
            ],
        }


def compile_sorties(
    sc: Scenario, route: Route, flight: FlightModel, opts: CompileOptions, note: Note
) -> SortiesResult:
    """``compile --sorties``: plan the sorties on the declared pack, refuse what exists,
    write one file per distinct sortie (``OUT-s01.EXT`` …)."""
    if opts.duration_s is not None or opts.end != "rtl":
        raise MavferryError("--sorties: give --laps (every sortie returns home: --end rtl)")
    _check_fence(sc, opts)
    _start_notes(sc, flight, note)
    if run_battery(flight.profile, "auto").source == "none":  # the one rule for the pack
        raise EnergyError(f"--sorties: {sc.source}: [vehicle] declares no battery_mah")
    laps = opts.laps or DEFAULT_LAPS
    plan = plan_sorties(
        sc, route, laps=laps, flight=flight, acceptance_radius_m=opts.acceptance_radius_m
    )
    _cap_note(sc, flight, note)
    files = write_sortie_files(
        plan, opts.output, (opts.output.suffix,), force=opts.force, kind=opts.kind
    )
    if opts.fence is not None:
        write_fence(scenario_fence(sc), opts.fence, force=True)
    return SortiesResult(sc, plan, files, opts.kind, laps, flight)


@dataclass(frozen=True)
class FleetCompileResult:
    """``compile --uavs K``: one mission per vehicle and the manifest beside them."""

    scenario: Scenario
    manifest: Path
    plan: FleetPlan
    vehicles: tuple[FleetVehicle, ...]
    missions: tuple[str, ...]
    """Each vehicle's mission file name (beside the manifest)."""
    ad_s: float
    """The fleet referee's AD of the plan."""
    kinematics: str
    separation_m: float

    def manifest_json(self) -> dict[str, Any]:
        """The manifest (:func:`mavferry.pipeline.fleet.load_fleet` reads it back)."""
        return {
            "scenario": self.scenario.name,
            **self.plan.to_json(),
            "ad_s": self.ad_s,
            "kinematics": self.kinematics,
            "separation_m": self.separation_m,
            "vehicles": [
                {
                    "vehicle": v.vehicle,
                    "sysid": v.sysid,
                    "mission": name,
                    "altitude_m": v.altitude_m,
                    "speed_m_s": v.speed_m_s,
                    "start_s": v.start_s,
                    "route": list(v.compiled.route.nodes),
                    "laps": v.compiled.laps,
                    "lap_time_s": v.compiled.lap_time_s,
                    "total_time_s": v.compiled.total_time_s,
                }
                for v, name in zip(self.vehicles, self.missions, strict=True)
            ],
        }

    def to_json(self) -> dict[str, Any]:
        """``compile --uavs K --json``: the manifest's path and the manifest."""
        return {"output": str(self.manifest), **self.manifest_json()}

    def write_manifest(self) -> dict[str, Any]:
        """Write :attr:`manifest` (the caller has checked it may be written); the document."""
        doc = self.manifest_json()
        self.manifest.write_text(dumps_json(doc, indent=2) + "\n")
        return doc


def compile_fleet_files(
    sc: Scenario,
    k: int,
    route_text: str | None,
    flight: FlightModel,
    opts: CompileOptions,
    note: Note,
    *,
    separation_m: float = DEFAULT_SEPARATION_M,
) -> FleetCompileResult:
    """``compile --uavs K -o NAME.<ext>``: NAME-1.<ext> … NAME-K.<ext> and the one manifest
    ``plan.json`` beside them (:func:`mavferry.pipeline.fleet.manifest_path`), and the
    scenario's fence with ``opts.fence``; a vehicle's mission the declared pack cannot fly
    with its reserve is refused (EnergyError, exit 2) before anything is written. The plan
    is ``route_text``'s (one route shared at even offsets, or K routes separated by ';') or,
    without it, the fleet strategy with the lowest AD. Nothing is overwritten without
    ``force``."""
    from mavferry.dtn.fleet import fleet_ad
    from mavferry.pipeline.fleet import manifest_path
    from mavferry.planners.fleet import best_or_given_plan

    out = opts.output
    stem = out.name[: -len(out.suffix)] if out.suffix else out.name
    names = tuple(f"{stem}-{f + 1}{out.suffix or '.' + opts.kind}" for f in range(k))
    manifest = manifest_path(out)
    for name in names:
        check_new_file(out.parent / name, opts.force)
    check_new_file(manifest, opts.force)
    _check_fence(sc, opts)
    plan = best_or_given_plan(sc, k, route_text, flight=flight)
    vehicles = compile_fleet(
        sc, plan, laps=opts.laps, duration_s=opts.duration_s, separation_m=separation_m,
        end=opts.end, acceptance_radius_m=opts.acceptance_radius_m, flight=flight,
    )  # fmt: skip
    for v, name in zip(vehicles, names, strict=True):  # a pack too small: nothing written
        check_energy(mission_energy_wh(v.compiled), flight.profile, where=str(out.parent / name),
                     hint=f"give fewer --laps, or run --uavs {k} to fly every vehicle's "
                     "sorties on the pack")  # fmt: skip
    for v, name in zip(vehicles, names, strict=True):
        write_mission(v.compiled, out.parent / name, opts.kind, force=True)
    if opts.fence is not None:
        write_fence(scenario_fence(sc), opts.fence, force=True)
    res = FleetCompileResult(
        sc, manifest, plan, vehicles, names, fleet_ad(sc, plan, flight=flight).ad_s,
        flight.kinematics, separation_m,
    )  # fmt: skip
    res.write_manifest()
    if flight.kinematics == "constant" and len(set(plan.routes)) > 1:
        note(
            "note: a hand-over plan under constant timing: its node-to-node laps ignore the "
            "waypoint radius, so in flight each route's lap is off by its own amount and the "
            "phase at the exchange nodes drifts (docs/fleet.md); --kinematics multicopter "
            "plans on the law the vehicle flies"
        )
    return res


__all__ = [
    "CompileOptions",
    "CompileResult",
    "FleetCompileResult",
    "SortiesResult",
    "compile_fleet_files",
    "compile_one",
    "compile_sorties",
    "energy_left_pct",
]
