"""Wind (issue 23): the input, the wind triangle, directed legs, refusals, the stub in wind."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mavferry.cli import main
from mavferry.core.route import Route
from mavferry.core.scenario import ScenarioError, scenario_from_dict
from mavferry.core.vehicle import VehicleProfile
from mavferry.core.wind import CALM, Wind, WindError, make_wind, parse_wind_option
from mavferry.mission.compiler import compile_mission
from mavferry.mission.interpret import timeline
from mavferry.pipeline.validate import validate_mission
from mavferry.timing import wind as windlaw
from mavferry.timing.flight import scenario_flight
from mavferry.timing.wind import WindRefusal


def cycle_times(sc, kin):
    """The scenario's model (its wind included) for ``kin``: its cycle durations."""
    return scenario_flight(sc, kin).cycles(sc)


def lower_bound_under(sc, kin):
    return scenario_flight(sc, kin).lower_bound_s(sc)


def cycle_energy(sc, idx):
    return scenario_flight(sc, "multicopter").cycle_energy(sc, idx)


def _wind(speed: float, from_deg: float | None) -> Wind:
    return make_wind(speed, from_deg, source="option", where="test")


def _fastest_ground_speed(v0: float, wind_to_east: float, wind_to_north: float, az: float):
    """Independent of the module's solution: scan and bisect the largest g whose air vector
    a = g·u − w fits the frame's top air speed at its angle β to the nose (the track):
    |a| ≤ V0 / (cos⁴β + sin⁴β)^e, u the unit track vector (east, north)."""
    e = windlaw.DRAG_ANISOTROPY
    ue, un = math.sin(math.radians(az)), math.cos(math.radians(az))

    def fits(g: float) -> bool:
        ae, an = g * ue - wind_to_east, g * un - wind_to_north
        size = math.hypot(ae, an)
        if size == 0:
            return True
        cos_b = (ae * ue + an * un) / size
        sin_b = math.sqrt(max(0.0, 1 - cos_b * cos_b))
        return size <= v0 / (cos_b**4 + sin_b**4) ** e

    top = next((k * 0.01 for k in range(4000, -4000, -1) if fits(k * 0.01)), None)
    if top is None:
        return -math.inf
    lo, hi = top, top + 0.01
    for _ in range(60):
        m = (lo + hi) / 2
        lo, hi = (m, hi) if fits(m) else (lo, m)
    return lo


@pytest.mark.parametrize("speed", [0.0, 3.0, 6.0, 9.9])
@pytest.mark.parametrize("from_deg", [0.0, 45.0, 135.0, 200.0, 333.0])
@pytest.mark.parametrize("track", [0.0, 76.0, 256.5])
def test_wind_triangle_against_a_vector_search(speed, from_deg, track):
    w = _wind(speed, from_deg)
    to = math.radians(from_deg + 180.0)  # the air moves towards from + 180°
    we, wn = speed * math.sin(to), speed * math.cos(to)
    want = _fastest_ground_speed(10.05, we, wn, track)
    got = windlaw.max_ground_speed_m_s(10.05, w, track)
    assert got == pytest.approx(want, abs=1e-6)
    g = min(10.0, got)
    # the air speed it needs, from the vectors again
    ue, un = math.sin(math.radians(track)), math.cos(math.radians(track))
    assert windlaw.air_speed_m_s(g, w, track) == pytest.approx(
        math.hypot(g * ue - we, g * un - wn), abs=1e-9
    )


def test_hand_computed_triangles(monkeypatch):
    """With an isotropic frame (no anisotropy) the textbook triangle g = w_t + sqrt(V² − w_c²)."""
    monkeypatch.setattr(windlaw, "DRAG_ANISOTROPY", 0.0)
    # 6 m/s from the north on an eastbound track: a pure crosswind, g = sqrt(10² − 6²) = 8
    assert windlaw.max_ground_speed_m_s(10.0, _wind(6, 0), 90.0) == pytest.approx(8.0)
    # from the east: a headwind, g = 10 − 6; from the west: a tailwind, g = 16
    assert windlaw.max_ground_speed_m_s(10.0, _wind(6, 90), 90.0) == pytest.approx(4.0)
    assert windlaw.max_ground_speed_m_s(10.0, _wind(6, 270), 90.0) == pytest.approx(16.0)
    # from 045° on 090°: w_t = 6 cos 135° = −4.243, w_c = 4.243, g = −4.243 + sqrt(100 − 18)
    assert windlaw.max_ground_speed_m_s(10.0, _wind(6, 45), 90.0) == pytest.approx(
        -3 * math.sqrt(2) + math.sqrt(82)
    )
    # a crosswind above the top air speed: nothing along the track
    assert windlaw.max_ground_speed_m_s(10.0, _wind(11, 0), 90.0) == -math.inf


