"""Fly a fleet's missions and prove the delay the fleet delivers (``validate --uavs K``).

A fleet mission set is what ``compile --uavs K -o NAME.<ext>`` writes: ``NAME-1.<ext>``
… ``NAME-K.<ext>`` and the manifest ``NAME.fleet.json`` beside them (per vehicle:
mission file, system id, cruise altitude, start time on the fleet clock;
:mod:`mavferry.mission.fleet`).

Each vehicle flies its mission on its own autopilot: here a ``sitl-stub`` started
with the vehicle's system id. Vehicles do not interact (messages are exchanged
through the nodes' stores), so they are flown one after the other, each on its own
clock, and put on the fleet clock by aligning each vehicle's first reached cycle
waypoint with its planned time (start time + planned completion of its first
visit; the single-ferry validate aligns on the first visit the same way). The same
seeded messages are replayed, with hand-overs (earliest arrival,
:func:`mavferry.dtn.fleet.replay_fleet`), on the planned fleet timeline and on the
flown one, over the window where every vehicle is on its cycle and the plan
still delivers every message.

Verdict: PASS when every vehicle flew its mission and the fleet's flown AD is within
``tolerance`` of the planned AD; a vehicle that fails is reported by number, and
the others' flights are still flown and reported.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavferry.core.errors import MavferryError, read_user_text
from mavferry.core.scenario import Scenario
from mavferry.dtn.fleet import FleetSimResult, replay_fleet
from mavferry.link.driver import VehicleLink
from mavferry.link.stub import LocalStub
from mavferry.mission.fleet import vehicle_scenario
from mavferry.mission.formats import read_mission
from mavferry.mission.items import Mission
from mavferry.mission.visits import label_nodes, planned_visits_for
from mavferry.pipeline.validate import NODE_RADIUS_M, check_mission, fly

#: The manifest's suffix: ``NAME.fleet.json`` for missions ``NAME-<vehicle>.<ext>``.
MANIFEST_SUFFIX = ".fleet.json"


def manifest_path(output: Path) -> Path:
    """``dir/NAME.fleet.json`` for the ``-o dir/NAME.<ext>`` of ``compile --uavs``."""
    stem = output.name[: -len(output.suffix)] if output.suffix else output.name
    return output.with_name(stem + MANIFEST_SUFFIX)


@dataclass(frozen=True)
class FleetMissionSpec:
    """One vehicle of a mission set, as read from its ``NAME.fleet.json`` manifest."""

    vehicle: int
    sysid: int
    start_s: float
    mission: Mission
    where: str


def _sub_ids(mission: Mission, scenario: Scenario, radius_m: float) -> list[str]:
    labelled = label_nodes(mission, scenario, tol_m=radius_m)
    seen = {it.node_id for it in labelled.items if it.node_id is not None}
    return [n.id for n in scenario.nodes if n.id in seen]


def load_fleet(
    path: Path, scenario: Scenario, k: int, *, radius_m: float = NODE_RADIUS_M
) -> tuple[FleetMissionSpec, ...]:
    """Read a ``NAME.fleet.json`` manifest and its missions (file names beside it);
    MavferryError (exit 2) naming file and field for a missing or malformed manifest,
    K ≠ the vehicles listed, shared system ids, or missions that do not visit every node
    between them."""
    if not path.name.endswith(MANIFEST_SUFFIX):
        raise MavferryError(
            f"{path}: --uavs {k} takes the {MANIFEST_SUFFIX} manifest that compile --uavs wrote"
        )
    folder = path.parent
    text = read_user_text(path, "fleet manifest", MavferryError)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MavferryError(f"{path}: invalid JSON: {exc}") from None
    vehicles = data.get("vehicles") if isinstance(data, dict) else None
    if not isinstance(vehicles, list) or not all(isinstance(v, dict) for v in vehicles):
        raise MavferryError(f"{path}: vehicles is missing or not a list of objects")
    if len(vehicles) != k:
        raise MavferryError(f"{path}: vehicles lists {len(vehicles)} vehicles, --uavs is {k}")
    out: list[FleetMissionSpec] = []
    sysids: dict[int, int] = {}
    covered: set[str] = set()
    for p, v in enumerate(vehicles):
        where = f"{path}: vehicles[{p}]"
        sysid, start, name = v.get("sysid"), v.get("start_s"), v.get("mission")
        if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 255:
            raise MavferryError(f"{where}.sysid = {sysid!r} must be an integer in [1, 255]")
        if sysid in sysids:
            raise MavferryError(
                f"{where}.sysid = {sysid} is also vehicles[{sysids[sysid]}].sysid: "
                "each vehicle needs its own system id"
            )
        sysids[sysid] = p
        if (
            isinstance(start, bool)
            or not isinstance(start, int | float)
            or not math.isfinite(start)
            or start < 0
        ):
            raise MavferryError(f"{where}.start_s = {start!r} must be a number >= 0")
        if not isinstance(name, str) or not name or Path(name).name != name:
            raise MavferryError(
                f"{where}.mission = {name!r} must be a file name beside the manifest"
            )
        mission = read_mission(folder / name)
        covered.update(_sub_ids(mission, scenario, radius_m))
        out.append(FleetMissionSpec(p + 1, sysid, float(start), mission, str(folder / name)))
    missing = [n.id for n in scenario.nodes if n.id not in covered]
    if missing:
        raise MavferryError(
            f"{path}: the missions never visit {', '.join(missing)} of scenario {scenario.name!r}"
        )
    return tuple(out)


@dataclass(frozen=True)
class VehicleResult:
    """One vehicle's flight."""

    vehicle: int
    sysid: int
    route: tuple[str, ...]
    start_s: float
    planned_visits: int
    flown_visits: int
    planned_lap_s: float
    flown_lap_s: float
    error: str = ""
    """Why the flight failed ('' when it did not)."""

    @property
    def lap_gap(self) -> float:
        """(flown lap - planned lap) / planned lap."""
        return (self.flown_lap_s - self.planned_lap_s) / self.planned_lap_s


