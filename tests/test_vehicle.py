"""The stub's flight model: exact timing, DO_JUMP counts, RTL, arming rules, quirks."""

from __future__ import annotations

import pytest

from mavferry.core.geo import destination, distance_m
from mavferry.mission.items import Mission, MissionItem, mavlink, to_wire
from sitl_stub.clock import SimClock
from sitl_stub.vehicle import Vehicle

M = mavlink
HOME = (47.397742, 8.545594, 488.0)


def build(*middle: MissionItem) -> list:
    items = [MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, lat_deg=HOME[0],
                         lon_deg=HOME[1], alt_m=HOME[2]),
             MissionItem(M.MAV_CMD_NAV_TAKEOFF, alt_m=20.0), *middle]  # fmt: skip
    return to_wire(Mission(tuple(items)))


def wp(az: float, dist: float, hold: float = 0.0) -> MissionItem:
    lat, lon = destination(HOME[0], HOME[1], az, dist)
    return MissionItem(M.MAV_CMD_NAV_WAYPOINT, param1=hold, lat_deg=lat, lon_deg=lon, alt_m=20.0)


def fly(mission, **kw) -> tuple[Vehicle, list]:
    v = Vehicle(*HOME, speed_m_s=kw.pop("speed", 10.0), climb_m_s=2.0, radius_m=kw.pop("r", 0.5),
                **kw)  # fmt: skip
    v.mission = mission
    assert v.set_mode(M.COPTER_MODE_GUIDED) is None
    assert v.arm() is None
    assert v.set_mode(M.COPTER_MODE_AUTO) is None
    assert v.start_mission() is None
    events = v.take_events()
    events += v.advance_to(1e6)
    return v, events


def reached(events) -> list[tuple[int, float]]:
    return [(e.seq, e.t_s) for e in events if e.kind == "reached"]


def test_leg_times_are_distance_over_speed_plus_hold():
    speed = M.MAV_CMD_DO_CHANGE_SPEED
    mission = build(MissionItem(speed, M.MAV_FRAME_MISSION, param1=1, param2=8.0, param3=-1),
                    wp(0, 1000, hold=5), wp(90, 800, hold=3), MissionItem(M.MAV_CMD_NAV_LAND))  # fmt: skip
    v, events = fly(mission, r=0.5)
    times = dict(reached(events))
    assert 1 not in times  # TAKEOFF completes with DO_CHANGE_SPEED in one instant: only #2
    assert times[2] == pytest.approx(10.0)  # 20 m at 2 m/s
    pts = [destination(HOME[0], HOME[1], 0, 1000), destination(HOME[0], HOME[1], 90, 800)]
    assert times[3] - times[2] == pytest.approx(
        (1000 - 0.5) / 8 + 5, abs=5e-3
    )  # degE7 quantisation
    assert times[4] - times[3] == pytest.approx(
        (distance_m(*pts[0], *pts[1]) - 0.5) / 8 + 3, abs=5e-3
    )
    assert times[5] - times[4] == pytest.approx(10.0)  # LAND: 20 m at 2 m/s, reported at touchdown
    assert not v.armed
    assert [e.text for e in events if e.kind == "text"][-1] == "Mission complete"


@pytest.mark.parametrize("repeat", [0, 1, 3])
def test_do_jump_repeat_flies_section_repeat_plus_one_times(repeat):
    jump = MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, param1=2, param2=repeat)
    mission = build(wp(0, 100), wp(90, 100), jump, MissionItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    _, events = fly(mission)
    seqs = [s for s, _ in reached(events)]
    assert seqs.count(2) == repeat + 1 and seqs.count(3) == repeat + 1
    assert 4 not in seqs  # no MISSION_ITEM_REACHED for DO_JUMP
    assert seqs[-1] == 5  # RTL reported at touchdown


def test_do_jump_forever_keeps_flying():
    jump = MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, param1=2, param2=-1)
    mission = build(wp(0, 100), wp(90, 100), jump)
    v = Vehicle(*HOME, speed_m_s=10.0, climb_m_s=2.0)
    v.mission = mission
    v.set_mode(M.COPTER_MODE_GUIDED)
    v.arm()
    v.set_mode(M.COPTER_MODE_AUTO)
    v.start_mission()
    seqs = [s for s, _ in reached(v.advance_to(5000))]
    assert seqs.count(2) > 20 and v.running