def test_the_measured_sitl_legs():
    """ArduCopter SITL, 1500 m legs at 15 m/s commanded in 8 m/s (docs/wind.md): into the
    wind 2.08 m/s over the ground, across it 8.04 m/s; the frame's top air speed at 0° is
    the still-air cap."""
    east = _wind(8.0, 90.0)
    assert windlaw.max_ground_speed_m_s(10.05, east, 90.0) == pytest.approx(2.05, abs=0.01)
    assert windlaw.max_ground_speed_m_s(10.05, east, 0.0) == pytest.approx(8.04, abs=0.15)


def test_any_direction_is_the_worst_direction_for_every_leg():
    any8 = _wind(8, None)
    for track in (0.0, 33.0, 76.0, 190.0):
        worst = min(
            windlaw.max_ground_speed_m_s(12.0, _wind(8, d), track) for d in np.arange(0, 360, 1.0)
        )
        assert windlaw.max_ground_speed_m_s(12.0, any8, track) == pytest.approx(worst, abs=1e-3)


def test_calm_figures_are_unchanged(seed_network):
    """A [wind] of 0 m/s is still air: same durations, ADs, energies and bound."""
    sc = seed_network
    calm = dataclasses.replace(sc, wind=make_wind(0.0, 0.0, source="option", where="t"))
    for kin in ("constant", "multicopter"):
        a, b = cycle_times(sc, kin), cycle_times(calm, kin)
        idx = list(range(sc.n))
        assert np.array_equal(a.durations_s(idx), b.durations_s(idx))
        assert lower_bound_under(sc, kin) == lower_bound_under(calm, kin)
    assert cycle_energy(sc, list(range(sc.n))).lap_wh == cycle_energy(calm, idx).lap_wh


def test_legs_become_directed_and_the_reversed_cycle_costs_more(network1):
    sc = dataclasses.replace(network1, uav=dataclasses.replace(network1.uav, speed_m_s=10.0))
    windy = dataclasses.replace(sc, wind=_wind(6.0, 90.0))  # from the east
    straight, _, _ = cycle_times(windy, "multicopter").leg_tensors()
    a, b = windy.index("A"), windy.index("B")
    assert straight[a, b] > 1.5 * straight[b, a]  # A→B flies east, into the wind
    calm_straight, _, _ = cycle_times(sc, "multicopter").leg_tensors()
    assert calm_straight[a, b] == pytest.approx(calm_straight[b, a])
    # the cycle A,B,D,C and its reverse fly each leg in the other direction
    fwd, rev = [0, 1, 3, 2], [2, 3, 1, 0]
    times = cycle_times(windy, "multicopter")
    ab, ba = times.durations_s(fwd)[0], times.durations_s(rev)[2]  # A→B, B→A
    assert ab > 1.4 * ba
    still = cycle_times(sc, "multicopter")
    assert still.durations_s(fwd)[0] == pytest.approx(
        still.durations_s(rev)[2], rel=0.02
    )  # corners
    # the point mass of the constant model holds its ground speed in any wind
    const = cycle_times(windy, "constant")
    assert const.durations_s(fwd)[0] == pytest.approx(const.durations_s(rev)[2])


def test_the_bound_stays_below_every_cycle_in_wind(network1):
    import itertools

    for w in ("4@0", "8@90", "8@any"):
        sc = dataclasses.replace(network1, wind=parse_wind_option(w))
        times = cycle_times(sc, "multicopter")
        bound = lower_bound_under(sc, "multicopter")
        for perm in itertools.permutations(range(1, 4)):
            for idx in ([0, *perm], [0, *perm, perm[1]]):
                if all(idx[k] != idx[(k + 1) % len(idx)] for k in range(len(idx))):
                    assert bound <= times.ad(idx), (w, idx)


