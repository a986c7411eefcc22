"""Wind refusals on every leg a plan may fly (review of issue 23): the vehicle's own cap after
``--connect``, legs bent around zones, legs to and from home, and no leg ever timed as 0 s."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from test_wind import _cli

from mavferry.core.route import Route
from mavferry.core.scenario import load_scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.core.wind import make_wind
from mavferry.mission.compiler import compile_mission
from mavferry.timing import wind as windlaw
from mavferry.timing.detour import leg_parts
from mavferry.timing.flight import MulticopterFlight, scenario_flight
from mavferry.timing.legs import FlightState
from mavferry.timing.wind import WindRefusal

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def _wind(speed: float, from_deg: float):
    return make_wind(speed, from_deg, source="option", where="test")


def _straight_worst_m_s(sc, cap: float) -> float:
    """The slowest g_max over the straight node-to-node tracks alone (what was checked)."""
    az = windlaw.azimuths_deg(sc)
    return min(
        windlaw.max_ground_speed_m_s(cap, sc.wind, float(az[i, j]))
        for i in range(sc.n)
        for j in range(sc.n)
        if i != j
    )


def test_a_leg_to_home_below_the_minimum_is_refused(network1):
    """Home 600 m south of B, 9.4 m/s from the south: every node-to-node leg flies at 4 m/s
    or more, but B→home is a 9.4 m/s headwind against a 10.05 m/s cap (0.65 m/s)."""
    sc = dataclasses.replace(
        network1, home_lat_deg=41.2955, home_lon_deg=-7.745224, wind=_wind(9.4, 180.0)
    )
    cap = sc.vehicle.cap_m_s
    assert _straight_worst_m_s(sc, cap) > 4.0
    b_home = windlaw.max_ground_speed_m_s(cap, sc.wind, 180.0)
    assert b_home == pytest.approx(cap - 9.4, abs=0.01) and b_home < 1.0
    with pytest.raises(WindRefusal) as exc:
        windlaw.check_legs(sc)
    msg = str(exc.value)
    assert "\n" not in msg and "leg B→home (track 180°)" in msg and "10.05 m/s" in msg
    with pytest.raises(WindRefusal, match="B→home"):
        scenario_flight(sc, "multicopter").ad(sc, [0, 1, 2, 3])


def test_a_bent_segment_below_the_minimum_is_refused():
    """airspace1 in 9.2 m/s from 135°: the straight tracks between nodes all keep 1.07 m/s
    or more, but a segment of a leg bent around the zone heads into the wind (0.85 m/s)."""
    sc = load_scenario(MISSIONS / "airspace1.toml")
    sc = dataclasses.replace(sc, wind=_wind(9.2, 135.0))
    assert sc.geometry is not None
    assert _straight_worst_m_s(sc, sc.vehicle.cap_m_s) >= 1.0
    with pytest.raises(WindRefusal) as exc:
        windlaw.check_legs(sc)
    msg = str(exc.value)
    assert "\n" not in msg and "segment " in msg and "refused before take-off" in msg, msg


def test_calm_and_flyable_winds_still_pass(network1):
    """The wider check refuses nothing it should fly: calm air, and a wind every leg
    (home legs and bent segments included) keeps above the minimum on."""
    windlaw.check_legs(network1)
    windlaw.check_legs(dataclasses.replace(network1, wind=_wind(6.0, 200.0)))
    air = load_scenario(MISSIONS / "airspace1.toml")
    windlaw.check_legs(dataclasses.replace(air, wind=_wind(6.0, 135.0)))


def test_a_bent_segment_the_wind_stops_is_refused_not_dropped():
    """leg_parts timed a segment at speed ≤ 0 as nothing (the leg came out shorter)."""
    sc = load_scenario(MISSIONS / "airspace1.toml")
    wind = _wind(12.0, 135.0)
    with pytest.raises(WindRefusal) as exc:
        leg_parts(sc, sc.vehicle, wind, np.full((sc.n, sc.n), 5.0))
    assert "\n" not in str(exc.value) and "segment " in str(exc.value)


def test_a_leg_the_wind_stops_is_refused_not_timed_as_zero():
    """FlightModel.leg timed a leg at speed ≤ 0 as 0 s."""
    model = MulticopterFlight(VehicleProfile(), _wind(12.0, 270.0))
    start, wp = (41.3, -7.74), (41.3, -7.75)  # due west, into 12 m/s against a 10.05 m/s cap
    with pytest.raises(WindRefusal) as exc:
        model.leg(FlightState(), start, wp, 15.0, next_wp=None)
    msg = str(exc.value)
    assert "\n" not in msg and "headwind 12.0 m/s" in msg and "10.05 m/s" in msg
    east = model.leg(FlightState(), wp, start, 15.0, next_wp=None)  # downwind: timed
    assert east.duration_s > 0 and math.isfinite(east.duration_s)


def test_connect_probe_lower_cap_is_refused_before_anything_flies(
    network1, start_stub, monkeypatch
):
    """The scenario's quad (ANGLE_MAX 30°, 10.05 m/s) flies 8.5 m/s from the east; the vehicle
    probed over --connect has ANGLE_MAX 25° (cap 8.64 m/s): refused before the flight."""
    import mavferry.pipeline.validate as v

    sc = dataclasses.replace(network1, wind=_wind(8.5, 90.0))
    model = scenario_flight(sc, "multicopter")
    cm = compile_mission(sc, Route.parse("A,B,C,D"), laps=3, flight=model)
    stub = start_stub(speedup=0, home=(sc.home_lat_deg, sc.home_lon_deg, 0.0))
    slow = dataclasses.replace(sc.vehicle, angle_max_deg=25.0)
    assert slow.cap_m_s < 8.5 + windlaw.MIN_GROUND_SPEED_M_S
    facts = v.VehicleFacts("test vehicle", True, {"ANGLE_MAX": 2500.0}, slow, ())
    monkeypatch.setattr(v, "probe", lambda *a, **k: facts)
    flown = []

    def fly(*a, **k):
        flown.append(True)
        raise AssertionError("flew a plan the probed vehicle cannot fly")

    monkeypatch.setattr(v, "fly_mission", fly)
    with pytest.raises(WindRefusal) as exc:
        v.validate_mission(
            sc, cm.mission, v.FlyOptions(connect=stub.url, timeout_s=10), flight=model
        )
    assert not flown
    assert "ANGLE_MAX 25°" in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--plan", "p.json", "--wind", "vehicle"], "--wind vehicle reads one autopilot's"),
        (["m.json", "--uavs", "2", "--wind", "vehicle"], "--wind vehicle reads one autopilot's"),
        (["--plan", "p.json", "--wind", " VEHICLE"], "--wind vehicle reads one autopilot's"),
        (["--plan", "p.json", "--wpnav-radius-m", "5"], "--wpnav-radius-m: --plan flies"),
    ],
)
def test_validate_refuses_options_it_would_not_honour(extra, says, capsys, tmp_path):
    """Before, --wind vehicle was dropped for the scenario's wind with --plan/--uavs, and
    --wpnav-radius-m ignored with --plan: now one line, exit 2, nothing read or flown."""
    argv = ["validate", "network1", *[str(tmp_path / x) if x.endswith(".json") else x
                                      for x in extra]]  # fmt: skip
    code, out, err = _cli(argv, capsys)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and says in err, err


@pytest.mark.parametrize("wind", [None, (6.0, 135.0)], ids=["calm", "6@135"])
def test_a_bent_legs_energy_is_its_segments(wind):
    """cycle_leg_energy_wh charged a bent leg at the straight leg's speed and track; now
    Σ P(v_air,r)·s_r/v_r over its segments (each v_r its own v_eff in the wind) and hover
    power over the rest of the leg's duration, computed here from the turn points."""
    from mavferry.core import geo

    sc = load_scenario(MISSIONS / "airspace1.toml")
    if wind is not None:
        sc = dataclasses.replace(sc, wind=_wind(*wind))
    model = scenario_flight(sc, "multicopter")
    p, v0 = sc.vehicle, sc.uav.speed_m_s
    idx = [0, 1, 2, 3, 4, 5]
    got = model.cycle_leg_energy_wh(sc, idx)
    durations = model.durations_s(sc, idx)
    bent = 0
    for k, (j, m) in enumerate(zip(idx, idx[1:] + idx[:1], strict=True)):
        turns = sc.leg_turns(j, m)
        if not turns:
            continue
        bent += 1
        a, b = sc.nodes[j], sc.nodes[m]
        pts = [(a.lat_deg, a.lon_deg), *turns, (b.lat_deg, b.lon_deg)]
        cruise_s = cruise_j = 0.0
        for q, r in itertools.pairwise(pts):
            az, _, s = geo.inverse(*q, *r)
            v = windlaw.cruise_m_s(p, sc.wind, v0, s, az)
            cruise_s += s / v
            cruise_j += windlaw.cruise_power_w(p, sc.wind, v, az) * s / v
        want = (cruise_j + windlaw.hover_power_w(p, sc.wind) * (durations[k] - cruise_s)) / 3600
        assert got[k] == pytest.approx(want, rel=1e-9), (j, m)
    assert bent >= 1


@pytest.mark.parametrize("wind", [None, (6.0, 135.0)], ids=["calm", "6@135"])
def test_the_cycle_energy_matches_the_mission_interpreter_on_bent_legs(wind):
    """The mission interpreter times and charges a bent leg waypoint by waypoint: a lap's
    energy (8 laps less 4, over 4) equals cycle_energy's lap (before: +0.14 % calm, +1.9 %
    in 6 m/s from 135° on airspace1)."""
    from mavferry.mission.sorties import items_energy_wh

    sc = load_scenario(MISSIONS / "airspace1.toml")
    if wind is not None:
        sc = dataclasses.replace(sc, wind=_wind(*wind))
    model = scenario_flight(sc, "multicopter")
    route = Route.parse(",".join(sc.ids))
    e4, e8 = (
        items_energy_wh(compile_mission(sc, route, laps=n, flight=model).mission, sc, sc.vehicle)
        for n in (4, 8)
    )
    lap_wh = model.cycle_energy(sc, route.validate(sc)).lap_wh
    assert lap_wh == pytest.approx((e8 - e4) / 4, rel=1e-9)
