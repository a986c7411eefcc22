"""``mavferry fly``: drive a vehicle online, choosing the next node at every node (issue 18).

The vehicle flies one leg at a time as a **one-item mission rewrite**: at each node the
controller picks the next node on the believed state, the ground uploads the mission
``[home, DO_CHANGE_SPEED, NAV_WAYPOINT(next node)]`` and sends MAV_CMD_MISSION_START; the
MISSION_ITEM_REACHED of the waypoint, in the vehicle's clock, is the visit. Why not GUIDED
``SET_POSITION_TARGET_GLOBAL_INT``: ArduCopter reports no arrival in GUIDED (the ground
would have to judge it from positions, at the telemetry rate), whereas AUTO reports the
waypoint's completion exactly as the compiled missions and ``validate`` use it, with the
same WPNAV behaviour; the mission protocol (``VehicleLink.upload``) is already proven
against the stub and MAVProxy. The cost is one upload per leg (three round trips), which a
vehicle hovers through; under ``sitl-stub --speedup 0`` it costs no vehicle time.

Start: the mission ``[home, NAV_TAKEOFF, DO_CHANGE_SPEED, NAV_WAYPOINT(first node)]``; the
traffic clock starts (t = 0) when the first node is reached. The traffic is simulated
alongside (:class:`mavferry.dtn.online.OnlineSim`, the same seed as ``simulate``): each
arrival is a visit at the vehicle's time. After ``duration_s`` the vehicle is sent home
(RTL). A lost link (no telemetry for ``idle_timeout_s``) or a refused command ends the
flight: RTL is tried and the error names what failed.

The report holds the flown figures and the simulator's prediction for the same seed
and controller, flown on the plan's leg times from a stop to a stop (each leg is its own
mission) under ``kinematics`` (constant d/v, or the multicopter leg law: what a real
ArduCopter needs, docs/adaptive.md); ``error`` is flown AD / predicted − 1.
The flight has no drain: ``undelivered`` counts the messages still waiting or aboard when
it ends (the AD counts the delivered ones generated after the warm-up, as ``simulate``).
``overhead_s`` is the mean flown leg minus the planned one: the hover of each upload.
"""

from __future__ import annotations

import contextlib
import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavferry.core.errors import MavferryError
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics
from mavferry.dtn.online import (
    Controller,
    Knowledge,
    OnlineResult,
    OnlineSim,
    run,
    stop_to_stop_legs,
)
from mavferry.link.driver import VehicleLink
from mavferry.link.stub import LocalStub
from mavferry.link.telemetry import ItemReached, VehicleStatus
from mavferry.mission.items import Mission, MissionItem, mavlink
from mavferry.pipeline.simulate import check_volume, make_controller
from mavferry.pipeline.validate import FlyOptions
from mavferry.planners.online import oracle_cycle
from mavferry.timing.flight import scenario_flight