def test_jump_loop_without_nav_stops_and_unknown_is_skipped():
    loop = MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, param1=3, param2=-1)
    unknown = MissionItem(M.MAV_CMD_DO_SET_SERVO, M.MAV_FRAME_MISSION, param1=9, param2=1500)
    mission = build(unknown, MissionItem(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION,
                                         param2=5.0), loop)  # fmt: skip
    v, events = fly(mission)
    texts = [e.text for e in events if e.kind == "text"]
    assert any("Skipping unsupported command 183" in t for t in texts)
    assert any("DO_JUMP loop" in t for t in texts)
    assert not v.running


def test_rtl_returns_home_and_disarms():
    mission = build(wp(45, 500), MissionItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    v, events = fly(mission, r=0.01)
    lat, lon, alt = v.position()
    assert distance_m(lat, lon, HOME[0], HOME[1]) < 0.02 and alt == pytest.approx(0.0)
    t = dict(reached(events))
    assert t[3] - t[2] == pytest.approx(500 / 10 + 20 / 2, abs=5e-3)
    assert not v.armed and events[-1].kind in ("disarmed", "text")


def test_arming_rules_and_home_overwritten():
    v = Vehicle(*HOME, speed_m_s=10, climb_m_s=2, prearm_s=40.0)
    assert "PreArm" in (v.arm() or "")
    v.advance_to(41.0)
    v.set_mode(M.COPTER_MODE_AUTO)
    assert "not armable" in (v.arm() or "")
    v.set_mode(M.COPTER_MODE_GUIDED)
    v.home = (0.0, 0.0, 0.0)
    assert v.arm() is None and v.home == (HOME[0], HOME[1], HOME[2])
    assert v.takeoff(10.0) is None
    v.advance_to(v.t + 2.0)
    assert "flying" in (v.disarm() or "")
    assert v.disarm(force=True) is None and not v.armed


def test_mission_start_needs_auto_and_armed():
    v = Vehicle(*HOME, speed_m_s=10, climb_m_s=2)
    v.mission = build(wp(0, 100))
    assert v.start_mission() is not None
    v.set_mode(M.COPTER_MODE_AUTO)
    assert v.start_mission() is not None


def test_clock_speedup_and_as_fast_as_possible():
    c = SimClock(10.0, 100.0)
    assert c.tick(101.0, busy=False) == pytest.approx(10.0)
    fast = SimClock(0.0, 0.0, chunk_s=2.0)
    assert fast.tick(0.001, busy=True) == pytest.approx(2.0)
    assert fast.tick(1.001, busy=False) == pytest.approx(3.0)  # idle: real time
    assert fast.tick(0.5, busy=False) == pytest.approx(3.0)  # never backwards


def test_auto_in_flight_resumes_keeping_jump_counters():
    jump = MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, param1=2, param2=1)
    v = Vehicle(*HOME, speed_m_s=10.0, climb_m_s=2.0)
    v.mission = build(wp(0, 100), wp(90, 100), jump, MissionItem(M.MAV_CMD_NAV_LAND))
    v.set_mode(M.COPTER_MODE_GUIDED)
    v.arm()
    v.set_mode(M.COPTER_MODE_AUTO)
    v.start_mission()
    first = reached(v.advance_to(40.0))  # takeoff, one lap and into the second
    assert v.jumps == {4: 1}
    v.set_mode(M.COPTER_MODE_LOITER)
    v.advance_to(60.0)
    v.set_mode(M.COPTER_MODE_AUTO)
    rest = reached(v.advance_to(1e5))
    seqs = [s for s, _ in first + rest]
    assert seqs.count(2) + seqs.count(3) <= 5 and seqs[-1] == 5 and not v.armed


def test_fractional_hold_is_truncated_and_param2_ignored_like_arducopter():
    item = MissionItem(M.MAV_CMD_NAV_WAYPOINT, param1=2.9, param2=50.0,
                       lat_deg=destination(HOME[0], HOME[1], 0, 200)[0], lon_deg=HOME[1],
                       alt_m=20.0)  # fmt: skip
    _, events = fly(build(item, MissionItem(M.MAV_CMD_NAV_LAND)), r=1.0)
    t = dict(reached(events))
    assert t[2] - t[1] == pytest.approx((200 - 1.0) / 10 + 2.0, abs=5e-3)
