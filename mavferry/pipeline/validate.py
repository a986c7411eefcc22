"""Validation: fly a mission on a MAVLink autopilot and prove the delay it delivers.

``validate_mission`` uploads a mission (to a ``sitl-stub`` it starts itself on a
free loopback port, or to any autopilot at ``connect``), verifies it by
download, arms, starts AUTO and follows the flight through MAVLink only:
MISSION_ITEM_REACHED stamped with the vehicle's own clock (``time_boot_ms``).
Each cycle waypoint reached is mapped back to its node. ArduCopter (and the
stub) sends MISSION_ITEM_REACHED when the item *completes*, i.e. at the end of
its hold, which is exactly when the referee's visit completes. The planned
timeline (from the mission items, :func:`mavferry.mission.visits.planned_visits_for`)
and the flown one are then scored exactly by the referee's closed form over their
visits, and the same seeded Poisson messages (a sample within
``limits.SIM_MESSAGE_BUDGET``, stated as ``sim_messages``/``sim_share``) are replayed on
both for the CI (:func:`mavferry.dtn.timelines.compare_timelines`).

The plan's timing model is ``kinematics`` (``constant`` by default, or
``multicopter`` with the scenario's ``[vehicle]`` profile, :mod:`mavferry.core.vehicle`);
a stub started here flies the same model.

Pointed at a vehicle (``connect``), validate first identifies it (HEARTBEAT,
AUTOPILOT_VERSION), reads its timing parameters (:data:`VEHICLE_PARAMS`, an
ArduPilot multirotor only) and plans with them: ``kinematics=None`` (the CLI's
default) then means ``multicopter`` on a multirotor, ``constant`` otherwise and
on the stub started here. Each parameter that differs from the scenario's
``[vehicle]`` is one note of the result.

Verdict: PASS when the flown AD is within ``tolerance`` (relative) of the planned
AD and the flight delivered as many of the compared messages as the plan (to
within one point of delivery ratio); FAIL otherwise.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from mavferry.core import geo
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics, VehicleProfile
from mavferry.core.wind import CALM, Wind
from mavferry.dtn.timelines import Visit, compare_timelines
from mavferry.link.driver import ItemReached, Position, StatusText, VehicleLink, VehicleStatus
from mavferry.link.normalise import is_multirotor
from mavferry.link.stub import LocalStub
from mavferry.mission.checks import (
    MAX_PLANNED_ITEMS,
    check_airspace,
    check_flight_size,
    check_flyable,
    check_lap,
    check_track,
)
from mavferry.mission.fence import scenario_fence
from mavferry.mission.items import Mission, MissionItem, mavlink
from mavferry.mission.sorties import check_energy, items_energy_wh
from mavferry.mission.visits import PlannedVisit, as_timeline, label_nodes, planned_visits_for
from mavferry.timing.flight import FlightModel, flight_model, flight_or_constant
from mavferry.timing.wind import check_legs

#: How far (m) a cycle waypoint may lie from its node by default.
NODE_RADIUS_M = 5.0

#: SYSTEM_TIME rate asked for (vehicle Hz): the resolution of MISSION_ITEM_REACHED times on
#: an autopilot that does not stamp its events (ArduPilot); the stub stamps each exactly.
TIME_RATE_HZ = 10.0

#: ArduCopter parameters read with ``connect``: name → (profile field, scale to SI units).
VEHICLE_PARAMS: dict[str, tuple[str, float]] = {
    "ANGLE_MAX": ("angle_max_deg", 0.01),  # cdeg
    "WPNAV_ACCEL": ("accel_m_s2", 0.01),  # cm/s²
    "WPNAV_JERK": ("jerk_m_s3", 1.0),  # m/s³
    "WPNAV_RADIUS": ("radius_m", 0.01),  # cm
    "WPNAV_SPEED_UP": ("climb_m_s", 0.01),  # cm/s
    "WPNAV_SPEED": ("", 0.01),  # cm/s: the speed before the mission's DO_CHANGE_SPEED
}


def profile_from_params(
    base: VehicleProfile, params: dict[str, float], *, speed_m_s: float
) -> tuple[VehicleProfile, list[str]]:
    """``base`` with the vehicle's parameters, and one line per parameter that differs from
    it (``speed_m_s``: the scenario's speed, which WPNAV_SPEED is compared with)."""
    changes: dict[str, float] = {}
    notes = []
    for name, (fld, scale) in VEHICLE_PARAMS.items():
        if name not in params or not math.isfinite(params[name]):
            continue
        value = params[name] * scale
        if not fld:
            if not math.isclose(value, speed_m_s, rel_tol=1e-6):
                notes.append(
                    f"vehicle {name} {params[name]:g} = {value:g} m/s, scenario speed_m_s "
                    f"{speed_m_s:g} (the mission's DO_CHANGE_SPEED sets the speed flown)"
                )
            continue
        if value <= 0:
            notes.append(
                f"vehicle {name} {params[name]:g} is not usable: kept {getattr(base, fld):g}"
            )
            continue
        if not math.isclose(value, getattr(base, fld), rel_tol=1e-6):
            notes.append(
                f"vehicle {name} {params[name]:g} → {fld} {value:g}, the scenario's [vehicle] "
                f"has {getattr(base, fld):g}: planned with the vehicle's"
            )
            changes[fld] = value
    if base.speed_cap_m_s is not None and "ANGLE_MAX" in params:
        notes.append(
            f"the scenario's [vehicle] speed_cap_m_s {base.speed_cap_m_s:g} overrides the cap "
            "from the vehicle's ANGLE_MAX"
        )
    return dataclasses.replace(base, **changes), notes


@dataclass(frozen=True)
class VehicleFacts:
    """What validate learnt about a vehicle before planning (see :func:`probe`)."""

    description: str
    multirotor: bool
    params: dict[str, float]
    profile: VehicleProfile
    notes: tuple[str, ...]


def probe(
    link: VehicleLink, base: VehicleProfile, *, speed_m_s: float, read_params: bool = True
) -> VehicleFacts:
    """Identify the vehicle and, for an ArduPilot multirotor, read :data:`VEHICLE_PARAMS`."""
    link.identify()
    params: dict[str, float] = {}
    notes: list[str] = []
    profile = base
    if read_params and link.kind == "ardupilot-copter":
        params = link.read_params(tuple(VEHICLE_PARAMS))
        profile, notes = profile_from_params(base, params, speed_m_s=speed_m_s)
    elif read_params:
        notes.append(f"{link.describe()}: no known timing parameters, planned with [vehicle]")
    return VehicleFacts(
        link.describe(), is_multirotor(link.vehicle_type), params, profile, tuple(notes)
    )


def probe_url(
    url: str, base: VehicleProfile, *, speed_m_s: float, timeout_s: float = 15.0
) -> VehicleFacts:
    """:func:`probe` on a fresh connection to ``url`` (``run`` plans with it before flying)."""
    with VehicleLink.connect(url, timeout=timeout_s) as link:
        return probe(link, base, speed_m_s=speed_m_s)


def choose_kinematics(kinematics: Kinematics | None, facts: VehicleFacts | None) -> Kinematics:
    """The plan's model: as given, else ``multicopter`` for a multirotor vehicle, else constant."""
    if kinematics is not None:
        return kinematics
    return "multicopter" if facts is not None and facts.multirotor else "constant"


@dataclass(frozen=True)
class Leg:
    """One leg of the cycle: planned vs flown time between visit completions (mean over laps)."""

    node_from: str
    node_to: str
    planned_s: float
    flown_s: float

    @property
    def error(self) -> float:
        """(flown - planned) / planned."""
        return (self.flown_s - self.planned_s) / self.planned_s if self.planned_s else math.nan


@dataclass(frozen=True)
class FlyOptions:
    """How ``validate`` flies, whatever it flies (one mission, sortie files, a fleet, a
    plan): where, how fast, the replay's seed and the verdict's tolerance."""

    connect: str | None = None
    """An autopilot's URL (a fleet: ``URL1;URL2;…``); None: stubs started here."""
    speedup: float = 0.0
    seed: int = 0
    tolerance: float = 0.02
    radius_m: float = NODE_RADIUS_M
    """A waypoint this close to a node visits it."""
    timeout_s: float = 15.0
    """The autopilot's heartbeat wait."""
    idle_timeout_s: float = 15.0
    """The longest silence of a vehicle in flight."""
    wall_timeout_s: float = 900.0
    """The longest wall time of one flight (a stuck stub or autopilot ends it, named)."""
    stub_args: tuple[str, ...] = ()
    """Extra flags of a stub started here (they come last and win)."""
    laps: int | None = None
    """Fly the first ``laps`` laps only (``--fly-laps``); None: the whole mission."""
    auto_kinematics: bool = False
    """With ``connect``: the timing law chosen from the vehicle (:func:`choose_kinematics`)."""
    vehicle_params: bool = True
    """With ``connect``: the vehicle's own parameters replace its profile's (:func:`probe`)."""


@dataclass(frozen=True)
class ValidationResult:
    """Everything ``mavferry validate`` reports (``to_json`` for ``--json``)."""

    scenario: str
    route: tuple[str, ...]
    autopilot: str
    laps_planned: int
    laps_flown: int
    flown_ad_s: float
    flown_ci95_s: float
    planned_ad_s: float
    analytic_ad_s: float
    delivery_ratio: float
    """Messages generated during the flight and delivered before it ended."""
    compared_delivery_planned: float
    compared_delivery_flown: float
    tolerance: float
    legs: tuple[Leg, ...]
    flight_s: float
    """Vehicle time from the first to the last cycle visit."""
    wall_s: float
    notes: tuple[str, ...] = field(default=())
    kinematics: Kinematics = "constant"
    """The timing model of the plan."""
    sim_messages: int = 0
    """Messages of the sampled replay of the flown window (the CI's; the ADs are exact)."""
    sim_share: float = 1.0
    """Share of the traffic that replay simulated (< 1: thinned to the message budget)."""
    wind: Wind = CALM
    """The wind the plan was made for (issue 23)."""

    @property
    def gap(self) -> float:
        """(flown AD - planned AD) / planned AD."""
        return (self.flown_ad_s - self.planned_ad_s) / self.planned_ad_s

    @property
    def passed(self) -> bool:
        """The verdict (see the module docstring)."""
        return abs(self.gap) <= self.tolerance and (
            self.compared_delivery_flown >= self.compared_delivery_planned - 0.01
        )

    @property
    def verdict(self) -> str:
        """ "PASS" or "FAIL"."""
        return "PASS" if self.passed else "FAIL"

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dictionary with the documented keys."""
        out = asdict(self)
        out["route"] = list(self.route)
        out["legs"] = [
            {
                "from": leg.node_from,
                "to": leg.node_to,
                "planned_s": leg.planned_s,
                "flown_s": leg.flown_s,
            }
            for leg in self.legs
        ]
        out["notes"] = list(self.notes)
        out["wind"] = self.wind.to_json()
        out.update(gap=self.gap, verdict=self.verdict)
        return out


def check_mission(
    mission: Mission, scenario: Scenario, *, where: str, radius_m: float = NODE_RADIUS_M
) -> Mission:
    """Label each NAV_WAYPOINT with its node; MavferryError (exit 2) when the mission does
    not fit the scenario: a waypoint far from every node, or a node never visited."""
    labelled = label_nodes(mission, scenario, tol_m=radius_m)
    for seq, item in enumerate(labelled.items):
        if seq == 0 or item.command != mavlink.MAV_CMD_NAV_WAYPOINT or item.node_id is not None:
            continue
        if scenario.geometry is not None:
            continue  # a turn point around a no-fly zone: its legs are checked (check_airspace)
        d, near = min(
            (geo.distance_m(item.lat_deg, item.lon_deg, n.lat_deg, n.lon_deg), n.id)
            for n in scenario.nodes
        )
        raise MavferryError(
            f"{where}: item {seq} (NAV_WAYPOINT at {item.lat_deg:.7f}, {item.lon_deg:.7f}) is "
            f"{d:.0f} m from the nearest node {near} of scenario {scenario.name!r} "
            f"(more than {radius_m:g} m)"
        )
    visited = {it.node_id for it in labelled.items}
    missing = [n.id for n in scenario.nodes if n.id not in visited]
    if missing:
        raise MavferryError(
            f"{where}: the mission never visits {', '.join(missing)} of scenario {scenario.name!r}"
        )
    return labelled


def _legs(
    scenario: Scenario, planned: list[Visit], flown: list[Visit], lap_visits: int
) -> tuple[Leg, ...]:
    """Mean planned and flown time of each leg of the cycle (by position in the lap)."""
    out = []
    for k in range(lap_visits):
        p = [
            planned[i + 1].time_s - planned[i].time_s
            for i in range(k, len(planned) - 1, lap_visits)
        ]
        f = [flown[i + 1].time_s - flown[i].time_s for i in range(k, len(flown) - 1, lap_visits)]
        if not p or not f:
            continue
        a, b = scenario.nodes[planned[k].node].id, scenario.nodes[planned[k + 1].node].id
        out.append(Leg(a, b, sum(p) / len(p), sum(f) / len(f)))
    return tuple(out)


def fly_mission(
    link: VehicleLink,
    mission: Mission,
    opts: FlyOptions,
    *,
    cycle_seqs: set[int],
    max_visits: int | None,
    on_visit: Callable[[int, float], None] | None = None,
    fence: tuple[MissionItem, ...] = (),
    track: list[tuple[float, float, float]] | None = None,
) -> list[tuple[int, float]]:
    """Upload, verify, arm, start AUTO and record (seq, vehicle time) of each cycle waypoint
    reached, until the last item is reached, the vehicle disarms, or ``max_visits`` (within
    ``opts``' idle and wall timeouts). ``fence`` items are uploaded and verified first (mission_type FENCE, issue 24);
    ``track`` collects (time, lat, lon) of every GLOBAL_POSITION_INT."""
    if fence:
        link.upload_fence(fence)
        link.verify_fence(fence)
    link.upload(mission)
    link.verify(mission)
    link.request_telemetry(4.0, time_rate_hz=TIME_RATE_HZ)
    link.arm_and_start()
    still_holds(link, mission, "after the start")
    last_seq = len(mission) - 1
    reached: list[tuple[int, float]] = []
    started = time.monotonic()
    armed_seen = False
    for ev in link.events(idle_timeout_s=opts.idle_timeout_s):
        _check_ground(ev, armed_seen, time.monotonic() - started, opts.idle_timeout_s, reached)
        if isinstance(ev, ItemReached):
            if ev.seq in cycle_seqs:
                reached.append((ev.seq, ev.time_s))
                if on_visit is not None:
                    on_visit(ev.seq, ev.time_s)
                if max_visits is not None and len(reached) >= max_visits:
                    with contextlib.suppress(MavferryError):
                        link.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
                    break
            if ev.seq == last_seq:
                break
        elif isinstance(ev, Position) and track is not None:
            track.append((ev.time_s, ev.lat_deg, ev.lon_deg))
        elif isinstance(ev, VehicleStatus):
            if ev.armed:
                armed_seen = True
            elif armed_seen:
                break  # landed and disarmed
        if time.monotonic() - started > opts.wall_timeout_s:
            raise MavferryError(
                f"the flight did not finish within {opts.wall_timeout_s:g} s of wall time "
                f"({len(reached)} cycle waypoints reached)",
                exit_code=1,
            )
    still_holds(link, mission, "at the end of the flight")
    return reached


def still_holds(link: VehicleLink, mission: Mission, when: str) -> None:
    """MavferryError (exit 1) when the vehicle no longer holds ``mission``, the one verified
    before the start: another ground station uploaded one in between, and the flight is not
    the one planned. Checked by downloading it (:meth:`VehicleLink.verify`): MAVLink's plan
    ids (MISSION_ACK ``opaque_id``, MISSION_CURRENT ``mission_id``) would say it in one
    message, but neither pymavlink 2.4's ardupilotmega dialect nor ArduCopter 4.7's
    MISSION_CURRENT carries them (docs/autopilot.md)."""
    try:
        link.verify(mission)
    except MavferryError as exc:
        if not str(exc).startswith("verify failed"):
            raise
        raise MavferryError(
            f"{when}, the vehicle no longer holds the mission that was verified (another "
            f"ground station uploaded one?): {str(exc).removeprefix('verify failed ')}; the "
            "flight is void",
            exit_code=1,
        ) from None


def _check_ground(
    ev: object, armed_seen: bool, since_start_s: float, grace_s: float, reached: list[Any]
) -> None:
    """MavferryError (exit 1) for a flight that ended on the ground without saying so: the
    vehicle reported an emergency (ArduCopter's ``Crash: Disarming`` is
    MAV_SEVERITY_EMERGENCY), or no heartbeat showed it armed within ``grace_s`` of the
    start (it disarmed at once: ArduCopter disarms a quad that does not take off)."""
    if isinstance(ev, StatusText) and ev.severity <= mavlink.MAV_SEVERITY_ALERT:
        raise MavferryError(
            f"the vehicle reported {ev.text!r} (severity {ev.severity}) after "
            f"{len(reached)} cycle waypoints: the flight is void",
            exit_code=1,
        )
    if not armed_seen and since_start_s > grace_s:
        raise MavferryError(
            f"the vehicle did not show armed within {grace_s:g} s of the mission start "
            "(disarmed on the ground: a crash, a failsafe or a refused take-off)",
            exit_code=1,
        )


def _plan(
    labelled: Mission,
    scenario: Scenario,
    *,
    where: str,
    radius_m: float,
    flight: FlightModel,
    laps: int | None,
    expect_route: Route | None,
) -> tuple[list[PlannedVisit], Route, int]:
    """The planned visits (the first ``laps`` laps), the lap's route and the laps planned;
    MavferryError (exit 2) for a lap or a flight validate cannot use."""
    planned = planned_visits_for(
        labelled, scenario, tol_m=radius_m, flight=flight, max_items=MAX_PLANNED_ITEMS
    )
    route = check_lap(planned, scenario, where=where, expect=expect_route)
    laps_planned = max(v.lap for v in planned)
    if laps is not None:
        if laps < 1:
            raise MavferryError(f"--fly-laps {laps} must be >= 1")
        if laps > laps_planned:
            raise MavferryError(
                f"{where}: --fly-laps {laps} but the mission flies {laps_planned} laps"
            )
        planned = [v for v in planned if v.lap <= laps]
        laps_planned = laps
    check_flight_size(labelled, planned, where=where, laps=laps)
    if laps_planned < 3:
        raise MavferryError(
            f"{where}: the mission flies {laps_planned} lap(s); validate needs >= 3"
        )
    return planned, route, laps_planned


def _preflight(
    scenario: Scenario,
    mission: Mission,
    fly: FlyOptions,
    model: FlightModel,
    where: str,
    expect_route: Route | None,
    check_pack: bool,
) -> Mission:
    """The checks of :func:`validate_mission` before anything is sent to a vehicle; the
    mission with its nodes labelled."""
    base = model.profile
    check_legs(scenario, base, model.wind)  # a wind the vehicle cannot fly: refused first
    labelled = check_mission(mission, scenario, where=where, radius_m=fly.radius_m)
    check_flyable(labelled, where=where, laps=fly.laps)
    if check_pack and fly.laps is None:  # a pack that cannot fly the whole mission: nothing sent
        check_energy(items_energy_wh(labelled, scenario, base), base, where=where,
                     hint="refused before take-off (compile --sorties splits it)")  # fmt: skip
    check_airspace(labelled, scenario, where=where)  # issue 24: one line per crossing
    # the lap, its route and the flight's size are checked before anything is sent to a vehicle
    _plan(labelled, scenario, where=where, radius_m=fly.radius_m, flight=model, laps=fly.laps,
          expect_route=expect_route)  # fmt: skip
    return labelled


def _link(
    stack: contextlib.ExitStack[Any],
    scenario: Scenario,
    fly: FlyOptions,
    model: FlightModel,
    notes: list[str],
) -> tuple[VehicleLink, FlightModel, str]:
    """The link to the vehicle (a stub started here flying ``model``, or ``fly.connect``),
    the model to plan with (the vehicle's own, with ``connect``) and the autopilot's
    description; the vehicle's notes go to ``notes``."""
    if fly.connect is None:
        home = (scenario.home_lat_deg, scenario.home_lon_deg, 0.0)
        stub = stack.enter_context(
            LocalStub(speedup=fly.speedup, home=home, speed_m_s=scenario.uav.speed_m_s,
                      extra_args=fly.stub_args, flight=model)
        )  # fmt: skip
        link = stack.enter_context(VehicleLink.connect(stub.url, timeout=fly.timeout_s))
        return link, model, "sitl-stub (started by validate)"
    link = stack.enter_context(VehicleLink.connect(fly.connect, timeout=fly.timeout_s))
    facts = probe(
        link, model.profile, speed_m_s=scenario.uav.speed_m_s, read_params=fly.vehicle_params
    )
    kin = choose_kinematics(None if fly.auto_kinematics else model.kinematics, facts)
    model = flight_model(kin, facts.profile, model.wind)
    # the vehicle's own ANGLE_MAX may lower its cap: refused again before anything flies
    check_legs(scenario, model.profile, model.wind)
    notes += facts.notes
    return link, model, f"{facts.description} at {fly.connect}"


def validate_mission(
    scenario: Scenario,
    mission: Mission,
    fly: FlyOptions = FlyOptions(),
    *,
    where: str = "<mission>",
    on_visit: Callable[[str, int, float], None] | None = None,
    flight: FlightModel | None = None,
    expect_route: Route | None = None,
    check_pack: bool = True,
) -> ValidationResult:
    """Fly ``mission`` and compare the flown AD with the planned one (module docstring).

    Before anything flies, the mission's lap must visit every node (and be ``expect_route``
    up to rotation, when given), the flight must be one validate finishes and, with
    ``check_pack`` and the whole mission flown, the profile's declared pack must fly it
    with its reserve (EnergyError, exit 2; ``run --battery none``: ``check_pack=False``).
    ``flight``: the plan's model (default: constant, the scenario's ``[vehicle]``), flown
    by a stub started here; with ``fly.connect`` the vehicle's own parameters may replace
    it (``fly.vehicle_params``, ``fly.auto_kinematics``)."""
    t_wall = time.monotonic()
    model = flight_or_constant(scenario, flight)
    labelled = _preflight(scenario, mission, fly, model, where, expect_route, check_pack)

    def visit_cb(seq: int, t: float) -> None:
        if on_visit is not None:
            on_visit(labelled.items[seq].node_id or "?", seq, t)

    notes: list[str] = []
    with contextlib.ExitStack() as stack:
        link, model, autopilot = _link(stack, scenario, fly, model, notes)
        planned, route, laps_planned = _plan(
            labelled, scenario, where=where, radius_m=fly.radius_m,
            flight=model, laps=fly.laps, expect_route=expect_route,
        )  # fmt: skip
        lap_visits = len(route)
        cycle_seqs = {v.seq for v in planned}
        node_of = {seq: scenario.index(labelled.items[seq].node_id or "") for seq in cycle_seqs}
        fence = scenario_fence(scenario)
        track: list[tuple[float, float, float]] = []
        reached = fly_mission(
            link, labelled, fly, cycle_seqs=cycle_seqs, max_visits=len(planned),
            on_visit=visit_cb, fence=fence, track=track,
        )  # fmt: skip
        if fence or scenario.geometry is not None:
            notes.append(check_track(scenario, track, fence, link.fence_breach_count))
    if len(reached) < 2 * lap_visits:
        raise MavferryError(
            f"the vehicle reached only {len(reached)} cycle waypoints (expected {len(planned)})",
            exit_code=1,
        )
    flown = [Visit(node_of[seq], t) for seq, t in reached]
    plan_tl = as_timeline(planned, scenario)
    cmp = compare_timelines(scenario, plan_tl, flown, lap_visits=lap_visits, seed=fly.seed)
    if [v.node for v in flown] != [v.node for v in plan_tl[: len(flown)]]:
        notes.append("the vehicle visited the nodes in another order than planned")
    return ValidationResult(
        scenario=scenario.name,
        route=route.nodes,
        autopilot=autopilot,
        laps_planned=laps_planned,
        laps_flown=len(reached) // lap_visits,
        flown_ad_s=cmp.flown.ad_s,
        flown_ci95_s=cmp.flown.ci95_s,
        planned_ad_s=cmp.planned.ad_s,
        analytic_ad_s=model.ad(scenario, route),
        delivery_ratio=cmp.flown_flight.delivery_ratio,
        compared_delivery_planned=cmp.planned.delivery_ratio,
        compared_delivery_flown=cmp.flown.delivery_ratio,
        tolerance=fly.tolerance,
        legs=_legs(scenario, plan_tl, flown, lap_visits),
        kinematics=model.kinematics,
        wind=model.wind,
        flight_s=flown[-1].time_s - flown[0].time_s,
        wall_s=time.monotonic() - t_wall,
        notes=tuple(notes),
        sim_messages=cmp.sim_messages,
        sim_share=cmp.sim_share,
    )