@dataclass(frozen=True)
class FlyReport:
    """An online flight and what the simulator predicted for it."""

    scenario: str
    controller: str
    knowledge: str
    kinematics: str
    seed: int
    duration_s: float
    autopilot: str
    legs: int
    flown: OnlineResult
    predicted: OnlineResult
    wall_s: float
    leg_s: tuple[tuple[float, ...], ...]
    """The plan's leg times (stop to stop, under the flight's kinematics)."""

    @property
    def overhead_s(self) -> float:
        """Mean flown leg minus planned leg (s): the hover while the ground decides and uploads
        (0 when no leg was flown)."""
        t = self.flown.visit_times_s
        nodes = self.flown.visit_nodes
        extra = [t[k + 1] - t[k] - self.leg_s[nodes[k]][nodes[k + 1]]
                 for k in range(len(t) - 1) if nodes[k] != nodes[k + 1]]  # fmt: skip
        return sum(extra) / len(extra) if extra else 0.0

    @property
    def error(self) -> float:
        """Flown AD / predicted AD − 1."""
        return self.flown.ad_s / self.predicted.ad_s - 1.0

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` document."""
        f, p = self.flown, self.predicted
        return {
            "scenario": self.scenario, "controller": self.controller, "knowledge": self.knowledge,
            "kinematics": self.kinematics, "seed": self.seed, "duration_s": self.duration_s,
            "autopilot": self.autopilot,
            "legs": self.legs, "ad_s": f.ad_s, "ad_ci95_s": f.ad_ci95_s,
            "delivery_ratio": f.delivery_ratio, "undelivered": f.lost, "predicted_ad_s": p.ad_s,
            "predicted_ad_ci95_s": p.ad_ci95_s, "error": self.error,
            "overhead_s_per_leg": self.overhead_s, "wall_s": self.wall_s,
            "decide_ms_mean": f.decide_ms_mean, "decide_ms_max": f.decide_ms_max,
        }  # fmt: skip


def _waypoint(scenario: Scenario, node: int, hold_s: float | None = None) -> MissionItem:
    n = scenario.nodes[node]
    hold = scenario.uav.hover_s if hold_s is None else hold_s
    return MissionItem(
        mavlink.MAV_CMD_NAV_WAYPOINT, param1=hold, lat_deg=n.lat_deg,
        lon_deg=n.lon_deg, alt_m=scenario.uav.altitude_m, node_id=n.id,
    )  # fmt: skip


def _leg_mission(
    scenario: Scenario, node: int, *, takeoff: bool, hold_s: float | None = None
) -> Mission:
    """[home, (NAV_TAKEOFF,) DO_CHANGE_SPEED, NAV_WAYPOINT(node)]; ``hold_s`` replaces the
    scenario's hover (a wait: a waypoint at the node the vehicle is over, held)."""
    home = MissionItem(
        mavlink.MAV_CMD_NAV_WAYPOINT, frame=mavlink.MAV_FRAME_GLOBAL,
        lat_deg=scenario.home_lat_deg, lon_deg=scenario.home_lon_deg,
    )  # fmt: skip
    items = [home]
    if takeoff:
        items.append(
            MissionItem(
                mavlink.MAV_CMD_NAV_TAKEOFF,
                lat_deg=scenario.home_lat_deg,
                lon_deg=scenario.home_lon_deg,
                alt_m=scenario.uav.altitude_m,
            )
        )
    items.append(
        MissionItem(
            mavlink.MAV_CMD_DO_CHANGE_SPEED,
            frame=mavlink.MAV_FRAME_MISSION,
            param1=1.0,
            param2=scenario.uav.speed_m_s,
            param3=-1.0,
        )
    )
    items.append(_waypoint(scenario, node, hold_s))
    return Mission(tuple(items))


class _Watch:
    """Arrivals from the telemetry; a disarm after the vehicle was seen armed ends the flight."""

    def __init__(self, link: VehicleLink, idle_timeout_s: float, deadline: float) -> None:
        self.link, self.idle_timeout_s, self.deadline = link, idle_timeout_s, deadline
        self.armed_seen = False

    def arrival(self, seq: int) -> float:
        """Vehicle time of MISSION_ITEM_REACHED ``seq`` (MavferryError if it disarms or is
        silent)."""
        for ev in self.link.events(idle_timeout_s=self.idle_timeout_s):
            if isinstance(ev, ItemReached) and ev.seq == seq:
                return ev.time_s
            if isinstance(ev, VehicleStatus):
                if ev.armed:
                    self.armed_seen = True
                elif self.armed_seen:
                    raise MavferryError("the vehicle disarmed in flight", exit_code=1)
            if time.monotonic() > self.deadline:
                raise MavferryError("the flight ran past its wall-clock limit", exit_code=1)
        raise MavferryError("telemetry ended", exit_code=1)  # pragma: no cover (events() raises)


def fly_online(
    scenario: Scenario,
    controller: str,
    knowledge: Knowledge,
    fly: FlyOptions = FlyOptions(),
    *,
    duration_s: float,
    model_dir: Path | None = None,
    on_visit: Callable[[str, float], None] | None = None,
    kinematics: Kinematics = "constant",
) -> FlyReport:
    """Fly ``controller`` online on a vehicle (module docstring); a stub when ``fly.connect``
    is None (``fly``: also the seed, the speed-up and the timeouts).

    ``kinematics``: the timing model of the prediction (and of a stub started here): every
    leg flown from a stop to a stop (:func:`mavferry.dtn.online.stop_to_stop_legs`)."""
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise MavferryError(f"--duration-s {duration_s}: must be > 0")
    if scenario.geometry is not None:
        raise MavferryError(
            f"fly: scenario {scenario.name!r} declares no-fly zones or an operating area; the "
            "online ferry flies straight legs and does not route around them yet (compile and "
            "validate do: docs/airspace.md)"
        )
    check_volume(scenario, duration_s, 0.0)
    t_wall, seed = time.monotonic(), fly.seed
    flight = scenario_flight(scenario, kinematics)
    legs_s = stop_to_stop_legs(scenario, flight)
    oracle = oracle_cycle(scenario, legs_s)  # planned on the legs flown
    ctl, _ = make_controller(
        scenario, controller, knowledge, seed=seed, oracle=oracle, model_dir=model_dir
    )
    twin = copy.deepcopy(ctl)  # the same (trained) controller for the prediction
    predicted = run(
        OnlineSim(scenario, horizon_s=duration_s, knowledge=knowledge, seed=seed, drain_s=0.0,
                  leg_time_s=legs_s),
        twin,
    )  # fmt: skip
    sim = OnlineSim(scenario, horizon_s=duration_s, knowledge=knowledge, seed=seed, drain_s=0.0,
                    leg_time_s=legs_s)  # fmt: skip
    decide_s: list[float] = []
    with contextlib.ExitStack() as stack:
        if fly.connect is None:
            home = (scenario.home_lat_deg, scenario.home_lon_deg, 0.0)
            stub = stack.enter_context(
                LocalStub(speedup=fly.speedup, home=home, speed_m_s=scenario.uav.speed_m_s,
                          flight=flight)
            )  # fmt: skip
            url, autopilot = stub.url, "sitl-stub (started by fly)"
        else:
            url, autopilot = fly.connect, fly.connect
        link = stack.enter_context(VehicleLink.connect(url, timeout=fly.timeout_s))
        try:
            watch = _Watch(link, fly.idle_timeout_s, t_wall + fly.wall_timeout_s)
            legs = _fly_legs(watch, scenario, sim, ctl, decide_s, on_visit)
            link.set_mode("RTL")
        except (MavferryError, OSError) as exc:
            with contextlib.suppress(MavferryError, OSError):
                link.set_mode("RTL")
            raise MavferryError(
                f"online flight ended at traffic time {sim.t:.0f} s after {sim.decisions} "
                f"legs: {exc} (RTL sent)",
                exit_code=1,
            ) from None
    flown = sim.result(ctl.name, decide_s)
    return FlyReport(
        scenario=scenario.name, controller=controller, knowledge=knowledge.mode,
        kinematics=kinematics, seed=seed,
        duration_s=duration_s, autopilot=autopilot, legs=legs, flown=flown, predicted=predicted,
        wall_s=time.monotonic() - t_wall,
        leg_s=tuple(tuple(float(x) for x in row) for row in legs_s),
    )  # fmt: skip


def _fly_legs(
    watch: _Watch,
    scenario: Scenario,
    sim: OnlineSim,
    ctl: Controller,
    decide_s: list[float],
    on_visit: Callable[[str, float], None] | None,
) -> int:
    """Take off to the first node, then one leg mission per decision until the traffic's
    horizon; the legs flown (the decision times go to ``decide_s``)."""
    link = watch.link
    first = _leg_mission(scenario, sim.pos, takeoff=True)
    link.upload(first)
    link.request_telemetry(4.0)
    link.arm_and_start()
    t_prev = watch.arrival(len(first) - 1)
    if on_visit is not None:
        on_visit(scenario.ids[sim.pos], 0.0)
    ctl.reset(sim)
    legs = 0
    while not sim.done:
        b = sim.belief()
        t0 = time.perf_counter()
        k = ctl.decide(b)
        decide_s.append(time.perf_counter() - t0)
        wait = k == sim.pos
        # a wait is flown too: a waypoint at the node the vehicle is over, held for the wait
        # in whole seconds (ArduCopter's hold), so the traffic is replayed on the time the
        # vehicle really spent there
        mission = _leg_mission(
            scenario, k, takeoff=False, hold_s=math.ceil(sim.wait_s) if wait else None
        )
        link.upload(mission)
        link.command(mavlink.MAV_CMD_MISSION_START, 0, 0)
        t_arr = watch.arrival(len(mission) - 1)
        sim.step(k, duration_s=max(0.0, t_arr - t_prev))
        t_prev = max(t_arr, t_prev)
        if wait:
            continue
        legs += 1
        if on_visit is not None:
            on_visit(scenario.ids[k], sim.t)
    return legs


__all__ = ["FlyReport", "fly_online"]
