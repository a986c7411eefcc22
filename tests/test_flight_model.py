"""The flight model (issue 22): one object per run, two implementations, one place a leg is timed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mavferry.core import geo
from mavferry.core.route import Route
from mavferry.core.vehicle import VehicleProfile
from mavferry.dtn.metrics import analytic_ad, lower_bound_s
from mavferry.timing.flight import (
    ConstantFlight,
    MulticopterFlight,
    flight_model,
    flight_or_constant,
    scenario_flight,
)
from mavferry.timing.legs import FlightState

ROUTE = Route.parse("A,B,C,D,C,B")


def test_constant_leg_is_distance_over_speed(network1):
    a, b = network1.nodes[0], network1.nodes[1]
    leg = ConstantFlight(network1.vehicle).leg(
        FlightState(), (a.lat_deg, a.lon_deg), (b.lat_deg, b.lon_deg), 20.0, next_wp=None
    )
    d = geo.distance_m(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)
    assert leg.duration_s == pytest.approx(d / 20.0, rel=1e-12) and leg.end.stopped


def test_point_mass_multicopter_times_every_leg_and_cycle_as_constant(network1):
    pm, const = MulticopterFlight(VehicleProfile.point_mass()), ConstantFlight(network1.vehicle)
    assert pm.durations_s(network1, ROUTE) == pytest.approx(const.durations_s(network1, ROUTE))
    assert pm.ad(network1, ROUTE) == pytest.approx(analytic_ad(network1, ROUTE), rel=1e-12)
    a, b, c = ((n.lat_deg, n.lon_deg) for n in network1.nodes[:3])
    for state in (FlightState(), FlightState(False, 90.0, 40.0)):
        assert pm.leg(state, a, b, 20.0, next_wp=c).duration_s == pytest.approx(
            const.leg(state, a, b, 20.0, next_wp=c).duration_s, rel=1e-12
        )


def test_the_real_quad_is_slower_and_the_bound_holds(network1):
    mc = scenario_flight(network1, "multicopter")
    assert mc.kinematics == "multicopter" and mc.profile == network1.vehicle
    assert mc.lap_s(network1, ROUTE) > 2 * ConstantFlight(network1.vehicle).lap_s(network1, ROUTE)
    assert mc.lower_bound_s(network1) <= mc.ad(network1, ROUTE)
    assert ConstantFlight(network1.vehicle).lower_bound_s(network1) == pytest.approx(
        lower_bound_s(network1)
    )


def test_one_default_and_a_clear_refusal(network1):
    assert flight_or_constant(network1, None) == ConstantFlight(network1.vehicle)
    mc = MulticopterFlight(network1.vehicle)
    assert flight_or_constant(network1, mc) is mc
    with pytest.raises(ValueError, match="must be one of: constant, multicopter"):
        flight_model("warp")


def test_models_are_values_and_cache_keys(network1):
    a = flight_model("multicopter", VehicleProfile(radius_m=5.0))
    b = MulticopterFlight(VehicleProfile(radius_m=5.0))
    assert a == b and hash(a) == hash(b) and a.cycles(network1) is b.cycles(network1)
    wider = a.with_profile(dataclasses.replace(a.profile, radius_m=9.0))
    assert wider.kinematics == "multicopter" and wider != a
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.profile = VehicleProfile()  # type: ignore[misc]


def test_energy_follows_the_multicopter_timing_whatever_the_plan(network1):
    sc = dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=5000))
    const, mc = ConstantFlight(sc.vehicle), MulticopterFlight(sc.vehicle)
    assert const.energy == mc
    e_c, e_m = const.cycle_energy(sc, ROUTE), mc.cycle_energy(sc, ROUTE)
    assert e_c == e_m and e_m.lap_s == pytest.approx(mc.lap_s(sc, ROUTE))
    legs = mc.cycle_leg_energy_wh(sc, ROUTE)
    assert np.all(legs > 0) and float(legs.sum()) == pytest.approx(e_m.lap_wh)
