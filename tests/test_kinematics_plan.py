"""The multicopter model in the planner (cycle durations, AD, timeline, CLI) and the stub."""

from __future__ import annotations

import dataclasses
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavferry.cli import main
from mavferry.core.geo import destination
from mavferry.core.route import Route
from mavferry.core.scenario import ScenarioError, Uav, scenario_from_dict
from mavferry.core.vehicle import VehicleProfile
from mavferry.dtn.metrics import analytic_ad
from mavferry.mission.compiler import compile_mission
from mavferry.mission.interpret import timeline
from mavferry.mission.items import Mission, MissionItem, mavlink, to_wire
from mavferry.timing.flight import MulticopterFlight, scenario_flight
from sitl_stub.vehicle import Vehicle

M = mavlink
N1_BEST = Route.parse("A,B,C,D,C,B")


def test_constant_cycle_times_are_the_matrix(seed_network):
    r = Route(seed_network.ids)
    assert scenario_flight(seed_network).ad(seed_network, r) == analytic_ad(seed_network, r)
    assert scenario_flight(seed_network).lap_s(seed_network, r) == pytest.approx(
        r.lap_time_s(seed_network)
    )


@pytest.mark.parametrize("hover", [0.0, 5.0])
def test_compiled_timeline_repeats_the_cycle_durations(network1, hover):
    sc = dataclasses.replace(network1, uav=Uav(20.0, 40.0, hover))
    cm = compile_mission(sc, N1_BEST, laps=4, flight=scenario_flight(sc, "multicopter"))
    visits = cm.planned_visits()
    m = len(N1_BEST)
    lap2 = [b.done_s - a.done_s for a, b in zip(visits[m : 2 * m], visits[m + 1 :], strict=False)]
    assert lap2 == pytest.approx(list(scenario_flight(sc, "multicopter").durations_s(sc, cm.route)))
    assert cm.lap_time_s == pytest.approx(sum(lap2))


def test_point_mass_multicopter_is_the_constant_plan(network1):
    pm = VehicleProfile.point_mass()
    cm = compile_mission(network1, N1_BEST, laps=3)
    const = timeline(cm.mission, speed_m_s=20.0)
    multi = timeline(cm.mission, speed_m_s=20.0, flight=MulticopterFlight(pm))
    assert [e.done_s for e in multi.events] == pytest.approx([e.done_s for e in const.events])
    assert multi.end_s == pytest.approx(const.end_s)
    assert MulticopterFlight(pm).ad(network1, N1_BEST) == pytest.approx(
        analytic_ad(network1, N1_BEST)
    )


def test_multicopter_is_slower_and_capped(network1):
    legs = scenario_flight(network1, "multicopter").durations_s(network1, N1_BEST)
    const = scenario_flight(network1).durations_s(network1, N1_BEST)
    assert all(legs > 2 * const * 0.99)  # 20 m/s commanded, 10.05 flown, + corners
    slow = dataclasses.replace(network1, uav=Uav(8.0, 40.0))
    d = scenario_flight(slow, "multicopter").durations_s(slow, N1_BEST) - scenario_flight(
        slow
    ).durations_s(slow, N1_BEST)
    assert all(d > 0) and all(d < 5)  # below the cap only the corners remain


