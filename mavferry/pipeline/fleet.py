"""Fly a fleet's missions together and prove the delay the fleet delivers (``validate --uavs K``).

docs/fleet.md ("Flying a fleet") is the contract: the mission set and its manifest
``plan.json`` (:mod:`mavferry.mission.fleet`; an older mavferry's ``NAME.fleet.json`` is
still read); each vehicle on its own autopilot (a ``sitl-stub`` started here with its
system id, or ``connect[f-1]``), all connected before anything is uploaded (two with one
system id are bad input), then uploaded, verified, started and followed together until
each has finished or failed (a failure is kept, the others fly on).

**One clock.** K autopilots have K clocks that do not keep together (two SITL processes
at one ``--speedup`` each run as fast as their CPU share allows), so each vehicle's
reached times (its own ``time_boot_ms``) are put on the fleet clock by one shift: its
first reached cycle waypoint at its planned time. The planned and flown ADs are exact,
the fleet referee's closed form with hand-overs (:func:`mavferry.dtn.fleet.fleet_figures`)
over the window where every vehicle is on its cycle; the CIs and message counts come
from the same seeded messages replayed on both timelines. PASS when every vehicle flew
and the fleet's flown AD is within ``tolerance`` of the planned one.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from mavferry.core.errors import MavferryError, read_user_text
from mavferry.core.io import read_user_json
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics
from mavferry.dtn.fleet import FleetSimResult, fleet_figures, fleet_lower_bound_s
from mavferry.dtn.metrics import analytic_ad
from mavferry.link.driver import ItemReached, Position, VehicleLink, VehicleStatus
from mavferry.link.stub import LocalStub
from mavferry.mission.checks import check_airspace, check_flyable, check_track
from mavferry.mission.fence import scenario_fence
from mavferry.mission.fleet import vehicle_scenario
from mavferry.mission.formats import read_mission
from mavferry.mission.items import Mission, mavlink
from mavferry.mission.sorties import check_energy, items_energy_wh
from mavferry.mission.visits import PlannedVisit, label_nodes, planned_visits_for
from mavferry.pipeline.validate import (
    NODE_RADIUS_M,
    TIME_RATE_HZ,
    FlyOptions,
    VehicleFacts,
    check_mission,
    choose_kinematics,
    probe,
    still_holds,
)
from mavferry.planners.baselines import best_cycle
from mavferry.planners.compare import sim_laps_note
from mavferry.planners.fleet import FLEET_STRATEGIES, compare_fleet, fleet_row, plan_from_text
from mavferry.timing.flight import CONSTANT, FlightModel, flight_model
from mavferry.timing.search import best_cycle_under

#: The one manifest of a plan, whatever it flies: K missions of laps (``compile --uavs``,
#: ``run --uavs`` without a pack) or every vehicle's sorties (:mod:`mavferry.pipeline.plan`).
MANIFEST = "plan.json"
#: The manifest of a mission set written by an older mavferry (``NAME.fleet.json``): read.
MANIFEST_SUFFIX = ".fleet.json"


def manifest_path(output: Path) -> Path:
    """``dir/plan.json`` for the ``-o dir/NAME.<ext>`` of ``compile --uavs``."""
    return output.with_name(MANIFEST)


def _manifest_doc(path: Path) -> Any:
    """A manifest's JSON (None when the file is no manifest by name or cannot be read)."""
    if path.name != MANIFEST and not path.name.endswith(MANIFEST_SUFFIX):
        return None
    try:
        return json.loads(read_user_text(path, "fleet manifest", MavferryError))
    except (json.JSONDecodeError, MavferryError):
        return None