def test_a_wind_the_quad_cannot_fly_is_one_line(network1, capsys):
    with pytest.raises(WindRefusal) as exc:
        cycle_times(dataclasses.replace(network1, wind=_wind(12.0, 90.0)), "multicopter").lap_s(
            [0, 1, 2, 3]
        )
    msg = str(exc.value)
    assert "\n" not in msg and "refused before take-off" in msg
    assert "leg " in msg and "10.05 m/s" in msg and "12 m/s from 090°" in msg
    code, _, err = _cli(["evaluate", "network1", "--route", "A,B,C,D", "--kinematics",
                         "multicopter", "--wind", "12@90"], capsys)  # fmt: skip
    assert code == 2 and len(err.strip().splitlines()) == 1 and "leg " in err, err


def _cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    code = exc.value.code
    return (0 if code is None else int(code)), out.out, out.err


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("8@270", Wind(8.0, 270.0, source="option")),
        ("8.5@0", Wind(8.5, 0.0, source="option")),
        ("4@360", Wind(4.0, 0.0, source="option")),
        ("8@any", Wind(8.0, 0.0, any_direction=True, source="option")),
        ("8@ANY", Wind(8.0, 0.0, any_direction=True, source="option")),
        ("calm", CALM),
        ("0@90", CALM),
        ("vehicle", "vehicle"),
    ],
)
def test_wind_option_parses(text, want):
    assert parse_wind_option(text) == want


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("8", "SPEED@FROM"),
        ("x@90", "numbers"),
        ("8@north", "numbers"),
        ("8@400", "outside [0, 360]"),
        ("-3@90", "outside [0, 60]"),
        ("nan@90", "not finite"),
        ("99@90", "outside [0, 60]"),
    ],
)
def test_bad_wind_options_are_one_line(text, says):
    with pytest.raises(WindError) as exc:
        parse_wind_option(text)
    assert says in str(exc.value) and "--wind" in str(exc.value) and "\n" not in str(exc.value)


def _scenario(wind: dict | None) -> dict:
    data = {
        "name": "w",
        "uav": {"speed_m_s": 10.0, "altitude_m": 40.0},
        "nodes": [
            {"id": "A", "lat": 41.3, "lon": -7.75},
            {"id": "B", "lat": 41.3009, "lon": -7.745},
        ],
        "traffic": {"default_rate": 0.05},
    }
    if wind is not None:
        data["wind"] = wind
    return data


def test_scenario_wind_table():
    sc = scenario_from_dict(_scenario({"speed_m_s": 8, "from_deg": 270, "gust_m_s": 12}),
                            source="x.toml")  # fmt: skip
    assert sc.wind == Wind(8.0, 270.0, gust_m_s=12.0, source="scenario")
    assert sc.wind.words == "8 m/s from 270°, gusts 12 m/s"
    assert scenario_from_dict(_scenario(None)).wind == CALM
    assert scenario_from_dict(_scenario({"speed_m_s": 0})).wind.calm


@pytest.mark.parametrize(
    ("wind", "says"),
    [
        ({"speed_m_s": 8}, "x.toml: wind.from_deg is missing"),
        ({"speed_m_s": -1, "from_deg": 0}, "x.toml: wind.speed_m_s = -1.0 must be >= 0"),
        ({"speed_m_s": 70, "from_deg": 0}, "x.toml: wind.speed_m_s = 70.0 is outside [0, 60]"),
        ({"speed_m_s": 8, "from_deg": 361}, "x.toml: wind.from_deg = 361.0 is outside [0, 360]"),
        ({"speed_m_s": 8, "from_deg": "W"}, "x.toml: wind.from_deg = 'W' is not a number"),
        ({"speed_m_s": 8, "from_deg": 0, "gust_m_s": 5}, "x.toml: wind.gust_m_s = 5.0 is outside"),
        ({"speed_m_s": 8, "from_deg": 0, "dir": 5}, "x.toml: wind.dir is not a known key"),
    ],
)
def test_bad_scenario_wind_names_file_and_field(wind, says):
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(_scenario(wind), source="x.toml")
    assert str(exc.value).startswith(says), str(exc.value)


