"""Planning with the vehicle's own parameters (``validate``/``run`` with ``--connect``):
the profile and the one-line notes from PARAM values, the kinematics default, and the
whole path against a stub whose parameters differ from the scenario's ``[vehicle]``."""

from __future__ import annotations

import pytest

from mavferry.core.route import Route
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.compiler import compile_mission
from mavferry.pipeline.validate import (
    FlyOptions,
    VehicleFacts,
    choose_kinematics,
    profile_from_params,
    validate_mission,
)
from mavferry.timing.flight import scenario_flight

ARDUCOPTER = {  # as read from ArduCopter SITL (tests/data/ardupilot/identity.json)
    "ANGLE_MAX": 3000.0,
    "WPNAV_ACCEL": 250.0,
    "WPNAV_JERK": 1.0,
    "WPNAV_RADIUS": 200.0,
    "WPNAV_SPEED_UP": 250.0,
    "WPNAV_SPEED": 1000.0,
}


def test_default_arducopter_parameters_change_nothing():
    base = VehicleProfile()
    profile, notes = profile_from_params(base, ARDUCOPTER, speed_m_s=10.0)
    assert profile == base and notes == []


def test_each_differing_parameter_is_one_line_and_is_planned_with():
    params = {**ARDUCOPTER, "ANGLE_MAX": 3500.0, "WPNAV_RADIUS": 500.0, "WPNAV_ACCEL": 0.0}
    profile, notes = profile_from_params(VehicleProfile(), params, speed_m_s=20.0)
    assert profile.angle_max_deg == pytest.approx(35.0) and profile.radius_m == pytest.approx(5.0)
    assert profile.accel_m_s2 == 2.5  # 0 is not usable: kept, and said
    assert len(notes) == 4 and all("\n" not in n for n in notes)
    assert any(n.startswith("vehicle ANGLE_MAX 3500 → angle_max_deg 35") for n in notes)
    assert any(n.startswith("vehicle WPNAV_RADIUS 500 → radius_m 5") for n in notes)
    assert any("WPNAV_ACCEL 0 is not usable" in n for n in notes)
    assert any("WPNAV_SPEED 1000 = 10 m/s, scenario speed_m_s 20" in n for n in notes)


def test_an_explicit_speed_cap_is_said_to_win():
    _, notes = profile_from_params(VehicleProfile(speed_cap_m_s=8.0), ARDUCOPTER, speed_m_s=10.0)
    assert notes == [
        "the scenario's [vehicle] speed_cap_m_s 8 overrides the cap from the vehicle's ANGLE_MAX"
    ]


def facts(multirotor: bool) -> VehicleFacts:
    return VehicleFacts("x", multirotor, {}, VehicleProfile(), ())


def test_kinematics_default_follows_the_vehicle():
    assert choose_kinematics(None, facts(True)) == "multicopter"
    assert choose_kinematics(None, facts(False)) == "constant"
    assert choose_kinematics(None, None) == "constant"  # the stub started by validate
    assert choose_kinematics("constant", facts(True)) == "constant"  # given wins


@pytest.mark.sitl
def test_validate_connect_plans_with_the_stubs_parameters(start_stub, network1):
    """The stub flies ANGLE_MAX 35° and WPNAV_RADIUS 3 m; the scenario's [vehicle] says 30°
    and 2 m. Planned with the vehicle's parameters (read over MAVLink) the flight PASSes."""
    route = Route(("A", "B", "C", "D", "C", "B"))
    mission = compile_mission(
        network1, route, laps=3, flight=scenario_flight(network1, "multicopter")
    ).mission
    home = (network1.home_lat_deg, network1.home_lon_deg, 0.0)
    extra = ("--kinematics", "multicopter", "--angle-max-deg", "35", "--radius-m", "3",
             "--speed-m-s", "20")  # fmt: skip
    stub = start_stub(speedup=0, home=home, extra_args=extra)
    res = validate_mission(network1, mission, FlyOptions(connect=stub.url, auto_kinematics=True))
    assert res.kinematics == "multicopter"
    assert res.autopilot.startswith("ArduPilot 4.5.0 quadrotor")
    assert any(n.startswith("vehicle ANGLE_MAX 3500 → angle_max_deg 35") for n in res.notes)
    assert any(n.startswith("vehicle WPNAV_RADIUS 300 → radius_m 3") for n in res.notes)
    assert res.passed and abs(res.gap) < 0.01, (res.gap, res.notes)
    # the same flight planned with the scenario's profile is further off
    res0 = validate_mission(
        network1,
        mission,
        FlyOptions(connect=stub.url, vehicle_params=False),
        flight=scenario_flight(network1, "multicopter"),
    )
    assert abs(res0.gap) > abs(res.gap)


@pytest.mark.sitl
def test_run_connect_chooses_its_model_in_the_pipeline_and_says_which():
    from mavferry.core.io import bundled_scenario
    from mavferry.core.scenario import load_scenario
    from mavferry.link.stub import LocalStub
    from mavferry.pipeline.mission_link import connected_flight

    sc = load_scenario(bundled_scenario("network1"))
    base = scenario_flight(sc, "constant")
    with LocalStub() as stub:
        auto, auto_notes = connected_flight(stub.url, base, None, speed_m_s=sc.uav.speed_m_s)
        given, given_notes = connected_flight(stub.url, base, "constant", speed_m_s=10.0)
    assert auto.kinematics == "multicopter"  # the stub's HEARTBEAT says quadrotor
    assert auto_notes[-1].startswith("planned with multicopter timing: ")
    assert "multirotor" in auto_notes[-1] and "--kinematics constant" in auto_notes[-1]
    assert given.kinematics == "constant"
    assert given_notes[-1] == "planned with constant timing: as --kinematics asks"