def plan_manifest_uavs(path: Path) -> int | None:
    """``validate --plan PATH``: None for a plan with sorties (it records a ``pack``:
    :func:`mavferry.pipeline.plan.load_plan` reads it), else the vehicles of a mission
    set's manifest. Read here, not guessed: MavferryError (exit 2), one line naming the
    file, for a missing or unreadable file, invalid JSON, or a file that is no plan manifest."""
    takes = f"--plan takes the {MANIFEST} that compile --uavs or run --uavs wrote"
    if path.name != MANIFEST and not path.name.endswith(MANIFEST_SUFFIX):
        raise MavferryError(f"{path}: not a plan manifest by name: {takes}")
    doc = read_user_json(path, "plan manifest")
    if isinstance(doc, dict) and "pack" in doc:
        return None
    vehicles = doc.get("vehicles") if isinstance(doc, dict) else None
    if not isinstance(vehicles, list) or not vehicles:
        raise MavferryError(f"{path}: vehicles is missing or empty, not a plan manifest: {takes}")
    return len(vehicles)


def is_sortie_plan(path: Path) -> bool:
    """``path`` is a ``plan.json`` of vehicles with sorties (it records a ``pack``):
    :func:`mavferry.pipeline.plan.load_plan` reads it."""
    doc = _manifest_doc(path)
    return isinstance(doc, dict) and "pack" in doc


@dataclass(frozen=True)
class FleetMissionSpec:
    """One vehicle of a mission set, as read from its ``plan.json`` manifest (or an older ``NAME.fleet.json``)."""

    vehicle: int
    sysid: int
    start_s: float
    mission: Mission
    where: str
    kinematics: Kinematics = "constant"
    """The manifest's timing model (what ``compile --uavs --kinematics`` planned with)."""


def _sub_ids(mission: Mission, scenario: Scenario, radius_m: float) -> list[str]:
    labelled = label_nodes(mission, scenario, tol_m=radius_m)
    seen = {it.node_id for it in labelled.items if it.node_id is not None}
    return [n.id for n in scenario.nodes if n.id in seen]


def manifest_uavs(path: Path) -> int | None:
    """The vehicles a mission-set manifest lists (``plan.json``, or an older
    ``NAME.fleet.json``: ``validate SCEN plan.json`` needs no ``--uavs``); None for a file of
    another name or a plan with sorties. A malformed manifest is left to :func:`load_fleet`,
    which names the field."""
    doc = _manifest_doc(path)
    if not isinstance(doc, dict) or "pack" in doc:
        return None
    vehicles = doc.get("vehicles")
    return len(vehicles) if isinstance(vehicles, list) and vehicles else None


def load_fleet(
    path: Path, scenario: Scenario, k: int, *, radius_m: float = NODE_RADIUS_M
) -> tuple[FleetMissionSpec, ...]:
    """Read a mission set's ``plan.json`` (or an older ``NAME.fleet.json``) and its missions (file names beside it);
    MavferryError (exit 2) naming file and field for a missing or malformed manifest,
    K ≠ the vehicles listed, shared system ids, or missions that do not visit every node
    between them."""
    if path.name != MANIFEST and not path.name.endswith(MANIFEST_SUFFIX):
        raise MavferryError(
            f"{path}: --uavs {k} takes the {MANIFEST} manifest that compile --uavs wrote (or "
            f"an older NAME{MANIFEST_SUFFIX})"
        )
    if is_sortie_plan(path):
        raise MavferryError(f"{path}: a plan with sorties (it records a pack): validate --plan")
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
    kin = data.get("kinematics", "constant")
    if kin not in ("constant", "multicopter"):
        raise MavferryError(f"{path}: kinematics = {kin!r} must be 'constant' or 'multicopter'")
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
        check_flyable(mission, where=str(folder / name))  # before anything interprets it
        covered.update(_sub_ids(mission, scenario, radius_m))
        out.append(
            FleetMissionSpec(
                p + 1, sysid, float(start), mission, str(folder / name), cast(Kinematics, kin)
            )
        )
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
    autopilot: str = ""
    kinematics: Kinematics = "constant"
    planned_ad_s: float = math.nan
    """Mean delay of the replayed messages this vehicle delivers on the planned timeline."""
    flown_ad_s: float = math.nan
    """… and on the flown one."""
    planned_delivered: int = 0
    flown_delivered: int = 0

    @property
    def lap_gap(self) -> float:
        """(flown lap - planned lap) / planned lap."""
        return (self.flown_lap_s - self.planned_lap_s) / self.planned_lap_s

    @property
    def gap(self) -> float:
        """(flown AD - planned AD) / planned AD of the messages this vehicle delivers."""
        return (self.flown_ad_s - self.planned_ad_s) / self.planned_ad_s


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
    kinematics: str = "constant"
    """The plan's timing model (two names joined by ',' if the vehicles' differ)."""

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
            "kinematics": self.kinematics,
            "planned_ad_s": self.planned.ad_s,
            "planned_ci95_s": self.planned.ci95_s,
            "flown_ad_s": self.flown.ad_s,
            "flown_ci95_s": self.flown.ci95_s,
            "flown_delivery_ratio": self.flown.delivery_ratio,
            "sim_messages": self.flown.messages,
            "sim_share": self.flown.share,
            "gap": self.gap,
            "tolerance": self.tolerance,
            "window_s": list(self.window_s),
            "vehicles": [
                asdict(v) | {"route": list(v.route), "lap_gap": v.lap_gap, "gap": v.gap}
                for v in self.vehicles
            ],
            "failed": self.failed,
            "verdict": self.verdict,
            "wall_s": self.wall_s,
            "notes": list(self.notes),
        }