@dataclass(frozen=True)
class FleetValidation:
    """The fleet verdict and its figures."""

    scenario: str
    uavs: int
    planned: FleetSimResult
    flown: FleetSimResult
    window_s: tuple[float, float]
    tolerance: float
    vehicles: tuple[VehicleResult, ...]
    wall_s: float
    notes: tuple[str, ...] = field(default=())

    @property
    def gap(self) -> float:
        """(flown AD - planned AD) / planned AD (nan when a vehicle failed)."""
        return (self.flown.ad_s - self.planned.ad_s) / self.planned.ad_s

    @property
    def failed(self) -> list[int]:
        """Numbers of the vehicles whose flight failed."""
        return [v.vehicle for v in self.vehicles if v.error]

    @property
    def passed(self) -> bool:
        """Every vehicle flew and the fleet AD is within tolerance of the plan."""
        return not self.failed and abs(self.gap) <= self.tolerance

    @property
    def verdict(self) -> str:
        """PASS, or FAIL with the failed vehicles named."""
        if self.failed:
            return "FAIL (vehicle " + ", ".join(str(v) for v in self.failed) + " failed)"
        return "PASS" if self.passed else "FAIL"

    def to_json(self) -> dict[str, Any]:
        """The ``validate --uavs K --json`` document."""
        return {
            "scenario": self.scenario,
            "uavs": self.uavs,
            "planned_ad_s": self.planned.ad_s,
            "planned_ci95_s": self.planned.ci95_s,
            "flown_ad_s": self.flown.ad_s,
            "flown_ci95_s": self.flown.ci95_s,
            "flown_delivery_ratio": self.flown.delivery_ratio,
            "gap": self.gap,
            "tolerance": self.tolerance,
            "window_s": list(self.window_s),
            "vehicles": [
                {
                    "vehicle": v.vehicle,
                    "sysid": v.sysid,
                    "route": list(v.route),
                    "start_s": v.start_s,
                    "planned_visits": v.planned_visits,
                    "flown_visits": v.flown_visits,
                    "planned_lap_s": v.planned_lap_s,
                    "flown_lap_s": v.flown_lap_s,
                    "lap_gap": v.lap_gap,
                    "error": v.error,
                }
                for v in self.vehicles
            ],
            "failed": self.failed,
            "verdict": self.verdict,
            "wall_s": self.wall_s,
            "notes": list(self.notes),
        }


def _lap_s(times: list[float], lap_visits: int) -> float:
    if len(times) <= lap_visits:
        return math.nan
    laps = (len(times) - 1) // lap_visits
    return (times[laps * lap_visits] - times[0]) / laps


