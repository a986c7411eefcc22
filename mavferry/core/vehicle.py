"""Flight timing of a multicopter: acceleration, corners, holds and the speed cap (issue 7).

Two models share one interface (:data:`Kinematics`):

- ``constant``: the design card's point mass, leg time = d/v, no cap, take-off = alt/climb;
- ``multicopter``: an ArduCopter-like vehicle described by a :class:`VehicleProfile`,
  leg time = d/v_eff + head + tail, where v_eff = min(commanded, cap);
  head = start from hover S0(v) after the take-off, restart R(θ, v) after a hold,
  else post(θ_start); tail = stop F(v) at the last waypoint or a hold (the hold
  itself comes on top), else pre(θ_end).

Corner overhead C(θ, v) (seconds beyond d/v) = a jerk-limited corner-cut law
plus the calibrated residual of the measured ArduCopter table
(``mavferry/data/arducopter_timing.toml``), interpolated in angle, then in speed.
The law: the copter reaches v in T(v) = v/A + A/J when v ≥ A²/J, else 2√(v/J);
a stop costs T/2, a start T/2; at a corner the next leg's start overlaps the
stop by Δ, the longest overlap whose mid-corner position stays within
WPNAV_RADIUS of the waypoint (2·d(Δ/2)·sin(θ/2) ≤ R, d(τ) the distance covered
τ after a start), so C_law = max(0, T − Δ). The residual (the measured minus
the law at the calibration's A, J, R) is what the law misses (attitude and yaw
response); it is independent of WPNAV_ACCEL/JERK in the issue's figures and is
scaled by ``airframe_overhead`` (1 = the measured quad, 0 = an ideal point mass).
The same split applies to start (S0 = T/2 + residual) and stop (F = T/2 + residual).
``pre`` = 45 % of C falls before MISSION_ITEM_REACHED, ``post`` = 55 % after.

With accel, jerk, climb acceleration and cap unbounded and no airframe
overhead or take-off delay (:meth:`VehicleProfile.point_mass`) the multicopter
model gives the constant model's times exactly. Not covered by the
calibration: legs too short to reach cruise (the speed is lowered until a full
start and stop fit the leg), wind, spline waypoints, altitude changes on a leg.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any, Literal

import numpy as np

Kinematics = Literal["constant", "multicopter"]
KINEMATICS: tuple[Kinematics, ...] = ("constant", "multicopter")


@cache
def calibration() -> dict[str, Any]:
    """The measured ArduCopter tables (``mavferry/data/arducopter_timing.toml``)."""
    text = resources.files("mavferry").joinpath("data/arducopter_timing.toml").read_text()
    return tomllib.loads(text)


def check_kinematics(name: str) -> Kinematics:
    """``name`` as a :data:`Kinematics` (ValueError naming the choices otherwise)."""
    if name == "constant":
        return "constant"
    if name == "multicopter":
        return "multicopter"
    raise ValueError(f"kinematics {name!r} must be one of: {', '.join(KINEMATICS)}")


def ramp_s(speed_m_s: float, accel_m_s2: float, jerk_m_s3: float) -> float:
    """T(v): time of a jerk-limited acceleration from hover to ``speed_m_s`` (s)."""
    v, a, j = speed_m_s, accel_m_s2, jerk_m_s3
    if v <= 0:
        return 0.0
    if math.isinf(j):
        return 0.0 if math.isinf(a) else v / a
    if math.isinf(a) or v < a * a / j:
        return 2.0 * math.sqrt(v / j)
    return v / a + a / j


def _time_to_cover_s(dist_m: float, accel_m_s2: float, jerk_m_s3: float) -> float:
    """τ at which a start from hover has covered ``dist_m`` (jerk phase, then constant accel)."""
    a, j = accel_m_s2, jerk_m_s3
    t_j = 0.0 if math.isinf(j) else (math.inf if math.isinf(a) else a / j)
    d_j = j * t_j**3 / 6.0 if t_j > 0 and math.isfinite(t_j) else 0.0
    if dist_m <= d_j or math.isinf(t_j):
        return (6.0 * dist_m / j) ** (1.0 / 3.0)
    v_j = j * t_j**2 / 2.0 if t_j > 0 else 0.0
    rest = dist_m - d_j  # v_j x + a x² / 2 = rest
    x = (-v_j + math.sqrt(v_j * v_j + 2.0 * a * rest)) / a
    return t_j + x


def corner_law_s(
    theta_deg: float, speed_m_s: float, accel_m_s2: float, jerk_m_s3: float, radius_m: float
) -> float:
    """The jerk-limited corner-cut law C_law(θ, v) = max(0, T − Δ) (module docstring)."""
    t = ramp_s(speed_m_s, accel_m_s2, jerk_m_s3)
    if t == 0.0:
        return 0.0
    half = math.sin(math.radians(min(abs(theta_deg), 180.0)) / 2.0)
    if half < 1e-12 or math.isinf(radius_m):
        return 0.0
    overlap = 2.0 * _time_to_cover_s(radius_m / (2.0 * half), accel_m_s2, jerk_m_s3)
    return max(0.0, t - min(t, overlap))


def _interp_speed(speed_m_s: float, speeds: list[float], values: list[float]) -> float:
    """Linear in speed between the table's columns, to 0 at v = 0, flat above the last."""
    xs = [0.0, *speeds]
    ys = [0.0, *values]
    return float(np.interp(speed_m_s, xs, ys))


