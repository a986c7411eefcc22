"""The vectorised corner costs (issue 28) equal the scalar laws of core/vehicle.py, and a
cycle's durations computed per visited corner equal the N³ tensors' look-up."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mavferry.core.scenario import random_scenario
from mavferry.core.vehicle import VehicleProfile, turn_deg
from mavferry.timing import corners
from mavferry.timing.flight import CycleTimes, MulticopterFlight

PROFILES = [
    VehicleProfile(),
    VehicleProfile(accel_m_s2=1.0, jerk_m_s3=0.5, radius_m=5.0, airframe_overhead=0.5),
    VehicleProfile(accel_m_s2=6.0, jerk_m_s3=20.0, radius_m=0.5),
    VehicleProfile.point_mass(),
]


@pytest.mark.parametrize("profile", PROFILES, ids=range(len(PROFILES)))
def test_array_costs_equal_the_scalar_laws(profile):
    rng = np.random.default_rng(0)
    theta = np.concatenate([[0.0, 1e-9, 45.0, 90.0, 179.99, 180.0], rng.uniform(0, 180, 200)])
    speed = rng.choice([0.5, 3.0, 7.5, 10.0, 14.2, 25.0], size=theta.shape)
    for name in ("corner_s", "pre_s", "post_s", "restart_s"):
        got = getattr(corners, name)(profile, theta, speed)
        want = [
            getattr(profile, name)(float(t), float(v)) for t, v in zip(theta, speed, strict=True)
        ]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=name)
    for name in ("start_s", "stop_s"):
        got = corners.per_speed(profile, speed, name)
        np.testing.assert_allclose(got, [getattr(profile, name)(float(v)) for v in speed])
    az_in, az_out = rng.uniform(0, 360, 50), rng.uniform(0, 360, 50)
    np.testing.assert_allclose(
        corners.turn_deg(az_in, az_out),
        [turn_deg(float(a), float(b)) for a, b in zip(az_in, az_out, strict=True)],
    )


@pytest.mark.parametrize("hover_s", [0.0, 5.0])
def test_per_corner_durations_equal_the_tensor_lookup(hover_s):
    sc = random_scenario(9, seed=4, span_m=600.0)  # short legs too: lowered cruise speeds
    sc = dataclasses.replace(sc, uav=dataclasses.replace(sc.uav, hover_s=hover_s))
    rng = np.random.default_rng(1)
    routes = [list(rng.permutation(9)) for _ in range(5)] + [[0, 1, 2, 1], [3, 4]]
    lazy = CycleTimes(sc, MulticopterFlight(sc.vehicle))
    eager = CycleTimes(sc, MulticopterFlight(sc.vehicle))
    straight, head, tail = eager.leg_tensors()
    for idx in routes:
        arr = np.asarray(idx)
        prev, nxt, nxt2 = np.roll(arr, 1), np.roll(arr, -1), np.roll(arr, -2)
        want = straight[arr, nxt] + head[prev, arr, nxt] + tail[arr, nxt, nxt2]
        np.testing.assert_allclose(lazy.durations_s(idx), want, rtol=1e-12)
        np.testing.assert_allclose(eager.durations_s(idx), want, rtol=1e-12)
    # the tensor entries themselves, against the scalar laws
    p, v = sc.vehicle, None
    for i, j, k in [(0, 1, 2), (3, 2, 3), (8, 5, 1)]:
        az, arrive, speed, _ = eager._geometry  # straight legs: v_depart = v_arrive
        theta = turn_deg(float(arrive[i, j]), float(az[j, k]))
        v = float(speed[j, k])
        if hover_s:
            assert head[i, j, k] == pytest.approx(p.restart_s(theta, v), rel=1e-12)
        else:
            assert head[i, j, k] == pytest.approx(p.post_s(theta, v), rel=1e-12)


def test_speed_and_start_matrices_equal_the_scalar_laws():
    sc = random_scenario(8, seed=2, span_m=300.0)  # some legs too short for the cruise speed
    times = CycleTimes(sc, MulticopterFlight(sc.vehicle))
    _, _, speed, arrive_speed = times._geometry
    np.testing.assert_array_equal(speed, arrive_speed)  # no zone: every leg is straight
    p, d = sc.vehicle, sc.distance_m
    want = [[p.cruise_m_s(sc.uav.speed_m_s, float(d[j, k])) for k in range(8)] for j in range(8)]
    np.testing.assert_array_equal(speed, want)
    assert len(np.unique(speed)) > 2  # the short legs were lowered
    start = times.start_tensor()
    for j in range(8):
        for k in range(8):
            assert start[j, k] == (p.start_s(want[j][k]) if j != k else 0.0)