class FleetTimeline:
    """Visits of K vehicles on one clock, gathered for the fleet's figures
    (:func:`mavferry.dtn.fleet.fleet_figures`): vehicle index, node index, time. The planned
    and the flown timelines of ``validate --uavs`` and ``validate --plan`` are two of these."""

    def __init__(self) -> None:
        self.vehicle: list[int] = []
        self.node: list[int] = []
        self.time_s: list[float] = []

    def add(self, vehicle: int, node: int, time_s: float) -> None:
        """One visit of vehicle ``vehicle`` (0-based) at node index ``node``."""
        self.vehicle.append(vehicle)
        self.node.append(node)
        self.time_s.append(time_s)

    def replay(
        self, scenario: Scenario, k: int, *, start_s: float, end_s: float, seed: int
    ) -> FleetSimResult:
        """The exact AD of ``[start_s, end_s)`` with hand-overs, the CI from its seeded
        (bounded) messages replayed; an empty timeline (nothing flown) delivers nothing
        (NaN ADs)."""
        if not self.time_s:
            return FleetSimResult(math.nan, math.nan, 0, 0, (math.nan,) * k, (0,) * k)
        return fleet_figures(
            (np.array(self.vehicle, dtype=np.intp), np.array(self.node, dtype=np.intp),
             np.array(self.time_s)), scenario.rate_matrix, start_s=start_s, end_s=end_s,
            rng=np.random.default_rng(seed), k=k,
        )  # fmt: skip


def _lap_s(times: list[float], lap_visits: int) -> float:
    if len(times) <= lap_visits:
        return math.nan
    laps = (len(times) - 1) // lap_visits
    return (times[laps * lap_visits] - times[0]) / laps


def split_connect(text: str, k: int) -> tuple[str, ...]:
    """``--connect URL1;URL2;…`` for K vehicles (';' as in ``--route``: a serial URL
    holds ',' already); MavferryError (exit 2) unless there are exactly K."""
    urls = tuple(u.strip() for u in text.split(";"))
    if len(urls) != k or not all(urls):
        raise MavferryError(
            f"--connect {text!r}: --uavs {k} needs {k} autopilots separated by ';' "
            f"(got {len([u for u in urls if u])})"
        )
    return urls