@cache
def _corner_residual() -> tuple[list[float], list[float], np.ndarray]:
    cal = calibration()
    c, base = cal["corner"], cal["calibration"]
    speeds, angles = c["speeds_m_s"], c["angles_deg"]
    table = np.array(c["overhead_s"], dtype=float)
    law = np.array(
        [
            [
                corner_law_s(th, v, base["accel_m_s2"], base["jerk_m_s3"], base["radius_m"])
                for v in speeds
            ]
            for th in angles
        ]
    )
    return speeds, angles, table - law


def corner_residual_s(theta_deg: float, speed_m_s: float) -> float:
    """Measured minus law at the calibration, interpolated in angle, then in speed."""
    speeds, angles, resid = _corner_residual()
    th = min(abs(theta_deg), 180.0)
    per_speed = [float(np.interp(th, angles, resid[:, k])) for k in range(len(speeds))]
    return _interp_speed(speed_m_s, speeds, per_speed)


def _start_stop_residual_s(speed_m_s: float, key: str) -> float:
    cal = calibration()
    base, ss = cal["calibration"], cal["start_stop"]
    speeds = ss["speeds_m_s"]
    resid = [
        m - ramp_s(v, base["accel_m_s2"], base["jerk_m_s3"]) / 2.0
        for v, m in zip(speeds, ss[key], strict=True)
    ]
    return _interp_speed(speed_m_s, speeds, resid)


def _restart_yaw_s(theta_deg: float) -> float:
    """Restart after a hold minus the start from hover, at the table's speed (the yaw)."""
    cal = calibration()
    r, ss = cal["restart"], cal["start_stop"]
    s0 = float(np.interp(r["speed_m_s"], ss["speeds_m_s"], ss["start_s"]))
    return float(np.interp(min(abs(theta_deg), 180.0), r["angles_deg"], r["start_s"]) - s0)


def cap_from_angle_m_s(angle_max_deg: float) -> float:
    """Cruise cap at ANGLE_MAX: v = v30·(tan a / tan 30°)^p through the 30° and 45° figures,
    flat at the frame's most (70° figure) above the knee (~52°, throttle headroom)."""
    sc = calibration()["speed_cap"]
    (a0, a1, _), (v0, v1, v_max) = sc["angle_max_deg"], sc["speed_m_s"]
    if angle_max_deg >= 90.0:
        return float(v_max)
    t0, t1 = math.tan(math.radians(a0)), math.tan(math.radians(a1))
    p = math.log(v1 / v0) / math.log(t1 / t0)
    return float(min(v_max, v0 * (math.tan(math.radians(angle_max_deg)) / t0) ** p))


#: The ArduCopter SITL quad's figures (issue 16, measured at 12.6 V on the `+` model).
SITL_BATTERY_V = 12.6
SITL_HOVER_A = 28.11
#: Take-off to 40 m: 162 mAh over takeoff_s(40) − spool-up = 18.5 s at the defaults.
SITL_TAKEOFF_MAH_40M = 162.0
#: Landing from 40 m (RTL descent 1.5 m/s, 0.5 m/s below 10 m): 313 mAh in 44 s.
SITL_LAND_MAH_40M = 313.0
SITL_CLIMB_POWER_FACTOR = SITL_TAKEOFF_MAH_40M / (SITL_HOVER_A * 18.5 / 3.6)
SITL_LAND_POWER_FACTOR = SITL_LAND_MAH_40M / (SITL_HOVER_A * 44.0 / 3.6)


