"""The multicopter timing model against the ArduCopter SITL figures of issue 7."""

from __future__ import annotations

import itertools
import math

import pytest

from mavferry.core.vehicle import VehicleProfile, ramp_s, turn_deg

P = VehicleProfile()

# issue 7, "Corner overhead C(θ, v)": θ → (5, 10, 15 m/s), seconds beyond d/v
CORNER = {
    0: (0.0, 0.0, 0.0),
    15: (0.0, 0.0, 1.27),
    30: (0.0, 0.80, 2.88),
    45: (0.0, 1.52, 3.66),
    60: (0.0, 2.03, 4.15),
    90: (0.48, 2.65, 4.78),
    120: (0.90, 3.11, 5.27),
    135: (1.06, 3.32, 5.50),
    160: (1.35, 3.76, 5.95),
    180: (1.55, 3.88, 6.07),
}
SPEEDS = (5.0, 10.0, 15.0)


def close(got: float, want: float, rel: float = 0.02, abs_s: float = 0.0) -> bool:
    return abs(got - want) <= max(rel * abs(want), abs_s, 1e-9)


@pytest.mark.parametrize("theta", sorted(CORNER))
def test_corner_table_within_2_percent(theta):
    for v, want in zip(SPEEDS, CORNER[theta], strict=True):
        assert close(P.corner_s(theta, v), want), (theta, v)


def test_corner_split_45_55():
    for theta in (30, 90, 180):
        c = P.corner_s(theta, 10.0)
        assert P.pre_s(theta, 10.0) == pytest.approx(0.45 * c)
        assert P.post_s(theta, 10.0) == pytest.approx(0.55 * c)
    # a leg between two different corners: post(θ_start) + pre(θ_end)
    t = P.leg_s(500.0, 10.0, head_theta_deg=90, stopped=False, tail_theta_deg=30)
    assert t == pytest.approx(50.0 + 0.55 * 2.65 + 0.45 * 0.80, abs=0.02)


def test_corner_grows_with_angle_and_speed():
    for v in (3.0, 7.0, 12.0, 17.0):
        cs = [P.corner_s(th, v) for th in range(0, 181, 5)]
        assert all(b >= a - 0.02 for a, b in itertools.pairwise(cs))
    assert P.corner_s(90, 0.0) == 0.0


def test_start_stop_hold_takeoff():
    for v, s0, f in zip(SPEEDS, (2.93, 4.11, 5.24), (2.27, 3.30, 4.31), strict=True):
        assert close(P.start_s(v), s0) and close(P.stop_s(v), f)
    for theta, want in ((0, 3.80), (90, 4.12), (180, 4.40)):
        assert close(P.restart_s(theta, 10.0), want)
    assert close(P.takeoff_s(40.0), 21.3)
    # a 5 s hold, net against flying through: 5 + F + S0(θ) − C(θ)
    d = 500.0
    through = P.leg_s(d, 10.0, head_theta_deg=90, stopped=False, tail_theta_deg=90)
    held = P.leg_s(d, 10.0, head_theta_deg=90, stopped=True, tail_theta_deg=None)
    assert held + 5.0 - through == pytest.approx(5 + 3.30 + 4.12 - 2.65, abs=0.1)


def test_speed_cap():
    assert close(VehicleProfile().cap_m_s, 10.05)
    assert close(VehicleProfile(angle_max_deg=45).cap_m_s, 14.82)
    assert close(VehicleProfile(angle_max_deg=70).cap_m_s, 17.89)
    assert VehicleProfile(angle_max_deg=60).cap_m_s == pytest.approx(17.89)
    assert VehicleProfile(speed_cap_m_s=7.0).cap_m_s == 7.0
    # the seed's 20 m/s flies at ~10 m/s: constant velocity is ~50 % short
    t_mc = P.leg_s(1000.0, 20.0, head_theta_deg=0, stopped=False, tail_theta_deg=0)
    assert t_mc == pytest.approx(1000 / 10.05, rel=0.01)


def test_parameter_variants_of_the_issue():
    """WPNAV_RADIUS 10 m at 10 m/s; ACCEL 500 (and JERK 5) at 15 m/s, θ = 45/90/135/180°."""
    angles = (45, 90, 135, 180)
    r10 = VehicleProfile(radius_m=10.0)
    for th, want in zip(angles, (0.0, 0.10, 0.50), strict=False):
        assert close(r10.corner_s(th, 10.0), want, abs_s=0.2)
    assert r10.corner_s(180, 10.0) < P.corner_s(180, 10.0) - 1.5  # measured 2.23: see docs
    a5 = VehicleProfile(accel_m_s2=5.0)
    for th, want in zip(angles, (2.90, 4.03, 4.80, 5.40), strict=True):
        assert close(a5.corner_s(th, 15.0), want, rel=0.03)
    a5j5 = VehicleProfile(accel_m_s2=5.0, jerk_m_s3=5.0)
    for th, want in zip(angles, (1.10, 1.93, 2.58, 3.07), strict=True):
        assert close(a5j5.corner_s(th, 15.0), want, abs_s=0.12)


def test_unbounded_profile_is_the_constant_model():
    pm = VehicleProfile.point_mass()
    for th in (None, 0.0, 37.0, 90.0, 180.0):
        for stopped in (False, True):
            for tail in (None, 0.0, 120.0):
                args = dict(head_theta_deg=th, stopped=stopped, tail_theta_deg=tail)
                for v in (5.0, 20.0, 45.0):
                    assert pm.leg_s(734.0, v, **args) == pytest.approx(734.0 / v, rel=1e-12)
    assert pm.takeoff_s(40.0) == pytest.approx(40.0 / 2.5)
    # converging: huge but finite accel and jerk
    big = VehicleProfile(speed_cap_m_s=math.inf, accel_m_s2=1e6, jerk_m_s3=1e9, airframe_overhead=0)
    assert big.corner_s(180, 20.0) < 1e-3 and big.start_s(20.0) < 1e-3


def test_ramp_and_short_legs():
    assert ramp_s(10.0, 2.5, 1.0) == pytest.approx(6.5)  # v/A + A/J
    assert ramp_s(5.0, 2.5, 1.0) == pytest.approx(2 * math.sqrt(5.0))  # 2√(v/J)
    v = P.cruise_m_s(10.0, 30.0)  # too short to reach cruise
    assert v < 10.0 and v * P.ramp_s(v) == pytest.approx(30.0, rel=1e-6)


def test_turn_angle():
    assert turn_deg(0, 90) == 90 and turn_deg(350, 10) == pytest.approx(20)
    assert turn_deg(90, 270) == 180 and turn_deg(10, 10) == 0