def test_vehicle_table_in_the_scenario(network1):
    base = {
        "name": "x",
        "uav": {"speed_m_s": 10.0, "altitude_m": 40.0},
        "nodes": [{"id": "A", "lat": 41.3, "lon": -7.75}, {"id": "B", "lat": 41.31, "lon": -7.75}],
        "traffic": {"default_rate": 0.05},
    }
    assert scenario_from_dict(base).vehicle == VehicleProfile()
    sc = scenario_from_dict({**base, "vehicle": {"angle_max_deg": 45, "radius_m": 10}})
    assert sc.vehicle.radius_m == 10.0 and sc.vehicle.cap_m_s == pytest.approx(14.82)
    with pytest.raises(ScenarioError, match=r"vehicle.wpnav_speed is not a known key"):
        scenario_from_dict({**base, "vehicle": {"wpnav_speed": 3}})
    with pytest.raises(ScenarioError, match=r"vehicle.jerk_m_s3 = -1.0 must be > 0"):
        scenario_from_dict({**base, "vehicle": {"jerk_m_s3": -1}})
    with pytest.raises(ScenarioError, match=r"vehicle.angle_max_deg = 95.0 is outside"):
        scenario_from_dict({**base, "vehicle": {"angle_max_deg": 95}})


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_cli_evaluate_and_compile_under_multicopter(missions_dir, tmp_path, capsys):
    n1 = str(missions_dir / "network1.toml")
    argv = ["evaluate", n1, "--route", "A,B,C,D,C,B", "--sim-laps", "20", "--json"]
    code, out, _ = run([*argv, "--kinematics", "multicopter"], capsys)
    mc = json.loads(out)
    code0, out0, _ = run(argv, capsys)
    const = json.loads(out0)
    assert code == code0 == 0 and mc["kinematics"] == "multicopter"
    assert mc["routes"][0]["ad_s"] > 2 * const["routes"][0]["ad_s"]
    assert const["routes"][0]["ad_s"] == pytest.approx(96.2, abs=0.05)
    path = tmp_path / "n1.waypoints"
    argv = ["compile", n1, "--route", "A,B,C,D,C,B", "-o", str(path), "--json"]
    code, out, err = run([*argv, "--kinematics", "multicopter", "--wpnav-radius-m", "10"], capsys)
    s = json.loads(out)
    assert code == 0 and s["kinematics"] == "multicopter" and s["wpnav_radius_m"] == 10.0
    assert s["cruise_m_s"] == pytest.approx(10.05)
    assert "exceeds the vehicle's cap 10.05 m/s" in err


def _wp(az: float, dist: float, hold: float = 0.0) -> MissionItem:
    lat, lon = destination(47.4, 8.5, az, dist)
    return MissionItem(M.MAV_CMD_NAV_WAYPOINT, param1=hold, lat_deg=lat, lon_deg=lon, alt_m=20.0)


def test_stub_flies_the_planned_timeline():
    """A square with a hold, a speed change mid-way and a DO_JUMP: stub == plan, cap held."""
    home = MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, lat_deg=47.4, lon_deg=8.5)
    items = [
        home,
        MissionItem(M.MAV_CMD_NAV_TAKEOFF, alt_m=20.0),
        MissionItem(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, param1=1, param2=20.0),
        _wp(0, 600),
        _wp(45, 800, hold=3),
        _wp(90, 600),
        MissionItem(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, param1=1, param2=6.0),
        _wp(180, 300),
        MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, param1=3, param2=1),
        MissionItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION),
    ]
    mission = Mission(tuple(items))
    plan = timeline(mission, speed_m_s=10.0, flight=MulticopterFlight(VehicleProfile()))
    v = Vehicle(47.4, 8.5, 0.0, speed_m_s=10.0, climb_m_s=2.5, kinematics="multicopter")
    v.mission = to_wire(mission)
    assert v.set_mode(M.COPTER_MODE_GUIDED) is None and v.arm() is None
    assert v.set_mode(M.COPTER_MODE_AUTO) is None and v.start_mission() is None
    events = v.take_events()
    top = 0.0
    for k in range(1, 4000):
        events += v.advance_to(k * 1.0)
        top = max(top, abs(complex(*v.velocity()[:2])))
    # #5 completes with the DO_CHANGE_SPEED #6 in one instant: only #6 is reported
    flown = [(5 if e.seq == 6 else e.seq, e.t_s) for e in events if e.kind == "reached"]
    flown = [f for f in flown if f[0] >= 3]
    planned = [(e.seq, e.done_s) for e in plan.events if e.command == M.MAV_CMD_NAV_WAYPOINT]
    planned += [(len(items) - 1, plan.end_s)]
    assert [s for s, _ in flown] == [s for s, _ in planned]
    assert [t for _, t in flown] == pytest.approx([t for _, t in planned], abs=0.01)
    assert 9.9 < top <= VehicleProfile().cap_m_s + 1e-9  # 20 m/s asked, the cap flown


