"""mavferry validate: fly in the stub, replay the traffic, verdict; clean failures."""

from __future__ import annotations

import json
import time

import psutil
import pytest

from mavferry.cli import main
from mavferry.core.route import Route
from mavferry.dtn.metrics import analytic_ad
from mavferry.mission.compiler import compile_mission
from mavferry.mission.formats import write_mission
from mavferry.mission.items import MissionItem, mavlink
from mavferry.pipeline.validate import FlyOptions, validate_mission
from mavferry.timing.flight import scenario_flight

pytestmark = pytest.mark.sitl


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def stub_children() -> list[psutil.Process]:
    me = psutil.Process()
    return [p for p in me.children(recursive=True) if "sitl_stub" in " ".join(p.cmdline())]


@pytest.fixture
def n1_mission(tmp_path, network1):
    cm = compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=8)
    return write_mission(cm, tmp_path / "n1.waypoints")


def test_validate_passes_and_reports(missions_dir, n1_mission, capsys):
    code, out, _ = run(
        ["validate", str(missions_dir / "network1.toml"), str(n1_mission), "--json"], capsys
    )
    data = json.loads(out)
    assert code == 0 and data["verdict"] == "PASS"
    for key in (
        "flown_ad_s",
        "planned_ad_s",
        "analytic_ad_s",
        "delivery_ratio",
        "laps_flown",
        "legs",
    ):
        assert key in data
    assert data["laps_flown"] == 8 and data["route"] == ["A", "B", "C", "D", "C", "B"]
    assert abs(data["flown_ad_s"] / data["planned_ad_s"] - 1) <= 0.02
    assert data["analytic_ad_s"] == pytest.approx(96.2, abs=0.05)
    assert len(data["legs"]) == 6
    for leg in data["legs"]:
        assert leg["flown_s"] == pytest.approx(leg["planned_s"], rel=0.02)
    assert 0.8 < data["delivery_ratio"] < 1.0
    assert not stub_children()


def test_plan_follows_do_change_speed(network1):
    cm = compile_mission(network1, Route.parse("A,B,C,D"), laps=5)
    items = list(cm.mission.items)
    k = next(i for i, it in enumerate(items) if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED)
    it = items[k]
    items[k] = MissionItem(it.command, it.frame, it.param1, it.param2 / 2, it.param3, it.param4)
    half = validate_mission(network1, type(cm.mission)(tuple(items)))
    assert half.passed  # planned and flown both follow the mission's own speed
    assert half.planned_ad_s > 1.8 * validate_mission(network1, cm.mission).planned_ad_s


def test_slower_vehicle_fails(network1):
    """No DO_CHANGE_SPEED: the plan assumes the scenario's 20 m/s, the vehicle cruises at 15."""
    cm = compile_mission(network1, Route.parse("A,B,C,D"), laps=5)
    items = []
    for it in cm.mission.items:
        if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            continue
        if it.command == mavlink.MAV_CMD_DO_JUMP:
            it = MissionItem(it.command, it.frame, it.param1 - 1, it.param2)
        items.append(it)
    res = validate_mission(
        network1, type(cm.mission)(tuple(items)), FlyOptions(stub_args=("--speed-m-s", "15"))
    )
    assert not res.passed and res.verdict == "FAIL"
    assert not stub_children()  # the stub is stopped after a failed validation too
    assert res.gap == pytest.approx(20 / 15 - 1, abs=0.1)  # a small traffic sample: noisy
    assert all(leg.error == pytest.approx(20 / 15 - 1, abs=0.03) for leg in res.legs)


def test_mission_of_another_scenario_fails_clearly(missions_dir, n1_mission, capsys):
    code, _, err = run(["validate", str(missions_dir / "network2.toml"), str(n1_mission)], capsys)
    assert code == 2 and "m from the nearest node" in err and "Traceback" not in err
    assert not stub_children()


def test_mission_missing_a_node(missions_dir, network1, tmp_path, capsys):
    cm = compile_mission(network1, Route.parse("A,B,C,D"), laps=4)
    items = [it for it in cm.mission.items if it.node_id != "D"]
    # keep the DO_JUMP pointing at the first waypoint (its seq does not change: D is after it)
    path = write_mission(type(cm.mission)(tuple(items)), tmp_path / "noD.waypoints")
    code, _, err = run(["validate", str(missions_dir / "network1.toml"), str(path)], capsys)
    assert code == 2 and "never visits D" in err


def test_stub_stopped_when_the_flight_errors(network1, monkeypatch):
    """An error in the middle of the flight (the link fails while the stub runs) still
    stops the stub subprocess."""
    import mavferry.pipeline.validate as v
    from mavferry.core.errors import MavferryError

    seen = []

    def broken_fly(link, *a, **k):
        seen.append(stub_children())  # the stub is up while we fly
        raise MavferryError("link lost", exit_code=1)

    monkeypatch.setattr(v, "fly_mission", broken_fly)
    cm = compile_mission(network1, Route.parse("A,B,C,D"), laps=4)
    with pytest.raises(MavferryError, match="link lost"):
        validate_mission(network1, cm.mission)
    assert seen and seen[0]
    assert not stub_children()