@dataclass
class _Flight:
    """One vehicle's state while the fleet flies (mutable bookkeeping, not a result)."""

    spec: FleetMissionSpec
    labelled: Mission
    sub: Scenario
    url: str = ""
    link: VehicleLink | None = None
    stub: LocalStub | None = None
    autopilot: str = ""
    flight: FlightModel = CONSTANT
    planned: list[PlannedVisit] = field(default_factory=list)
    reached: list[tuple[int, float]] = field(default_factory=list)
    error: str = ""
    done: bool = False
    armed_seen: bool = False
    last_heard: float = 0.0
    track: list[tuple[float, float, float]] = field(default_factory=list)
    """(time, lat, lon) of every GLOBAL_POSITION_INT (:func:`check_track`)."""

    def fail(self, why: str) -> None:
        if not self.error:
            self.error = why
        self.done = True


def _follow(
    flights: list[_Flight],
    fly: FlyOptions,
    *,
    on_visit: Callable[[int, str, int, float], None] | None,
) -> None:
    """Read every flying vehicle's link in turn until each has finished or failed (within
    ``fly``'s idle and wall timeouts)."""
    idle_timeout_s, wall_timeout_s = fly.idle_timeout_s, fly.wall_timeout_s
    started = time.monotonic()
    for fl in flights:
        fl.last_heard = started
    while True:
        active = [fl for fl in flights if not fl.done]
        if not active:
            return
        if time.monotonic() - started > wall_timeout_s:
            for fl in active:
                fl.fail(
                    f"the flight did not finish within {wall_timeout_s:g} s of wall time "
                    f"({len(fl.reached)} cycle waypoints reached)"
                )
            return
        for fl in active:
            assert fl.link is not None
            try:
                events = fl.link.poll(0.01)
            except MavferryError as exc:
                fl.fail(str(exc))
                continue
            now = time.monotonic()
            if events:
                fl.last_heard = now
            elif now - fl.last_heard > idle_timeout_s:
                fl.fail(f"the vehicle at {fl.url} went silent for {idle_timeout_s:g} s")
                continue
            _take(fl, events, on_visit)


def _take(
    fl: _Flight, events: list[Any], on_visit: Callable[[int, str, int, float], None] | None
) -> None:
    """Record one vehicle's events (the single-ferry ``fly`` loop's rules)."""
    assert fl.link is not None
    cycle = {v.seq for v in fl.planned}
    last_seq = len(fl.labelled) - 1
    for ev in events:
        if fl.done:
            return
        if isinstance(ev, ItemReached):
            if ev.seq in cycle:
                fl.reached.append((ev.seq, ev.time_s))
                if on_visit is not None:
                    node = fl.labelled.items[ev.seq].node_id or "?"
                    on_visit(fl.spec.vehicle, node, ev.seq, ev.time_s)
                if len(fl.reached) >= len(fl.planned):
                    with contextlib.suppress(MavferryError):
                        fl.link.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
                    fl.done = True
                    return
            if ev.seq == last_seq:
                fl.done = True
        elif isinstance(ev, Position):
            fl.track.append((ev.time_s, ev.lat_deg, ev.lon_deg))
        elif isinstance(ev, VehicleStatus):
            if ev.armed:
                fl.armed_seen = True
            elif fl.armed_seen:
                fl.done = True  # landed and disarmed (or crashed)


