"""The stub's battery (issue 16): its own energy integration checks the plan's, and
ArduPilot's monitor: BATT_LOW_MAH failsafe → RTL, no re-arm until MAV_CMD_BATTERY_RESET,
an empty pack ends in a crash."""

from __future__ import annotations

import dataclasses

import pytest

from mavferry.core.route import Route
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.compiler import compile_sortie
from mavferry.mission.interpret import timeline
from mavferry.mission.items import mavlink as M
from mavferry.mission.items import to_wire
from mavferry.timing.flight import MulticopterFlight, scenario_flight
from sitl_stub.autopilot import Autopilot
from sitl_stub.clock import SimClock
from sitl_stub.vehicle import Vehicle


def _fly(sc, mission, kinematics, *, until_s=2000.0, stop_at=(), battery_mah=None, ap_params=()):
    v = Vehicle(
        sc.home_lat_deg, sc.home_lon_deg, 0.0, speed_m_s=sc.uav.speed_m_s, climb_m_s=2.5,
        kinematics=kinematics, profile=sc.vehicle,
    )  # fmt: skip
    sent: list = []
    ap = Autopilot(v, SimClock(0.0, 0.0), sent.append)
    if battery_mah is not None:
        v.battery.pack_mah = v.battery.capacity_mah = battery_mah
    for name, value in ap_params:
        ap._apply_param(name, value)
    v.mission = to_wire(mission)
    assert v.set_mode(M.COPTER_MODE_GUIDED) is None and v.arm() is None
    assert v.set_mode(M.COPTER_MODE_AUTO) is None and v.start_mission() is None
    events = v.take_events()
    at: dict[float, float] = {}
    t = 0.0
    for stop in sorted(stop_at):  # the battery at the planned instants
        events += v.advance_to(stop)
        at[stop] = v.battery.consumed_wh
        t = stop
    while t < until_s and (v.armed or t == 0.0):
        t += 5.0
        events += v.advance_to(t)
    return v, ap, events, at, sent


def test_stub_energy_per_leg_within_2_percent_of_the_plan(network1):
    """Issue target: energy per leg from the plan within 2 % of what the stub reports (the
    stub integrates the instantaneous speed, ramps included: measured +0.3 to +0.6 %)."""
    sc = dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=10000))
    cm = compile_sortie(
        sc, Route.parse("A,B,C,D,C,B"), 9, flight=scenario_flight(sc, "multicopter")
    )
    plan = timeline(cm.mission, speed_m_s=sc.uav.speed_m_s, flight=MulticopterFlight(sc.vehicle))
    cum, points = 0.0, []
    for ev in plan.events:
        cum += ev.energy_wh
        if ev.command == M.MAV_CMD_NAV_WAYPOINT:
            points.append((ev.done_s + 1e-6, cum))
    v, _, events, at, _ = _fly(sc, cm.mission, "multicopter", stop_at=[t for t, _ in points])
    assert not v.armed and any(e.kind == "disarmed" for e in events)
    prev_s = prev_p = 0.0
    for t, planned in points:
        flown = at[t]
        assert planned - prev_p == pytest.approx(flown - prev_s, rel=0.02), t
        prev_s, prev_p = flown, planned
    assert v.battery.consumed_wh == pytest.approx(plan.energy_wh, rel=0.01)


def test_low_battery_failsafe_rtl_then_no_arm_until_reset(network1):
    sc = dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=5000))
    cm = compile_sortie(
        sc, Route.parse("A,B,C,D,C,B"), 30, flight=scenario_flight(sc, "multicopter")
    )
    # BATT_LOW_MAH is a *remaining* threshold: 3000 of 5000 fires at 2000 mAh used
    params = [("BATT_LOW_MAH", 3000.0), ("BATT_FS_LOW_ACT", 2.0)]
    v, ap, events, _, sent = _fly(sc, cm.mission, "multicopter", battery_mah=5000,
                                  ap_params=params)  # fmt: skip
    texts = [e.text for e in events if e.kind == "text"]
    assert "Battery Failsafe" in texts
    fired = next(e.t_s for e in events if e.text == "Battery Failsafe")
    low = next(t for t in texts if t.startswith("Battery 1 is low"))
    used = int(low.split("used ")[1].split(" mAh")[0])
    assert 2000 <= used <= 2010  # fired within one 1 s piece of crossing 2000 mAh used
    reached = [e.seq for e in events if e.kind == "reached" and e.t_s < fired]
    assert len(reached) < 30  # cut mid-mission: RTL, landed, disarmed
    assert not v.armed and v.position()[2] == pytest.approx(0.0, abs=0.01)
    assert "Land complete" in texts and v.mode == M.COPTER_MODE_RTL
    v.set_mode(M.COPTER_MODE_GUIDED)
    assert "Battery" in (v.arm() or "")  # re-arming refused until the battery is reset
    ap._command(M.MAV_CMD_BATTERY_RESET, (255, 100, 0, 0, 0, 0, 0), (255, 190))
    assert v.battery.consumed_mah == 0 and v.arm() is None
    ap._send_stream(M.MAVLINK_MSG_ID_BATTERY_STATUS)
    bs = sent[-1]
    assert bs.get_type() == "BATTERY_STATUS" and bs.current_consumed == 0
    assert bs.battery_remaining == 100 and bs.voltages[0] == 12600


def test_an_empty_pack_ends_the_flight_as_a_crash(network1):
    sc = dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=5000))
    cm = compile_sortie(
        sc, Route.parse("A,B,C,D,C,B"), 30, flight=scenario_flight(sc, "multicopter")
    )
    v, _, events, _, _ = _fly(sc, cm.mission, "multicopter", battery_mah=1000)
    texts = [e.text for e in events if e.kind == "text"]
    assert any(t.startswith("Crash") for t in texts) and not v.armed
    assert v.battery.consumed_mah == pytest.approx(1000, abs=40)  # within a 1 s piece
    assert "Land complete" not in texts


def test_battery_telemetry_reports_the_draw(network1):
    v = Vehicle(network1.home_lat_deg, network1.home_lon_deg, 0.0, speed_m_s=10, climb_m_s=2.5)
    sent: list = []
    ap = Autopilot(v, SimClock(0.0, 0.0), sent.append)
    assert v.set_mode(M.COPTER_MODE_GUIDED) is None and v.arm() is None
    assert v.takeoff(40.0) is None
    v.advance_to(100.0)  # 16 s climb, then hover
    hover_j = VehicleProfile().hover_power_w * (100.0 - 16.0)
    climb_j = VehicleProfile().takeoff_energy_j(40.0)
    assert v.battery.consumed_j == pytest.approx(hover_j + climb_j, rel=1e-6)
    ap._send_stream(M.MAVLINK_MSG_ID_SYS_STATUS)
    st = sent[-1]
    assert st.current_battery == 2811 and st.voltage_battery == 12600  # 28.11 A in hover
    ap._send_stream(M.MAVLINK_MSG_ID_BATTERY_STATUS)
    assert sent[-1].energy_consumed == round((hover_j + climb_j) / 100.0)
