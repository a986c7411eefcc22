"""The mission compiler, the DO_JUMP interpreter and the planned timeline."""

from __future__ import annotations

import dataclasses
import math

import pytest

from mavferry.core.errors import MavferryError
from mavferry.core.route import Route, RouteError
from mavferry.dtn.metrics import analytic_ad
from mavferry.mission.compiler import (
    DEFAULT_LAPS,
    CompiledMission,
    MissionCompileError,
    best_rotation,
    compile_mission,
    laps_for_duration,
    mission_time_s,
    planned_visits,
)
from mavferry.mission.interpret import execute, nav_sequence, timeline
from mavferry.mission.items import DEFAULT_CLIMB_M_S, Mission, MissionItem, mavlink

M = mavlink


def cycle_flights(c: CompiledMission) -> list[list[int]]:
    """The NAV seqs flown, cut into blocks that start at the first cycle waypoint."""
    seqs = nav_sequence(c.mission)
    blocks: list[list[int]] = []
    for s in seqs:
        if s == c.first_wp_seq:
            blocks.append([])
        if blocks and c.first_wp_seq <= s <= c.last_wp_seq:
            blocks[-1].append(s)
    return blocks


def test_layout_network1(network1):
    c = compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=3)
    cmds = [it.command for it in c.mission.items]
    assert cmds == [
        M.MAV_CMD_NAV_WAYPOINT,
        M.MAV_CMD_NAV_TAKEOFF,
        M.MAV_CMD_DO_CHANGE_SPEED,
        *[M.MAV_CMD_NAV_WAYPOINT] * 6,
        M.MAV_CMD_DO_JUMP,
        M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    ]
    home, takeoff, speed = c.mission.items[:3]
    assert (home.lat_deg, home.lon_deg) == (network1.home_lat_deg, network1.home_lon_deg)
    assert takeoff.alt_m == 40.0 and takeoff.frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert speed.param1 == 1.0 and speed.param2 == 20.0
    assert (c.first_wp_seq, c.last_wp_seq, c.jump_seq) == (3, 8, 9)
    jump = c.mission.items[9]
    assert (jump.param1, jump.param2) == (3.0, 2.0)  # 2 jumps = 3 laps in all
    assert c.node_ids[3:9] == ("A", "B", "C", "D", "C", "B")
    for it in c.mission.items[3:9]:
        assert it.param1 == network1.uav.hover_s and it.param2 == 2.0
        assert it.frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT and it.alt_m == 40.0
    assert c.node_ids[:3] == (None, None, None)


@pytest.mark.parametrize("laps", [1, 2, 3, 7])
@pytest.mark.parametrize("route", ["A,B,C,D,C,B", "A,B,C,D", "B,A,C,A,D,A"])
def test_cycle_flown_exactly_k_times(network1, route, laps):
    c = compile_mission(network1, Route.parse(route), laps=laps)
    blocks = cycle_flights(c)
    full = list(range(c.first_wp_seq, c.last_wp_seq + 1))
    assert blocks == [full] * laps
    seqs = nav_sequence(c.mission)
    assert seqs[0] == 1 and c.mission.items[seqs[-1]].command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH
    assert (c.jump_seq is None) == (laps == 1)


def test_do_jump_semantics_by_hand():
    wp = MissionItem(M.MAV_CMD_NAV_WAYPOINT, lat_deg=1.0, lon_deg=1.0)

    def mission(target: float, repeat: float) -> Mission:
        jump = MissionItem(
            M.MAV_CMD_DO_JUMP, frame=M.MAV_FRAME_MISSION, param1=target, param2=repeat
        )
        rtl = MissionItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        return Mission((wp, wp, wp, jump, rtl))

    assert execute(mission(1, 0)) == [1, 2, 4]  # repeat 0: never jumps
    assert execute(mission(1, 1)) == [1, 2, 1, 2, 4]
    assert execute(mission(2, 3)) == [1, 2, 2, 2, 2, 4]  # 3 jumps: block flown 4 times
    assert execute(mission(0, 5)) == [1, 2]  # target home: invalid, the mission ends
    assert execute(mission(9, 5)) == [1, 2]  # target past the end: ends
    forever = execute(mission(1, -1), max_items=101)
    assert len(forever) == 101 and 4 not in forever


def test_rotation_shortest_approach(network1):
    far = dataclasses.replace(network1, home_lat_deg=41.3009, home_lon_deg=-7.7357)  # at D
    c = compile_mission(far, Route.parse("A,B,C,D,C,B"), laps=2)
    assert c.route == Route.parse("D,C,B,A,B,C")
    assert c.approach_m < 5.0
    assert c.mission.items[3].node_id == "D"
    # ties (A visited three times, home at A): the earliest rotation
    assert best_rotation(network1, Route.parse("B,A,C,A,D,A")) == Route.parse("A,C,A,D,A,B")
    # rotation keeps the analytic AD
    r = Route.parse("A,B,C,D,C,B")
    assert math.isclose(analytic_ad(far, c.route), analytic_ad(far, r), rel_tol=1e-12)
    assert compile_mission(far, r, laps=2, rotate=False).route == r


