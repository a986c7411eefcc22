"""Energy model (issue 16): the SITL quad's figures, per-leg energy, scenario keys."""

from __future__ import annotations

import dataclasses

import pytest

from mavferry.core.route import Route
from mavferry.core.scenario import ScenarioError, load_vehicle, scenario_from_dict
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.compiler import compile_mission
from mavferry.mission.sorties import mission_energy_wh
from mavferry.timing.energy import J_PER_WH, leg_energy_j
from mavferry.timing.flight import MulticopterFlight
from mavferry.timing.legs import FlightState

#: Steady cruise current of ArduCopter SITL's `+` quad at 12.6 V (issue 16, measured).
SITL_CRUISE_A = {5.0: 28.34, 8.0: 29.12, 10.0: 30.55, 12.0: 33.23, 15.0: 40.31}


def test_power_model_matches_the_sitl_measurements():
    p = VehicleProfile()
    assert p.hover_power_w / 12.6 == pytest.approx(28.11)
    for v, amps in SITL_CRUISE_A.items():
        assert p.cruise_power_w(v) / 12.6 == pytest.approx(amps, rel=0.003), v
    # range-optimal near 14 m/s at 9.35 Wh/km; 10 m/s costs 10.7 Wh/km
    wh_km = {v: p.cruise_power_w(v) / v / 3.6 for v in range(5, 20)}
    assert min(wh_km, key=wh_km.__getitem__) == 14
    assert wh_km[14] == pytest.approx(9.35, abs=0.01) and wh_km[10] == pytest.approx(10.7, abs=0.01)
    # take-off to 40 m 162 mAh, landing from 40 m 313 mAh in 44 s (at 12.6 V)
    assert p.takeoff_energy_j(40.0) / 3.6 / 12.6 == pytest.approx(162.0)
    assert p.land_s(40.0) == pytest.approx(44.0)
    assert p.land_energy_j(40.0) / 3.6 / 12.6 == pytest.approx(313.0)


def test_pack_and_reserve():
    assert VehicleProfile().capacity_wh is None and VehicleProfile().usable_wh is None
    p = VehicleProfile(battery_mah=5000)
    assert p.capacity_wh == pytest.approx(63.0) and p.usable_wh == pytest.approx(50.4)
    assert VehicleProfile(battery_mah=5000, reserve_pct=0).usable_wh == pytest.approx(63.0)


def test_leg_energy_is_cruise_plus_lost_time_at_hover():
    p = VehicleProfile()
    a, b, c = (41.3, -7.75), (41.3, -7.74), (41.309, -7.74)
    leg = MulticopterFlight(p).leg(FlightState(), a, b, 20.0, next_wp=c)
    cruise_s = leg.dist_m / leg.speed_m_s
    assert leg.speed_m_s == pytest.approx(p.cap_m_s) and leg.duration_s > cruise_s
    expected = p.cruise_power_w(leg.speed_m_s) * cruise_s + p.hover_power_w * (
        leg.duration_s - cruise_s
    )
    assert leg_energy_j(p, leg) == pytest.approx(expected)
    # charging only d/v misses the start and the corner: a few per cent on this leg
    assert leg_energy_j(p, leg) / (p.cruise_power_w(leg.speed_m_s) * cruise_s) > 1.01


def test_lap_energy_equals_the_mission_increment(network1):
    sc = dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=5000))
    route = Route.parse("A,B,C,D,C,B")
    e = [mission_energy_wh(compile_mission(sc, route, laps=k)) for k in (1, 2, 3)]
    ce = MulticopterFlight(sc.vehicle).cycle_energy(sc, route)
    assert e[1] - e[0] == pytest.approx(ce.lap_wh, rel=1e-9)
    assert e[2] - e[1] == pytest.approx(ce.lap_wh, rel=1e-9)
    assert 26.0 < ce.lap_wh < 29.0  # 256.7 s at ~385 W
    assert ce.mean_power_w == pytest.approx(ce.lap_wh * J_PER_WH / ce.lap_s)
    assert ce.endurance_s == pytest.approx(50.4 * J_PER_WH / ce.mean_power_w)
    # the whole one-lap mission: take-off, approach (0 m: A is home), lap, RTL, landing
    to_land = (sc.vehicle.takeoff_energy_j(40.0) + sc.vehicle.land_energy_j(40.0)) / J_PER_WH
    assert e[0] > ce.lap_wh + to_land


def _scenario(vehicle: dict) -> dict:
    return {
        "name": "t",
        "uav": {"speed_m_s": 10.0, "altitude_m": 40.0},
        "nodes": [{"id": "A", "lat": 41.3, "lon": -7.75}, {"id": "B", "lat": 41.3, "lon": -7.74}],
        "traffic": {"default_rate": 0.1},
        "vehicle": vehicle,
    }


def test_scenario_battery_keys():
    sc = scenario_from_dict(
        _scenario({"battery_mah": 4000, "battery_v": 14.8, "reserve_pct": 25, "swap_s": 60})
    )
    p = sc.vehicle
    assert (p.battery_mah, p.battery_v, p.reserve_pct, p.swap_s) == (4000, 14.8, 25, 60)
    assert p.usable_wh == pytest.approx(4.0 * 14.8 * 0.75)
    assert scenario_from_dict(_scenario({"hover_power_w": 500})).vehicle.hover_power_w == 500


@pytest.mark.parametrize(
    ("vehicle", "field"),
    [
        ({"battery_mah": 0}, "vehicle.battery_mah"),
        ({"battery_mah": "5Ah"}, "vehicle.battery_mah"),
        ({"battery_v": -12.6}, "vehicle.battery_v"),
        ({"reserve_pct": 100}, "vehicle.reserve_pct"),
        ({"reserve_pct": -1}, "vehicle.reserve_pct"),
        ({"swap_s": -5}, "vehicle.swap_s"),
        ({"hover_power_w": 0}, "vehicle.hover_power_w"),
        ({"battery_wh": 60}, "vehicle.battery_wh"),
        ({"battery_mah": 1e300}, "vehicle.battery_mah"),
        ({"descent_m_s": 1e-300}, "vehicle.descent_m_s"),
        ({"swap_s": 1e9}, "vehicle.swap_s"),
    ],
)
def test_scenario_battery_errors_name_the_field(vehicle, field):
    with pytest.raises(ScenarioError, match=f"<memory>: {field} "):
        scenario_from_dict(_scenario(vehicle))


def test_vehicle_file_carries_the_battery(tmp_path):
    f = tmp_path / "quad.toml"
    f.write_text("[vehicle]\nbattery_mah = 5000\nswap_s = 90\n")
    p = load_vehicle(f)
    assert p.battery_mah == 5000 and p.swap_s == 90 and p.reserve_pct == 20