def test_energy_reads_the_fit_at_air_speed(network1):
    """In a crosswind the quad flies 10 m/s over the ground at sqrt(10² + 4²) m/s of air
    speed (when its cap allows): the cruise is charged P(10.77), not P(10)."""
    p = VehicleProfile(speed_cap_m_s=15.0)
    w = _wind(4.0, 0.0)
    assert windlaw.cruise_power_w(p, w, 10.0, 90.0) == pytest.approx(
        p.cruise_power_w(math.hypot(10.0, 4.0))
    )
    assert windlaw.hover_power_w(p, w) == pytest.approx(p.cruise_power_w(4.0))
    assert windlaw.hover_power_w(p, CALM) == p.hover_power_w


def test_stub_flies_the_planned_wind(network1):
    """sitl-stub --wind with the planner's law: the flown legs are the plan's, and the
    energy it integrates at the instantaneous air speed is within 2 % of the plan's."""
    sc = dataclasses.replace(
        network1,
        uav=dataclasses.replace(network1.uav, speed_m_s=10.0),
        wind=_wind(6.0, 60.0),
    )
    model = scenario_flight(sc, "multicopter")
    cm = compile_mission(sc, Route.parse("A,B,C,D,C,B"), laps=3, flight=model)
    res = validate_mission(sc, cm.mission, flight=model)
    assert res.passed and abs(res.gap) < 0.005, res
    assert res.wind == sc.wind and res.to_json()["wind"]["from_deg"] == 60.0
    calm = cycle_times(dataclasses.replace(sc, wind=CALM), "multicopter")
    windy = cycle_times(sc, "multicopter")
    idx = cm.route.validate(sc)
    for leg, want, still in zip(res.legs, windy.durations_s(idx), calm.durations_s(idx),
                                strict=True):  # fmt: skip
        assert leg.flown_s == pytest.approx(leg.planned_s, rel=0.005)
        assert leg.planned_s == pytest.approx(want, rel=0.03)
        assert leg.planned_s >= still - 1e-6  # a tailwind leg holds its commanded speed
    _check_stub_energy(sc, cm)


def _check_stub_energy(sc, cm) -> None:
    from mavferry.mission.items import mavlink as M
    from mavferry.mission.items import to_wire
    from sitl_stub.autopilot import Autopilot
    from sitl_stub.clock import SimClock
    from sitl_stub.vehicle import Vehicle

    model = scenario_flight(sc, "multicopter")
    plan = timeline(cm.mission, speed_m_s=sc.uav.speed_m_s, flight=model)
    calm = timeline(cm.mission, speed_m_s=sc.uav.speed_m_s, flight=model.with_wind(CALM))
    v = Vehicle(sc.home_lat_deg, sc.home_lon_deg, 0.0, speed_m_s=sc.uav.speed_m_s,
                climb_m_s=2.5, kinematics="multicopter", profile=sc.vehicle, wind=sc.wind)  # fmt: skip
    Autopilot(v, SimClock(0.0, 0.0), lambda m: None)
    v.mission = to_wire(cm.mission)
    assert v.set_mode(M.COPTER_MODE_GUIDED) is None and v.arm() is None
    assert v.set_mode(M.COPTER_MODE_AUTO) is None and v.start_mission() is None
    t = 0.0
    while t < 5000 and (v.armed or t == 0.0):
        t += 5.0
        v.advance_to(t)
    assert v.battery.consumed_wh == pytest.approx(plan.energy_wh, rel=0.02)
    assert plan.energy_wh > 1.1 * calm.energy_wh


def test_wind_vehicle_reads_the_stubs_wind_message():
    from mavferry.link.stub import LocalStub
    from mavferry.pipeline.wind import read_vehicle_wind, vehicle_wind
    from mavferry.timing.flight import flight_model

    with LocalStub(speedup=0, flight=flight_model("multicopter", wind=_wind(5.0, 250.0))) as stub:
        got = vehicle_wind(stub.url)
    assert got.speed_m_s == pytest.approx(5.0) and got.from_deg == pytest.approx(250.0)
    assert got.source == "vehicle"

    class Calm:  # what ArduCopter SITL sends in any wind: WIND direction -180, speed 0
        url, wind = "tcp:x", None

        def command(self, *args: float) -> None:
            self.wind = (-180.0, 0.0)

        def pump(self, timeout: float) -> None:
            pass

    with pytest.raises(Exception) as exc:
        read_vehicle_wind(Calm(), wait_s=0.1)  # type: ignore[arg-type]
    assert "0 m/s" in str(exc.value) and "--wind SPEED@FROM" in str(exc.value)