def test_planned_timeline_matches_closed_form(network1):
    sc = dataclasses.replace(network1, uav=dataclasses.replace(network1.uav, hover_s=5.0))
    sc = dataclasses.replace(sc, home_lat_deg=41.2995, home_lon_deg=-7.7500)
    r = Route.parse("A,B,C,D,C,B")
    c = compile_mission(sc, r, laps=4)
    visits = planned_visits(c)
    assert visits == c.planned_visits()
    assert len(visits) == 4 * len(r)
    assert [v.lap for v in visits] == [k for k in range(1, 5) for _ in range(len(r))]
    assert [v.node_id for v in visits] == list(c.route.nodes) * 4
    climb = sc.uav.altitude_m / DEFAULT_CLIMB_M_S
    assert math.isclose(visits[0].reached_s, climb + c.approach_m / sc.uav.speed_m_s)
    idx = c.route.validate(sc)
    for k, v in enumerate(visits):
        assert math.isclose(v.done_s - v.reached_s, 5.0)
        if k:
            leg = sc.leg_time_s[idx[(k - 1) % len(idx)], idx[k % len(idx)]]
            assert math.isclose(v.done_s - visits[k - 1].done_s, leg, rel_tol=1e-9)
    for a, b in zip(visits, visits[len(r) :], strict=False):
        assert math.isclose(b.done_s - a.done_s, c.lap_time_s, rel_tol=1e-9)
    back = sc.home_distance_m[idx[-1]] / sc.uav.speed_m_s
    assert math.isclose(c.total_time_s, visits[-1].done_s + back + climb, rel_tol=1e-12)
    assert math.isclose(c.total_time_s, mission_time_s(sc, c.route, 4), rel_tol=1e-12)


def test_end_land(network1):
    c = compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=2, end="land")
    last = c.mission.items[-1]
    assert last.command == M.MAV_CMD_NAV_LAND
    lw = c.mission.items[c.last_wp_seq]
    assert (last.lat_deg, last.lon_deg) == (lw.lat_deg, lw.lon_deg)
    visits = planned_visits(c)
    assert math.isclose(c.total_time_s, visits[-1].done_s + 40.0 / DEFAULT_CLIMB_M_S)
    assert math.isclose(c.total_time_s, mission_time_s(network1, c.route, 2, "land"))


@pytest.mark.parametrize("end", ["rtl", "land"])
def test_duration_fits_most_laps(network1, end):
    r = Route.parse("A,B,C,D,C,B")
    for duration in (200.0, 403.07, 900.0, 3600.0):
        c = compile_mission(network1, r, duration_s=duration, end=end)
        assert c.total_time_s <= duration + 1e-6
        more = compile_mission(network1, r, laps=c.laps + 1, end=end)
        assert more.total_time_s > duration
    with pytest.raises(MissionCompileError, match="too short for one lap"):
        laps_for_duration(network1, r, 50.0, "rtl")


def test_summary(network1):
    c = compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=3)
    s = c.summary()
    assert s["items"] == 11 and s["laps"] == 3 and s["jump_repeat"] == 2
    assert abs(s["analytic_ad_s"] - 96.2) < 0.05  # type: ignore[operator]
    assert math.isclose(s["lap_time_s"], s["lap_length_m"] / 20.0)  # type: ignore[operator]
    assert compile_mission(network1, Route.parse("A,B,C,D,C,B")).laps == DEFAULT_LAPS == 20


@pytest.mark.parametrize(
    ("kwargs", "err"),
    [
        ({"laps": 0}, MissionCompileError),
        ({"laps": 40000}, MissionCompileError),
        ({"laps": 2, "duration_s": 500.0}, MissionCompileError),
        ({"end": "loiter"}, MissionCompileError),
        ({"acceptance_radius_m": 0.0}, MissionCompileError),
    ],
)
def test_bad_requests(network1, kwargs, err):
    with pytest.raises(err):
        compile_mission(network1, Route.parse("A,B,C,D"), **kwargs)


def test_bad_route(network1):
    with pytest.raises(RouteError):
        compile_mission(network1, Route.parse("A,B,C"))
    with pytest.raises(MavferryError):
        compile_mission(network1, Route.parse("A,B,C,X,D"))


def test_timeline_uses_mission_speed(network1):
    c = compile_mission(network1, Route.parse("A,B,C,D"), laps=1)
    fast = timeline(c.mission, speed_m_s=1.0)  # DO_CHANGE_SPEED sets 20 m/s anyway
    assert math.isclose(fast.end_s, c.total_time_s)


def test_planned_visits_of_a_mission_file(network1, missions_dir):
    from pathlib import Path

    from mavferry.mission.compiler import label_nodes, planned_visits_for
    from mavferry.mission.formats import read_mission

    c = compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=3)
    golden = read_mission(Path(__file__).parent / "data" / "network1.waypoints")
    assert all(it.node_id is None for it in golden.items)
    assert [it.node_id for it in label_nodes(golden, network1).items] == list(c.node_ids)
    from_file = planned_visits_for(golden, network1)
    assert len(from_file) == 18
    for a, b in zip(from_file, planned_visits(c), strict=True):
        assert (a.lap, a.seq, a.node_id) == (b.lap, b.seq, b.node_id)
        assert math.isclose(a.done_s, b.done_s, rel_tol=1e-9, abs_tol=1e-9)


def test_planned_timeline_replays_like_the_route(network1):
    """The compiled mission's plan delivers the route's delay: same messages, same AD."""
    from mavferry.dtn.metrics import route_timeline
    from mavferry.dtn.timelines import Visit, compare_timelines
    from mavferry.mission.visits import as_timeline

    r = Route.parse("A,B,C,D,C,B")
    c = compile_mission(network1, r, laps=40)
    plan = as_timeline(planned_visits(c), network1)
    nodes, times = route_timeline(network1, c.route.validate(network1), 40)
    ideal = [Visit(n, t) for n, t in zip(nodes, times, strict=True)]
    assert [v.node for v in plan] == [v.node for v in ideal]
    cmp = compare_timelines(network1, ideal, plan, lap_visits=len(r), seed=7)
    assert cmp.relative_gap == pytest.approx(0.0, abs=1e-9)
    assert cmp.flown.ad_s == pytest.approx(analytic_ad(network1, r), rel=0.05)