def validate_fleet(
    scenario: Scenario,
    specs: tuple[FleetMissionSpec, ...],
    fly: FlyOptions = FlyOptions(),
    *,
    stub_args: Mapping[int, tuple[str, ...]] | None = None,
    flight: FlightModel | None = None,
    on_visit: Callable[[int, str, int, float], None] | None = None,
    check_pack: bool = True,
) -> FleetValidation:
    """Fly every vehicle's mission together and compare the fleet AD (module docstring).

    ``flight``: the flight model of every vehicle; None: the scenario's ``[vehicle]`` under
    each manifest entry's kinematics (on stubs), or the timing law chosen from each vehicle
    (with ``connect``, :func:`choose_kinematics`).

    ``fly.connect``: one autopilot per vehicle (``URL1;URL2;…``), in manifest order (default: a
    stub each, started here with its system id and ``stub_args[vehicle]`` added last). Two
    autopilots answering with one system id: MavferryError (exit 2) before anything is
    uploaded. ``on_visit(vehicle, node, seq, vehicle time)`` for a progress display.

    ``check_pack``: as the single vehicle's
    :func:`mavferry.pipeline.validate.validate_mission`, a vehicle's mission
    its flight model's declared pack cannot fly with its reserve is refused (EnergyError,
    exit 2) before anything starts."""
    t_wall = time.monotonic()
    k, radius_m = len(specs), fly.radius_m
    connect = None if fly.connect is None else split_connect(fly.connect, k)
    base = flight.profile if flight is not None else scenario.vehicle
    kinematics = None if flight is None else flight.kinematics
    wind = scenario.wind if flight is None else flight.wind  # the caller's model: its wind
    flights: list[_Flight] = []
    for spec in specs:  # bad input before anything starts
        sub = vehicle_scenario(scenario, _sub_ids(spec.mission, scenario, radius_m))
        labelled = check_mission(spec.mission, sub, where=spec.where, radius_m=radius_m)
        check_airspace(labelled, scenario, where=spec.where)  # one line per crossing
        model = flight if flight is not None else flight_model(spec.kinematics, base, wind)
        if check_pack:  # a pack that cannot fly the whole mission: nothing starts
            check_energy(items_energy_wh(labelled, sub, model.profile), model.profile,
                         where=spec.where, hint="refused before take-off (run --uavs "
                         f"{k} flies every vehicle's sorties on the pack)")  # fmt: skip
        flights.append(_Flight(spec, labelled, sub, flight=model))
    notes: list[str] = []
    fence = scenario_fence(scenario)
    with contextlib.ExitStack() as stack:
        _connect_all(stack, scenario, flights, fly, connect, stub_args)
        _one_sysid_each(flights)
        # 3. identity, timing model (the vehicle's own parameters with connect), plan; upload
        for fl in flights:
            if not fl.done:
                notes += _prepare(
                    fl,
                    scenario,
                    fence,
                    read=None
                    if connect is None
                    else (flight_model(kinematics or "constant", base, wind), kinematics is None),
                    fly=fly,
                )
        # 4. arm and start every vehicle, back to back, then follow them together
        for fl in flights:
            if fl.done:
                continue
            assert fl.link is not None
            try:
                fl.link.arm_and_start()
            except MavferryError as exc:
                fl.fail(str(exc))
        # The held mission is checked at the end only: a download from one vehicle while the
        # others fly at full speed-up leaves their links unread, their UDP buffers overflow
        # and MISSION_ITEM_REACHED messages are lost (a vehicle then fails for visits it
        # flew). A mission replaced by another ground station is still there at the end.
        _follow(flights, fly, on_visit=on_visit)
        _still_hold(flights, "at the end of the flight")
        notes += _after_flight(scenario, flights, fence)
    return _compare(scenario, flights, fly, notes=notes, wall_s=time.monotonic() - t_wall)


def _connect_all(
    stack: contextlib.ExitStack[Any],
    scenario: Scenario,
    flights: list[_Flight],
    fly: FlyOptions,
    connect: Sequence[str] | None,
    stub_args: Mapping[int, tuple[str, ...]] | None,
) -> None:
    """Step 1 of :func:`validate_fleet`: every autopilot up (a stub each, with its system id,
    or ``connect[f]``) and connected; a vehicle that cannot be reached fails, the others fly."""
    for f, fl in enumerate(flights):
        try:
            if connect is None:
                stub = LocalStub(
                    speedup=fly.speedup, home=(scenario.home_lat_deg, scenario.home_lon_deg, 0.0),
                    speed_m_s=scenario.uav.speed_m_s, flight=fl.flight,
                    extra_args=("--sysid", str(fl.spec.sysid),
                                *(stub_args or {}).get(fl.spec.vehicle, ())),
                )  # fmt: skip
                stack.callback(stub.log_path.unlink, missing_ok=True)
                stack.callback(stub.stop)
                fl.stub = stub.start()
                fl.url, fl.autopilot = stub.url, "sitl-stub (started by validate)"
            else:
                fl.url = connect[f]
            fl.link = stack.enter_context(VehicleLink.connect(fl.url, timeout=fly.timeout_s))
        except MavferryError as exc:
            if exc.exit_code == 2:
                raise
            fl.fail(str(exc))