def test_cli_json_carries_the_planned_wind(capsys, tmp_path):
    code, out, err = _cli(["evaluate", "network1", "--route", "A,B,C,D,C,B", "--kinematics",
                           "multicopter", "--wind", "4@90", "--json", "--sim-laps", "10"],
                          capsys)  # fmt: skip
    assert code == 0, err
    data = json.loads(out)
    assert data["wind"]["speed_m_s"] == 4.0 and data["wind"]["from_deg"] == 90.0
    code, out, err = _cli(["evaluate", "network1", "--route", "A,B,C,D,C,B", "--wind", "4@90",
                           "--json", "--sim-laps", "10"], capsys)  # fmt: skip
    assert code == 0 and "only the energy figures see it" in err
    wp = tmp_path / "m.waypoints"
    code, out, err = _cli(["compile", "network1", "--route", "A,B,C,D,C,B", "-o", str(wp),
                           "--kinematics", "multicopter", "--wind", "8@any", "--json"], capsys)  # fmt: skip
    assert code == 0, err
    data = json.loads(out)
    assert data["wind"]["any_direction"] is True and data["wind"]["from_deg"] is None


def test_sorties_keep_their_reserve_in_the_planned_wind(network1):
    """A 5 Ah pack on network1 at 10 m/s: the sorties planned in 8 m/s from the north cost
    more and still leave the reserve (planned in that wind); from the east no sortie fits
    (the upwind leg to C alone is dear), refused in one line."""
    from mavferry.mission.sorties import EnergyError, items_energy_wh, plan_sorties

    sc = dataclasses.replace(
        network1,
        uav=dataclasses.replace(network1.uav, speed_m_s=10.0),
        vehicle=VehicleProfile(battery_mah=5000),
    )
    route = Route.parse("A,B,C,D,C,B")
    calm = plan_sorties(sc, route, laps=2, flight=scenario_flight(sc, "multicopter"))
    north = dataclasses.replace(sc, wind=_wind(8.0, 0.0))
    windy = plan_sorties(north, route, laps=2, flight=scenario_flight(north, "multicopter"))
    usable = sc.vehicle.usable_wh
    assert usable is not None
    for s in windy.sorties:
        # the sortie's energy, on its own mission in the planned wind, within the usable pack
        again = items_energy_wh(s.compiled.mission, north, north.vehicle)
        assert again == pytest.approx(s.energy_wh, rel=1e-6) and again <= usable
    assert windy.energy_wh > 1.15 * calm.energy_wh
    with pytest.raises(EnergyError) as exc:
        east = dataclasses.replace(sc, wind=_wind(8.0, 90.0))
        plan_sorties(east, route, laps=2, flight=scenario_flight(east, "multicopter"))
    assert "\n" not in str(exc.value) and "50.40 Wh usable" in str(exc.value)


def test_validate_refuses_a_wind_it_cannot_fly_before_anything_starts(network1, tmp_path, capsys):
    from mavferry.mission.formats import write_mission

    model = scenario_flight(network1, "multicopter")
    wp = tmp_path / "n1.waypoints"
    write_mission(compile_mission(network1, Route.parse("A,B,C,D"), laps=3, flight=model), wp)
    code, out, err = _cli(["validate", "network1", str(wp), "--kinematics", "multicopter",
                           "--wind", "11@270"], capsys)  # fmt: skip
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "refused before take-off" in err and "from 270°" in err and out == ""


RECORDED = sorted((Path(__file__).parent / "data" / "wind").glob("*.json"))


@pytest.mark.parametrize("path", RECORDED, ids=lambda p: p.stem)
def test_the_plan_matches_the_recorded_arducopter_flights(path, tmp_path):
    """The calibration flights of docs/wind.md, recorded on ArduCopter SITL (reached times,
    BATTERY_STATUS): today's plan in each flight's wind keeps the mission time within 2 %
    and the energy within 3 % (the figures of the table; e was fitted on cross15-8at90)."""
    import wind_calibration

    a = wind_calibration.analyse(path, workdir=tmp_path)
    assert a["mission_flown_s"] == pytest.approx(a["mission_planned_s"], rel=0.02)
    assert a["energy_flown_wh"] == pytest.approx(a["energy_planned_wh"], rel=0.03)
    assert all(abs(f / p - 1) < 0.035 for f, p in a["legs"]), a["legs"]