def test_stub_parameters_shape_the_profile():
    from sitl_stub.autopilot import Autopilot
    from sitl_stub.clock import SimClock

    v = Vehicle(47.4, 8.5, 0.0, speed_m_s=10.0, climb_m_s=2.5, kinematics="multicopter")
    ap = Autopilot(v, SimClock(0.0, 0.0), lambda m: None)
    assert ap.params["WPNAV_ACCEL"][0] == 250.0 and ap.params["ANGLE_MAX"][0] == 3000.0
    ap._apply_param("WPNAV_ACCEL", 500.0)
    ap._apply_param("WPNAV_JERK", 5.0)
    ap._apply_param("WPNAV_RADIUS", 1000.0)
    ap._apply_param("ANGLE_MAX", 4500.0)
    p = v.profile
    assert (p.accel_m_s2, p.jerk_m_s3, p.radius_m, v.radius_m) == (5.0, 5.0, 10.0, 10.0)
    assert p.cap_m_s == pytest.approx(14.82)


def test_vehicle_file_replaces_the_profile(missions_dir, tmp_path, capsys):
    veh = tmp_path / "fast.toml"
    veh.write_text('name = "fast quad"\n[vehicle]\nangle_max_deg = 45.0\n')
    n1 = str(missions_dir / "network1.toml")
    argv = ["evaluate", n1, "--route", "A,B,C,D,C,B", "--sim-laps", "20", "--json"]
    argv += ["--kinematics", "multicopter"]
    _, out_default, _ = run(argv, capsys)
    code, out_fast, _ = run([*argv, "--vehicle", str(veh)], capsys)
    assert code == 0
    assert (
        json.loads(out_fast)["routes"][0]["lap_s"] < json.loads(out_default)["routes"][0]["lap_s"]
    )
    veh.write_text("[vehicle]\njerk = 3\n")
    code, _, err = run([*argv, "--vehicle", str(veh)], capsys)
    assert code == 2 and "vehicle.jerk is not a known key" in err


def test_duration_gives_the_most_laps_that_fit(network1):
    one = compile_mission(
        network1, N1_BEST, laps=1, flight=scenario_flight(network1, "multicopter")
    ).total_time_s
    lap = scenario_flight(network1, "multicopter").lap_s(network1, N1_BEST)
    for budget in (one + 0.5 * lap, one + 3.2 * lap, one + 7.9 * lap):
        cm = compile_mission(
            network1, N1_BEST, duration_s=budget, flight=scenario_flight(network1, "multicopter")
        )
        more = compile_mission(
            network1, N1_BEST, laps=cm.laps + 1, flight=scenario_flight(network1, "multicopter")
        )
        assert cm.total_time_s <= budget < more.total_time_s


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), m=st.integers(2, 9), speed=st.floats(2.0, 25.0))
def test_random_cycles_bounds(seed, m, speed):
    """Any cycle: each leg ≥ d / v_eff (corners only add), point mass = constant."""
    import numpy as np

    from mavferry.core.scenario import random_scenario

    sc = random_scenario(5, seed=seed, speed_m_s=speed)
    rng = np.random.default_rng(seed)
    idx = [int(rng.integers(5))]
    while len(idx) < m or idx[-1] == idx[0]:
        idx.append(int((idx[-1] + rng.integers(1, 5)) % 5))
    legs = scenario_flight(sc, "multicopter").durations_s(sc, idx)
    nxt = np.roll(idx, -1)
    v = min(speed, VehicleProfile().cap_m_s)
    assert all(legs >= sc.distance_m[idx, nxt] / v - 1e-9)
    pm = MulticopterFlight(VehicleProfile.point_mass()).durations_s(sc, idx)
    assert pm == pytest.approx(scenario_flight(sc).durations_s(sc, idx))