def _prepare(
    fl: _Flight,
    scenario: Scenario,
    fence: Any,
    *,
    read: tuple[FlightModel, bool] | None,
    fly: FlyOptions,
) -> list[str]:
    """Step 3 for one vehicle: its identity; with ``read`` (the model to start from, and
    whether its timing law is the vehicle's choice) its own parameters and model; its plan;
    the fence and mission uploaded and verified. A failure fails this vehicle only."""
    assert fl.link is not None
    notes: list[str] = []
    try:
        if fl.link.target[0] != fl.spec.sysid:
            raise MavferryError(
                f"the autopilot answers as system {fl.link.target[0]}, not {fl.spec.sysid}"
            )
        if read is not None:
            start, auto = read
            facts: VehicleFacts = probe(
                fl.link,
                start.profile,
                speed_m_s=scenario.uav.speed_m_s,
                read_params=fly.vehicle_params,
            )
            kin = choose_kinematics(None if auto else start.kinematics, facts)
            fl.flight = flight_model(kin, facts.profile, start.wind)
            fl.autopilot = f"{facts.description} at {fl.url}"
            notes += [f"vehicle {fl.spec.vehicle}: {n}" for n in facts.notes]
        fl.planned = planned_visits_for(fl.labelled, fl.sub, tol_m=fly.radius_m, flight=fl.flight)
        if fence:  # before the mission, as validate's fly (issue 24)
            fl.link.upload_fence(fence)
            fl.link.verify_fence(fence)
        fl.link.upload(fl.labelled)
        fl.link.verify(fl.labelled)
        fl.link.request_telemetry(4.0, time_rate_hz=TIME_RATE_HZ)
    except MavferryError as exc:
        fl.fail(str(exc))
    return notes


def _one_sysid_each(flights: list[_Flight]) -> None:
    """Step 2: two autopilots answering as one system are bad input (exit 2), before
    anything is uploaded."""
    seen: dict[int, _Flight] = {}
    for fl in flights:
        if fl.link is None:
            continue
        sysid = fl.link.target[0]
        if sysid in seen:
            other = seen[sysid]
            raise MavferryError(
                f"vehicles {other.spec.vehicle} ({other.url}) and {fl.spec.vehicle} "
                f"({fl.url}) answer as the same system {sysid}: each vehicle needs its own "
                "system id (SYSID_THISMAV, MAV_SYSID since ArduPilot 4.7)"
            )
        seen[sysid] = fl


def _after_flight(scenario: Scenario, flights: list[_Flight], fence: Any) -> list[str]:
    """After the flight: each track against the zones (a crossing fails its vehicle), and a
    stub that crashed voids its flight; the notes."""
    notes = []
    for fl in flights:
        if fl.link is None or fl.error or not (fence or scenario.geometry is not None):
            continue
        try:
            note = check_track(scenario, fl.track, fence, fl.link.fence_breach_count)
        except MavferryError as exc:
            fl.fail(str(exc))
        else:
            notes.append(f"vehicle {fl.spec.vehicle}: {note}")
    for fl in flights:
        crash = fl.stub.crash_report() if fl.stub is not None else None
        if crash is not None:
            fl.error = f"the flight is void: {crash}"
    return notes


def _still_hold(flights: list[_Flight], when: str) -> None:
    """Each vehicle still flying holds the mission verified before the start
    (:func:`~mavferry.pipeline.validate.still_holds`); one that does not fails."""
    for fl in flights:
        if fl.error or fl.link is None:  # failed already (a finished flight is done, not failed)
            continue
        try:
            still_holds(fl.link, fl.labelled, when)
        except MavferryError as exc:
            fl.fail(str(exc))