def validate_fleet(
    scenario: Scenario,
    specs: tuple[FleetMissionSpec, ...],
    *,
    speedup: float = 0.0,
    seed: int = 0,
    tolerance: float = 0.02,
    radius_m: float = NODE_RADIUS_M,
    connect_timeout_s: float = 15.0,
    idle_timeout_s: float = 15.0,
    wall_timeout_s: float = 900.0,
    stub_args: Mapping[int, tuple[str, ...]] | None = None,
) -> FleetValidation:
    """Fly every vehicle's mission on its own stub and compare the fleet AD (module docstring).

    ``stub_args[vehicle]`` are added to that vehicle's stub flags, last (they win)."""
    t_wall = time.monotonic()
    plan_f: list[int] = []
    plan_n: list[int] = []
    plan_t: list[float] = []
    fly_f: list[int] = []
    fly_n: list[int] = []
    fly_t: list[float] = []
    results: list[VehicleResult] = []
    laps_s: list[float] = []
    bounds: list[tuple[float, float]] = []
    for f, spec in enumerate(specs):
        sub = vehicle_scenario(scenario, _sub_ids(spec.mission, scenario, radius_m))
        labelled = check_mission(spec.mission, sub, where=spec.where, radius_m=radius_m)
        planned = planned_visits_for(labelled, sub, tol_m=radius_m)
        route = tuple(v.node_id for v in planned if v.lap == 1)
        p_times = [spec.start_s + v.done_s for v in planned]
        p_lap = _lap_s(p_times, len(route))
        laps_s.append(p_lap)
        bounds.append((p_times[0], p_times[-1]))
        for v, t in zip(planned, p_times, strict=True):
            plan_f.append(f)
            plan_n.append(scenario.index(v.node_id))
            plan_t.append(t)
        cycle_seqs = {v.seq for v in planned}
        node_of = {v.seq: scenario.index(v.node_id) for v in planned}
        error = ""
        reached: list[tuple[int, float]] = []
        try:
            with contextlib.ExitStack() as stack:
                stub = stack.enter_context(
                    LocalStub(
                        speedup=speedup,
                        home=(scenario.home_lat_deg, scenario.home_lon_deg, 0.0),
                        speed_m_s=scenario.uav.speed_m_s,
                        extra_args=(
                            "--sysid",
                            str(spec.sysid),
                            *(stub_args or {}).get(spec.vehicle, ()),
                        ),
                    )
                )
                link = stack.enter_context(VehicleLink.connect(stub.url, timeout=connect_timeout_s))
                if link.target[0] != spec.sysid:
                    raise MavferryError(
                        f"the autopilot answers as system {link.target[0]}, not {spec.sysid}"
                    )
                reached = fly(
                    link, labelled, cycle_seqs=cycle_seqs, max_visits=len(planned),
                    idle_timeout_s=idle_timeout_s, wall_timeout_s=wall_timeout_s,
                )  # fmt: skip
            if len(reached) < len(planned):
                error = f"reached {len(reached)} of {len(planned)} cycle waypoints"
        except MavferryError as exc:
            error = str(exc)
        f_times: list[float] = []
        if reached:
            shift = p_times[0] - reached[0][1]
            for seq, t in reached:
                fly_f.append(f)
                fly_n.append(node_of[seq])
                fly_t.append(t + shift)
                f_times.append(t + shift)
        results.append(
            VehicleResult(
                vehicle=spec.vehicle, sysid=spec.sysid, route=route, start_s=spec.start_s,
                planned_visits=len(planned), flown_visits=len(reached), planned_lap_s=p_lap,
                flown_lap_s=_lap_s(f_times, len(route)), error=error,
            )
        )  # fmt: skip
    start = max(b[0] for b in bounds)
    end = min(b[1] for b in bounds) - 2 * max(laps_s)
    if not end > start:
        raise MavferryError(
            "the missions overlap too little to compare the fleet (fly more laps: the window "
            f"where every vehicle is on its cycle is {min(b[1] for b in bounds) - start:.0f} s, "
            f"two longest laps are {2 * max(laps_s):.0f} s)"
        )

    def rep(f: list[int], n: list[int], t: list[float]) -> FleetSimResult:
        return replay_fleet(
            np.array(f, dtype=np.intp), np.array(n, dtype=np.intp), np.array(t),
            scenario.rate_matrix, start_s=start, end_s=end, rng=np.random.default_rng(seed),
        )  # fmt: skip

    planned_res = rep(plan_f, plan_n, plan_t)
    flown_res = rep(fly_f, fly_n, fly_t) if fly_t else FleetSimResult(math.nan, math.nan, 0, 0)
    notes = []
    if any(v.error for v in results):
        notes.append("the flown AD counts only what the vehicles that flew delivered")
    return FleetValidation(
        scenario=scenario.name, uavs=len(specs), planned=planned_res, flown=flown_res,
        window_s=(start, end), tolerance=tolerance, vehicles=tuple(results),
        wall_s=time.monotonic() - t_wall, notes=tuple(notes),
    )  # fmt: skip


__all__ = [
    "MANIFEST_SUFFIX",
    "FleetMissionSpec",
    "FleetValidation",
    "VehicleResult",
    "load_fleet",
    "manifest_path",
    "validate_fleet",
]