@dataclass(frozen=True)
class VehicleProfile:
    """A multicopter's timing parameters; the defaults are ArduCopter's (copter.parm)."""

    angle_max_deg: float = 30.0
    """ANGLE_MAX: sets the speed cap unless ``speed_cap_m_s`` is given."""
    speed_cap_m_s: float | None = None
    """An explicit cruise cap (m/s), overriding the one from ANGLE_MAX."""
    accel_m_s2: float = 2.5
    """WPNAV_ACCEL (250 cm/s²)."""
    jerk_m_s3: float = 1.0
    """WPNAV_JERK."""
    radius_m: float = 2.0
    """WPNAV_RADIUS (200 cm): the corner may be cut within it."""
    climb_m_s: float = 2.5
    """WPNAV_SPEED_UP: climb rate of the take-off (and descent rate)."""
    accel_z_m_s2: float = 1.0
    """WPNAV_ACCEL_Z (100 cm/s²): the take-off accelerates and stops at it."""
    takeoff_delay_s: float = 2.8
    """Spool-up and settling at the take-off (fits 21.3 s to 40 m)."""
    airframe_overhead: float = 1.0
    """Scale of the calibrated residuals (attitude/yaw): 1 = the measured quad, 0 = none."""
    # ---- battery and power model (issue 16; defaults = the ArduCopter SITL `+` quad) ----
    battery_mah: float | None = None
    """Pack capacity (mAh); None: no pack declared (energy is reported, nothing is limited)."""
    battery_v: float = SITL_BATTERY_V
    """Nominal pack voltage (V): capacity_wh = battery_mah · battery_v / 1000."""
    reserve_pct: float = 20.0
    """Share of the pack kept in reserve at touchdown (%)."""
    swap_s: float = 120.0
    """Time on the ground between two sorties for a battery swap (s); unused with ``charge_w``."""
    charge_w: float | None = None
    """Charger power into the pack (W): the pack is recharged on the ground instead of swapped,
    the downtime after a sortie = the energy it used / ``charge_w`` (:meth:`downtime_s`)."""
    hover_power_w: float = SITL_HOVER_A * SITL_BATTERY_V
    """Electrical power in hover (W): SITL's quad draws 28.11 A at 12.6 V (354.2 W)."""
    cruise_k2_s2_m2: float = 3.14e-5
    """P(v) = hover_power_w · (1 + k2·v² + k4·v⁴): the v² coefficient ((s/m)²)."""
    cruise_k4_s4_m4: float = 8.46e-6
    """... and the v⁴ coefficient ((s/m)⁴); the fit is within 0.2 % from 5 to 15 m/s."""
    climb_power_factor: float = SITL_CLIMB_POWER_FACTOR
    """Take-off power / hover power, charged over the take-off minus its spool-up
    (fits 162 mAh to 40 m at 12.6 V)."""
    descent_m_s: float = 1.5
    """Landing descent rate above ``land_alt_low_m`` (LAND_SPEED_HIGH = WPNAV_SPEED_DN)."""
    land_speed_m_s: float = 0.5
    """Final descent rate below ``land_alt_low_m`` (LAND_SPEED)."""
    land_alt_low_m: float = 10.0
    """LAND_ALT_LOW: where the descent slows to ``land_speed_m_s``."""
    land_settle_s: float = 4.0
    """Touchdown detection and spool-down after the descent (fits 44 s from 40 m)."""
    land_power_factor: float = SITL_LAND_POWER_FACTOR
    """Landing power / hover power (fits 313 mAh from 40 m at 12.6 V)."""
    rtl_loiter_s: float = 8.5
    """RTL's hover over home before the descent, at hover power: RTL_LOIT_TIME (5 s) and the
    mode's transitions; measured 8.5 s on SITL (RTL reached home → touchdown 52.5 s from 40 m)."""

    @classmethod
    def point_mass(cls) -> VehicleProfile:
        """Unbounded accel, jerk and cap, no overheads: times equal the constant model's."""
        inf = math.inf
        return cls(
            speed_cap_m_s=inf,
            accel_m_s2=inf,
            jerk_m_s3=inf,
            accel_z_m_s2=inf,
            takeoff_delay_s=0.0,
            airframe_overhead=0.0,
        )

    @property
    def cap_m_s(self) -> float:
        """The cruise speed cap (m/s)."""
        if self.speed_cap_m_s is not None:
            return self.speed_cap_m_s
        return cap_from_angle_m_s(self.angle_max_deg)

    def ramp_s(self, speed_m_s: float) -> float:
        """T(v) for this profile (s)."""
        return ramp_s(speed_m_s, self.accel_m_s2, self.jerk_m_s3)

    def cruise_m_s(self, commanded_m_s: float, dist_m: float = math.inf) -> float:
        """v_eff = min(commanded, cap), lowered on a leg too short for a full start and stop."""
        v = min(commanded_m_s, self.cap_m_s)
        if not math.isfinite(dist_m) or v * self.ramp_s(v) <= dist_m:
            return v
        lo, hi = 0.0, v  # v·T(v) grows with v: bisect v·T(v) = dist_m
        for _ in range(60):
            mid = (lo + hi) / 2.0
            lo, hi = (mid, hi) if mid * self.ramp_s(mid) <= dist_m else (lo, mid)
        return lo

    def corner_s(self, theta_deg: float, speed_m_s: float) -> float:
        """C(θ, v): seconds beyond d/v for a waypoint passed with turn angle θ."""
        law = corner_law_s(theta_deg, speed_m_s, self.accel_m_s2, self.jerk_m_s3, self.radius_m)
        return max(0.0, law + self.airframe_overhead * corner_residual_s(theta_deg, speed_m_s))

    def pre_s(self, theta_deg: float, speed_m_s: float) -> float:
        """The share of C(θ, v) before the waypoint is reported reached (45 %)."""
        return calibration()["corner"]["pre_fraction"] * self.corner_s(theta_deg, speed_m_s)

    def post_s(self, theta_deg: float, speed_m_s: float) -> float:
        """The share of C(θ, v) after the waypoint is reported reached (55 %)."""
        pre = calibration()["corner"]["pre_fraction"]
        return (1.0 - pre) * self.corner_s(theta_deg, speed_m_s)

    def corner_speed_m_s(self, theta_deg: float, speed_m_s: float) -> float:
        """Lowest speed in a corner: the measured share of v at 10 m/s, by turn angle."""
        cs = calibration()["corner_speed"]
        share = np.interp(min(abs(theta_deg), 180.0), cs["angles_deg"], cs["min_speed_m_s"])
        return float(share / cs["speed_m_s"] * speed_m_s)

    def start_s(self, speed_m_s: float) -> float:
        """S0(v): seconds beyond d/v to start from hover (after the take-off)."""
        resid = _start_stop_residual_s(speed_m_s, "start_s")
        return max(0.0, self.ramp_s(speed_m_s) / 2.0 + self.airframe_overhead * resid)

    def stop_s(self, speed_m_s: float) -> float:
        """F(v): seconds beyond d/v to come to a full stop at a waypoint."""
        resid = _start_stop_residual_s(speed_m_s, "stop_s")
        return max(0.0, self.ramp_s(speed_m_s) / 2.0 + self.airframe_overhead * resid)

    def restart_s(self, theta_deg: float, speed_m_s: float) -> float:
        """Seconds beyond d/v to restart after a hold: S0 plus the yaw to the new leg."""
        yaw = self.airframe_overhead * _restart_yaw_s(theta_deg)
        return max(0.0, self.start_s(speed_m_s) + yaw)

    def takeoff_s(self, alt_m: float) -> float:
        """Vertical take-off to ``alt_m``: trapezoid at climb rate and WPNAV_ACCEL_Z, + delay."""
        h, v, a = abs(alt_m), self.climb_m_s, self.accel_z_m_s2
        if h == 0:
            return 0.0
        if math.isinf(a):
            move = h / v
        elif h >= v * v / a:
            move = h / v + v / a
        else:
            move = 2.0 * math.sqrt(h / a)
        return move + self.takeoff_delay_s

    # ---- battery and power (issue 16) ----
    @property
    def capacity_wh(self) -> float | None:
        """Pack energy (Wh) at the nominal voltage; None without ``battery_mah``."""
        if self.battery_mah is None:
            return None
        return self.battery_mah * self.battery_v / 1000.0

    @property
    def usable_wh(self) -> float | None:
        """Energy a sortie may use: the pack less the reserve (Wh); None without a pack."""
        cap = self.capacity_wh
        return None if cap is None else cap * (1.0 - self.reserve_pct / 100.0)

    def downtime_s(self, energy_wh: float) -> float:
        """Time on the ground after a sortie that used ``energy_wh``: ``swap_s``, or with
        ``charge_w`` the time to put that energy back (s; charging losses not modelled)."""
        if self.charge_w is None:
            return self.swap_s
        return max(0.0, energy_wh) * 3600.0 / self.charge_w

    @property
    def downtime_words(self) -> str:
        """``120 s swaps`` or ``charging at 500 W``."""
        if self.charge_w is None:
            return f"{self.swap_s:g} s swaps"
        return f"charging at {self.charge_w:g} W"

    def cruise_power_w(self, speed_m_s: float) -> float:
        """P(v) = hover_power_w · (1 + k2·v² + k4·v⁴): steady level flight at ``speed_m_s`` (W)."""
        v2 = speed_m_s * speed_m_s
        return self.hover_power_w * (
            1.0 + self.cruise_k2_s2_m2 * v2 + self.cruise_k4_s4_m4 * v2 * v2
        )

    def takeoff_energy_j(self, alt_m: float) -> float:
        """Energy of the take-off to ``alt_m`` (J): climb power over the take-off less spool-up."""
        if alt_m == 0:
            return 0.0
        moving = max(0.0, self.takeoff_s(alt_m) - self.takeoff_delay_s)
        return self.climb_power_factor * self.hover_power_w * moving

    def land_s(self, alt_m: float) -> float:
        """ArduCopter's landing from ``alt_m`` (s): ``descent_m_s`` down to ``land_alt_low_m``,
        then ``land_speed_m_s``, then ``land_settle_s`` (44 s from 40 m at the defaults)."""
        h = abs(alt_m)
        if h == 0:
            return 0.0
        low = min(h, self.land_alt_low_m)
        return (h - low) / self.descent_m_s + low / self.land_speed_m_s + self.land_settle_s

    def land_energy_j(self, alt_m: float) -> float:
        """Energy of the landing from ``alt_m`` (J)."""
        return self.land_power_factor * self.hover_power_w * self.land_s(alt_m)

    def rtl_end_s(self, alt_m: float) -> float:
        """RTL from arrival over home to touchdown (s): the loiter, then the landing."""
        return self.rtl_loiter_s + self.land_s(alt_m) if alt_m else 0.0

    def rtl_end_energy_j(self, alt_m: float) -> float:
        """Energy of RTL from arrival over home to touchdown (J)."""
        if not alt_m:
            return 0.0
        return self.hover_power_w * self.rtl_loiter_s + self.land_energy_j(alt_m)

    def head_s(self, speed_m_s: float, theta_deg: float | None, *, stopped: bool) -> float:
        """Head of a leg: S0 from hover (θ None), R(θ) after a hold, else post(θ)."""
        if stopped:
            return (
                self.start_s(speed_m_s)
                if theta_deg is None
                else self.restart_s(theta_deg, speed_m_s)
            )
        return 0.0 if theta_deg is None else self.post_s(theta_deg, speed_m_s)

    def tail_s(self, speed_m_s: float, theta_deg: float | None) -> float:
        """Tail of a leg: F when it ends in a stop (θ None), else pre(θ_end)."""
        return self.stop_s(speed_m_s) if theta_deg is None else self.pre_s(theta_deg, speed_m_s)

    def leg_s(
        self,
        dist_m: float,
        speed_m_s: float,
        *,
        head_theta_deg: float | None,
        stopped: bool,
        tail_theta_deg: float | None,
    ) -> float:
        """Duration of one multicopter leg (s), reach to reach, holds excluded: d/v_eff + head +
        tail (module docstring). ``stopped`` says the vehicle starts it from hover (after the
        take-off when ``head_theta_deg`` is None, after a hold otherwise); ``tail_theta_deg``
        None means it stops at the end (a hold, the last waypoint)."""
        v = self.cruise_m_s(speed_m_s, dist_m)
        if v <= 0:
            return 0.0
        head = self.head_s(v, head_theta_deg, stopped=stopped)
        return dist_m / v + head + self.tail_s(v, tail_theta_deg)


def turn_deg(az_in_deg: float, az_out_deg: float) -> float:
    """Turn angle between a travel direction and the next (0 = straight on, 180 = reversal)."""
    return abs((az_out_deg - az_in_deg + 180.0) % 360.0 - 180.0)


__all__ = [
    "KINEMATICS",
    "Kinematics",
    "VehicleProfile",
    "calibration",
    "cap_from_angle_m_s",
    "check_kinematics",
    "corner_law_s",
    "ramp_s",
    "turn_deg",
]