def _compare(
    scenario: Scenario, flights: list[_Flight], fly: FlyOptions, *, notes: list[str], wall_s: float
) -> FleetValidation:
    """Both fleet timelines, the replay and the per-vehicle figures."""
    k, seed = len(flights), fly.seed
    planned_tl, flown_tl = FleetTimeline(), FleetTimeline()
    rows = [
        _vehicle_row(scenario, f, fl, fly, (planned_tl, flown_tl), notes)
        for f, fl in enumerate(flights)
    ]
    laps_s = [row["planned_lap_s"] for row, _ in rows]
    bounds = [bound for _, bound in rows]
    start = max(b[0] for b in bounds)
    end = min(b[1] for b in bounds) - 2 * max(laps_s)
    if not end > start:
        raise MavferryError(
            "the missions overlap too little to compare the fleet (fly more laps: the window "
            f"where every vehicle is on its cycle is {min(b[1] for b in bounds) - start:.0f} s, "
            f"two longest laps are {2 * max(laps_s):.0f} s)"
        )

    planned_res = planned_tl.replay(scenario, k, start_s=start, end_s=end, seed=seed)
    flown_res = flown_tl.replay(scenario, k, start_s=start, end_s=end, seed=seed)
    vehicles = tuple(
        VehicleResult(
            **row,
            planned_ad_s=planned_res.ferry_ad_s[f],
            flown_ad_s=flown_res.ferry_ad_s[f],
            planned_delivered=planned_res.ferry_delivered[f],
            flown_delivered=flown_res.ferry_delivered[f],
        )
        for f, (row, _) in enumerate(rows)
    )
    if any(v.error for v in vehicles):
        notes.append("the flown AD counts only what the vehicles that flew delivered")
    routes = {tuple(v.route) for v in vehicles}
    if len(routes) > 1 and any(fl.flight.kinematics == "constant" for fl in flights):
        notes.append(
            "hand-over plan under constant timing: its node-to-node laps ignore the waypoint "
            "radius every vehicle completes at, so each route's flown lap is off by its own "
            "amount and the phase at the exchange nodes drifts; plan with --kinematics "
            "multicopter"
        )
    kins = ",".join(sorted({fl.flight.kinematics for fl in flights}))
    return FleetValidation(
        scenario=scenario.name, uavs=k, planned=planned_res, flown=flown_res,
        window_s=(start, end), tolerance=fly.tolerance, vehicles=vehicles, wall_s=wall_s,
        notes=tuple(notes), kinematics=kins,
    )  # fmt: skip


def _vehicle_row(
    scenario: Scenario,
    f: int,
    fl: _Flight,
    fly: FlyOptions,
    timelines: tuple[FleetTimeline, FleetTimeline],
    notes: list[str],
) -> tuple[dict[str, Any], tuple[float, float]]:
    """Vehicle ``f``'s planned and flown visits added to the fleet's (planned, flown)
    timelines, its flown visits put on the fleet clock (module docstring); its figures
    and the span of its planned visits."""
    spec, (planned_tl, flown_tl) = fl.spec, timelines
    planned = fl.planned or planned_visits_for(  # a vehicle that failed before planning
        fl.labelled, fl.sub, tol_m=fly.radius_m, flight=fl.flight
    )
    route = tuple(v.node_id for v in planned if v.lap == 1)
    p_times = [spec.start_s + v.done_s for v in planned]
    for v, t in zip(planned, p_times, strict=True):
        planned_tl.add(f, scenario.index(v.node_id), t)
    node_of = {v.seq: scenario.index(v.node_id) for v in planned}
    if not fl.error and len(fl.reached) < len(planned):
        fl.error = f"reached {len(fl.reached)} of {len(planned)} cycle waypoints"
    f_times: list[float] = []
    if fl.reached:
        shift = p_times[0] - fl.reached[0][1]
        for seq, t in fl.reached:
            flown_tl.add(f, node_of[seq], t + shift)
            f_times.append(t + shift)
    if fl.flight.kinematics != spec.kinematics:
        notes.append(
            f"vehicle {spec.vehicle}: flown and planned under {fl.flight.kinematics} timing, the "
            f"manifest's start times were compiled under {spec.kinematics}"
        )
    row = {
        "vehicle": spec.vehicle,
        "sysid": spec.sysid,
        "route": route,
        "start_s": spec.start_s,
        "planned_visits": len(planned),
        "flown_visits": len(fl.reached),
        "planned_lap_s": _lap_s(p_times, len(route)),
        "flown_lap_s": _lap_s(f_times, len(route)),
        "error": fl.error,
        "autopilot": fl.autopilot,
        "kinematics": fl.flight.kinematics,
    }
    return row, (p_times[0], p_times[-1])