def test_unreachable_autopilot_fails_within_timeout(missions_dir, n1_mission, capsys):
    t0 = time.monotonic()
    code, _, err = run(
        ["validate", str(missions_dir / "network1.toml"), str(n1_mission),
         "--connect", "udpout:127.0.0.1:9", "--timeout-s", "1.5"],
        capsys,
    )  # fmt: skip
    assert code == 1 and "no heartbeat" in err
    assert time.monotonic() - t0 < 10


def test_hover_is_timed_once(network1):
    """With a 5 s hover, the flown visits (MISSION_ITEM_REACHED after the hold) match the plan."""
    import dataclasses

    from mavferry.core.scenario import Uav

    sc = dataclasses.replace(network1, uav=Uav(speed_m_s=20.0, altitude_m=40.0, hover_s=5.0))
    cm = compile_mission(sc, Route.parse("A,B,C,D"), laps=5)
    res = validate_mission(sc, cm.mission)
    assert res.passed
    for leg in res.legs:
        assert leg.flown_s == pytest.approx(leg.planned_s, rel=0.01)
        assert leg.planned_s == pytest.approx(
            sc.leg_time_s[sc.index(leg.node_from), sc.index(leg.node_to)], rel=0.01
        )


def test_multicopter_on_both_sides_passes(network1):

    cm = compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=5)
    res = validate_mission(network1, cm.mission, flight=scenario_flight(network1, "multicopter"))
    assert res.passed and abs(res.gap) < 0.005 and res.kinematics == "multicopter"
    legs = scenario_flight(network1, "multicopter").durations_s(network1, cm.route)
    for leg, want in zip(res.legs, legs, strict=True):
        assert leg.flown_s == pytest.approx(leg.planned_s, rel=0.002)
        assert leg.planned_s == pytest.approx(want, rel=0.015)  # the first lap starts at rest
    assert not stub_children()


def test_constant_plan_against_a_multicopter_flight_shows_the_gap(network1):
    """The planner assumes 20 m/s straight lines; the stub flies the capped, cornering quad."""

    route = Route.parse("A,B,C,D,C,B")
    cm = compile_mission(network1, route, laps=5)
    res = validate_mission(
        network1, cm.mission, FlyOptions(stub_args=("--kinematics", "multicopter"))
    )
    assert not res.passed and res.kinematics == "constant"
    mc = scenario_flight(network1, "multicopter").durations_s(network1, cm.route)
    const = scenario_flight(network1).durations_s(network1, cm.route)
    for leg, a, b in zip(res.legs, mc, const, strict=True):
        assert leg.error == pytest.approx(a / b - 1, abs=0.03)  # ~ +110 % per leg
    expected = (
        scenario_flight(network1, "multicopter").ad(network1, route) / analytic_ad(network1, route)
        - 1
    )
    assert res.gap == pytest.approx(expected, abs=0.1)


def test_cli_validate_multicopter(missions_dir, n1_mission, capsys):
    code, out, _ = run(
        ["validate", str(missions_dir / "network1.toml"), str(n1_mission), "--json",
         "--kinematics", "multicopter", "--wpnav-radius-m", "10"],
        capsys,
    )  # fmt: skip
    data = json.loads(out)
    assert code == 0 and data["verdict"] == "PASS" and data["kinematics"] == "multicopter"
    assert abs(data["gap"]) < 0.005
    # a 10 m WPNAV_RADIUS cuts the corners: between the 2 m plan and no corners at all
    assert 191.45 < data["analytic_ad_s"] < 199.49
    assert not stub_children()


def test_fractional_hover_is_planned_as_the_vehicle_flies_it(network1):
    """ArduCopter keeps a hold in whole seconds: a 2.5 s hover is flown (and planned) as 2 s."""
    import dataclasses

    from mavferry.core.scenario import Uav

    sc = dataclasses.replace(network1, uav=Uav(speed_m_s=20.0, altitude_m=40.0, hover_s=2.5))
    res = validate_mission(sc, compile_mission(sc, Route.parse("A,B,C,D,C,B"), laps=5).mission)
    assert res.passed, res.gap
    d_ab = sc.distance_m[0, 1] / 20.0
    assert res.legs[0].planned_s == pytest.approx(d_ab + 2.0, rel=1e-6)


def test_the_library_refuses_what_the_pack_cannot_fly_before_connecting(network1):
    """validate_mission itself (not only the CLI) refuses a mission the declared pack cannot
    fly with its reserve, before it connects to anything; ``check_pack=False`` (``run
    --battery none``) lets it through to the connection."""
    import dataclasses

    from mavferry.core.errors import MavferryError
    from mavferry.core.vehicle import VehicleProfile
    from mavferry.mission.sorties import EnergyError

    sc = dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=5000))
    cm = compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=3)
    with pytest.raises(EnergyError, match=r"m.waypoints: the mission needs .* before take-off"):
        validate_mission(
            sc, cm.mission, FlyOptions(connect="udpout:127.0.0.1:9"), where="m.waypoints"
        )
    with pytest.raises(MavferryError) as exc:
        validate_mission(sc, cm.mission, FlyOptions(connect="udpout:127.0.0.1:9", timeout_s=0.3),
                         check_pack=False)  # fmt: skip
    assert not isinstance(exc.value, EnergyError)
