"""The multicopter's corner, start, stop and restart costs on arrays (issue 28).

The same laws as :class:`mavferry.core.vehicle.VehicleProfile`'s scalar methods
(``corner_s``, ``pre_s``, ``post_s``, ``start_s``, ``stop_s``, ``restart_s``: the module
docstring of :mod:`mavferry.core.vehicle` states them), evaluated on numpy arrays so that
a cycle's O(m) corners, or all N³ corners of a scenario, cost one pass instead of a Python
call each (a 200-node scenario's N³ = 8·10⁶ corners took minutes one by one).
What depends on the speed only (the ramp T(v), S0, F and the speed interpolation's
weights) is computed once per distinct speed (a network's legs share the cruise speed
unless they are too short to reach it); what depends on the angle is vectorised.
tests/test_corners.py holds every function equal to its scalar original.
"""

from __future__ import annotations

import math

import numpy as np

from mavferry.core.vehicle import VehicleProfile, _corner_residual, calibration, ramp_s


def _time_to_cover(dist_m: np.ndarray, accel_m_s2: float, jerk_m_s3: float) -> np.ndarray:
    """Array form of :func:`mavferry.core.vehicle._time_to_cover_s` (finite ``dist_m``)."""
    a, j = accel_m_s2, jerk_m_s3
    t_j = 0.0 if math.isinf(j) else (math.inf if math.isinf(a) else a / j)
    d_j = j * t_j**3 / 6.0 if t_j > 0 and math.isfinite(t_j) else 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        jerk_phase = np.cbrt(6.0 * dist_m / j)
        if math.isinf(t_j):
            return jerk_phase
        v_j = j * t_j**2 / 2.0 if t_j > 0 else 0.0
        rest = dist_m - d_j
        x = (-v_j + np.sqrt(v_j * v_j + 2.0 * a * rest)) / a
        return np.where(dist_m <= d_j, jerk_phase, t_j + x)


def _corner_law(theta_deg: np.ndarray, ramp: float, profile: VehicleProfile) -> np.ndarray:
    """C_law(θ, v) = max(0, T − min(T, overlap(θ))) with T = T(v) = ``ramp``."""
    if ramp == 0.0 or math.isinf(profile.radius_m):
        return np.zeros(np.shape(theta_deg))
    half = np.sin(np.radians(np.minimum(np.abs(theta_deg), 180.0)) / 2.0)
    straight = half < 1e-12
    reach = profile.radius_m / (2.0 * np.where(straight, 1.0, half))
    overlap = 2.0 * _time_to_cover(reach, profile.accel_m_s2, profile.jerk_m_s3)
    law = np.maximum(0.0, ramp - np.minimum(ramp, overlap))
    return np.where(straight, 0.0, law)


def _speed_interp(speed_m_s: float, speeds: list[float], columns: list[np.ndarray]) -> np.ndarray:
    """Linear in speed between the table's columns (to 0 at v = 0, flat above the last),
    as :func:`mavferry.core.vehicle._interp_speed` does per element (np.interp's formula)."""
    xs = [0.0, *speeds]
    ys = [np.zeros_like(columns[0]), *columns]
    if speed_m_s >= xs[-1]:
        return ys[-1]
    if speed_m_s <= xs[0]:
        return ys[0]
    k = int(np.searchsorted(xs, speed_m_s, side="right")) - 1
    slope = (ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k])
    return slope * (speed_m_s - xs[k]) + ys[k]


def _residual(theta_deg: np.ndarray, speed_m_s: float) -> np.ndarray:
    """:func:`mavferry.core.vehicle.corner_residual_s` at one speed, over angles."""
    speeds, angles, resid = _corner_residual()
    th = np.minimum(np.abs(theta_deg), 180.0)
    per_speed = [np.interp(th, angles, resid[:, k]) for k in range(len(speeds))]
    return _speed_interp(speed_m_s, speeds, per_speed)


def _by_speed(speed_m_s: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """(speed, boolean mask) for each distinct speed."""
    flat = np.asarray(speed_m_s, dtype=float)
    return [(float(v), flat == v) for v in np.unique(flat)]


def corner_s(profile: VehicleProfile, theta_deg: np.ndarray, speed_m_s: np.ndarray) -> np.ndarray:
    """C(θ, v) elementwise (:meth:`VehicleProfile.corner_s`); arrays of one shape."""
    theta = np.asarray(theta_deg, dtype=float)
    out = np.zeros(theta.shape)
    for v, mask in _by_speed(np.broadcast_to(speed_m_s, theta.shape)):
        th = theta[mask]
        law = _corner_law(th, ramp_s(v, profile.accel_m_s2, profile.jerk_m_s3), profile)
        out[mask] = np.maximum(0.0, law + profile.airframe_overhead * _residual(th, v))
    return out


def pre_s(profile: VehicleProfile, theta_deg: np.ndarray, speed_m_s: np.ndarray) -> np.ndarray:
    """The 45 % of C(θ, v) before the waypoint is reported reached (:meth:`~VehicleProfile.pre_s`)."""
    return float(calibration()["corner"]["pre_fraction"]) * corner_s(profile, theta_deg, speed_m_s)


def post_s(profile: VehicleProfile, theta_deg: np.ndarray, speed_m_s: np.ndarray) -> np.ndarray:
    """The 55 % of C(θ, v) after it (:meth:`~VehicleProfile.post_s`)."""
    pre = float(calibration()["corner"]["pre_fraction"])
    return (1.0 - pre) * corner_s(profile, theta_deg, speed_m_s)


def per_speed(profile: VehicleProfile, speed_m_s: np.ndarray, name: str) -> np.ndarray:
    """A speed-only cost (``"start_s"``, ``"stop_s"``) elementwise, once per distinct speed."""
    speed = np.asarray(speed_m_s, dtype=float)
    out = np.zeros(speed.shape)
    method = getattr(profile, name)
    for v, mask in _by_speed(speed):
        out[mask] = method(v)
    return out


def restart_s(profile: VehicleProfile, theta_deg: np.ndarray, speed_m_s: np.ndarray) -> np.ndarray:
    """Restart after a hold, S0 plus the yaw to the new leg (:meth:`~VehicleProfile.restart_s`)."""
    cal = calibration()
    r, ss = cal["restart"], cal["start_stop"]
    s0 = float(np.interp(r["speed_m_s"], ss["speeds_m_s"], ss["start_s"]))
    th = np.minimum(np.abs(np.asarray(theta_deg, dtype=float)), 180.0)
    yaw = profile.airframe_overhead * (np.interp(th, r["angles_deg"], r["start_s"]) - s0)
    start = per_speed(profile, np.broadcast_to(speed_m_s, th.shape), "start_s")
    return np.maximum(0.0, start + yaw)


def turn_deg(az_in_deg: np.ndarray, az_out_deg: np.ndarray) -> np.ndarray:
    """:func:`mavferry.core.vehicle.turn_deg` elementwise."""
    return np.abs((np.asarray(az_out_deg) - np.asarray(az_in_deg) + 180.0) % 360.0 - 180.0)


__all__ = ["corner_s", "per_speed", "post_s", "pre_s", "restart_s", "turn_deg"]