@dataclass(frozen=True)
class FleetComparison:
    """``baselines --uavs K`` / ``evaluate --uavs K``: fleet plans scored by the fleet
    referee, against the K-ferry lower bound and the best single ferry."""

    scenario: str
    uavs: int
    kinematics: str
    lower_bound_s: float
    plans: tuple[dict[str, Any], ...]
    """One row per plan (``strategy``, ``routes``, ``offsets_s``, ``ad_s``, ``sim_laps``, …)."""
    sim_laps: int

    @property
    def note(self) -> str | None:
        """Said when a row was simulated over fewer than ``sim_laps`` laps (the budget)."""
        return sim_laps_note([r | {"name": r["strategy"]} for r in self.plans], self.sim_laps)

    def to_json(self) -> dict[str, Any]:
        """``--json``."""
        return {"scenario": self.scenario, "uavs": self.uavs, "kinematics": self.kinematics,
                "lower_bound_s": self.lower_bound_s, "plans": list(self.plans)}  # fmt: skip


def _comparison(
    scenario: Scenario, k: int, rows: list[dict[str, Any]], laps: int
) -> FleetComparison:
    kin = rows[0].get("kinematics", "constant") if rows else "constant"
    return FleetComparison(scenario.name, k, kin, fleet_lower_bound_s(scenario, k), tuple(rows),
                           laps)  # fmt: skip


def fleet_strategies(
    scenario: Scenario, k: int, *, seed: int, laps: int, flight: FlightModel | None = None
) -> FleetComparison:
    """Every fleet strategy for K ferries, side by side (scored under ``flight``)."""
    rows = compare_fleet(scenario, k, strategies=tuple(FLEET_STRATEGIES), seed=seed, laps=laps,
                         flight=flight)  # fmt: skip
    return _comparison(scenario, k, rows, laps)


def fleet_of_routes(
    scenario: Scenario,
    k: int,
    route_text: str,
    *,
    seed: int,
    laps: int,
    flight: FlightModel | None = None,
) -> FleetComparison:
    """One route shared by K ferries at even offsets, or K routes separated by ';'
    (offsets 0, hand-overs at shared nodes), under ``flight``; against the best single
    ferry under the same model (the best cycle, searched again under multicopter)."""
    plan = plan_from_text(scenario, k, route_text, flight=flight)
    best = best_cycle(scenario, seed=seed)
    if flight is None or flight.kinematics == "constant":
        single = analytic_ad(scenario, best)
    else:
        best = best_cycle_under(scenario, flight, starts=[best], seed=seed)
        single = flight.ad(scenario, best)
    row = fleet_row(scenario, plan, single_best_s=single, seed=seed, laps=laps, flight=flight)
    return _comparison(scenario, k, [row], laps)


__all__ = [
    "MANIFEST",
    "MANIFEST_SUFFIX",
    "FleetComparison",
    "FleetMissionSpec",
    "FleetTimeline",
    "FleetValidation",
    "VehicleResult",
    "fleet_of_routes",
    "fleet_strategies",
    "is_sortie_plan",
    "load_fleet",
    "manifest_path",
    "plan_manifest_uavs",
    "split_connect",
    "validate_fleet",
]
