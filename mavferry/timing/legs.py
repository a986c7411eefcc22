"""Leg durations under a kinematics model: of a mission flown item by item, and of a cycle.

Two users, one rule (:mod:`mavferry.core.vehicle`):

- :func:`waypoint_leg` times one NAV_WAYPOINT leg from the vehicle's
  :class:`FlightState` (stopped or flying through, the direction it arrived in);
  the mission interpreter (:func:`mavferry.mission.interpret.timeline`) and the
  stub autopilot both call it, so a stub flight and its plan agree by construction.
- :class:`CycleTimes` gives the duration of each leg of a cycle flown forever,
  visit completion to visit completion: with ``hover_s == 0`` every node is
  flown through, leg j→k = d/v_eff + post(θ_ijk) + pre(θ_jkl); with a hover
  every visit is a hold, leg j→k = R(θ_ijk) + d/v_eff + F + hover_s. The turn
  angles come from geodesic azimuths. :meth:`CycleTimes.ad` is the analytic AD
  (:func:`mavferry.dtn.metrics.analytic_ad_cycle`) on those durations; under
  ``constant`` it is exactly :func:`mavferry.dtn.metrics.analytic_ad`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np

from mavferry.core import geo
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics, VehicleProfile, leg_s, turn_deg
from mavferry.timing.cycles import analytic_ad_cycle
from mavferry.timing.detour import leg_parts

#: A leg shorter than this (m) is reached at once and leaves the vehicle's state as it was.
DEGENERATE_M = 0.01


@dataclass(frozen=True)
class FlightState:
    """How the vehicle is at the waypoint it just reached (or at the end of the take-off)."""

    stopped: bool = True
    """At a standstill: after the take-off, a hold, or a final stop."""
    arrival_az_deg: float | None = None
    """Direction of travel when it reached the waypoint (None after the take-off)."""
    turn_deg: float | None = None
    """Turn angle of the corner it is flying through (its post part is still due)."""
    after_hold: bool = False


@dataclass(frozen=True)
class LegTiming:
    """One timed leg: duration (reach to reach, hold excluded) and its speed profile."""

    duration_s: float
    dist_m: float
    speed_m_s: float
    """Cruise speed flown (v_eff under multicopter)."""
    head_s: float
    tail_s: float
    head_speed_m_s: float
    """Speed at the start of the leg (0 from a stop, the corner speed flying through)."""
    tail_speed_m_s: float
    end: FlightState


def waypoint_leg(
    kinematics: Kinematics,
    profile: VehicleProfile,
    state: FlightState,
    start: tuple[float, float],
    wp: tuple[float, float],
    speed_m_s: float,
    *,
    next_wp: tuple[float, float] | None,
    hold_s: float = 0.0,
) -> LegTiming:
    """Time the leg from ``start`` (lat, lon) to waypoint ``wp`` at commanded ``speed_m_s``.

    ``next_wp`` is the next waypoint when the vehicle flies through ``wp`` (None:
    it stops there: a hold, the last waypoint, RTL or LAND next).
    """
    az_out, back, dist = geo.inverse(*start, *wp)
    arrival = (back + 180.0) % 360.0
    if dist <= DEGENERATE_M:
        end = FlightState(True, state.arrival_az_deg, None, True) if hold_s > 0 else state
        return LegTiming(0.0, dist, speed_m_s, 0.0, 0.0, 0.0, 0.0, end)
    tail_theta: float | None = None
    if next_wp is not None:
        az_next, _, d_next = geo.inverse(*wp, *next_wp)
        if d_next > DEGENERATE_M:
            tail_theta = turn_deg(arrival, az_next)
    if kinematics == "constant":
        end = FlightState(tail_theta is None, arrival, tail_theta, hold_s > 0)
        v = speed_m_s
        return LegTiming(dist / v, dist, v, 0.0, 0.0, v, v, end)
    head_theta = state.turn_deg
    if state.stopped:
        known = state.after_hold and state.arrival_az_deg is not None
        head_theta = turn_deg(state.arrival_az_deg or 0.0, az_out) if known else None
    v = profile.cruise_m_s(speed_m_s, dist)
    head = profile.head_s(v, head_theta, stopped=state.stopped)
    tail = profile.tail_s(v, tail_theta)
    duration = leg_s(
        kinematics,
        profile,
        dist,
        speed_m_s,
        head_theta_deg=head_theta,
        stopped=state.stopped,
        tail_theta_deg=tail_theta,
    )
    v_head = 0.0 if state.stopped else profile.corner_speed_m_s(state.turn_deg or 0.0, v)
    v_tail = 0.0 if tail_theta is None else profile.corner_speed_m_s(tail_theta, v)
    end = FlightState(tail_theta is None, arrival, tail_theta, hold_s > 0)
    return LegTiming(duration, dist, v, head, tail, v_head, v_tail, end)


@dataclass(frozen=True)
class CycleTimes:
    """Durations of the legs of cycles in ``scenario`` under ``kinematics`` (module doc)."""

    scenario: Scenario
    kinematics: Kinematics = "constant"
    profile: VehicleProfile | None = None
    """None: the scenario's ``[vehicle]`` profile."""

    @property
    def vehicle(self) -> VehicleProfile:
        """The profile in use."""
        return self.profile if self.profile is not None else self.scenario.vehicle

    @cached_property
    def _tensors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, N) time of the straight part; (N, N, N) head and tail costs of leg j→k
        given the node before (i) and after (l): head[i, j, k] and tail[j, k, l]."""
        sc, p = self.scenario, self.vehicle
        n = sc.n
        az, arrive = sc.leg_azimuths_deg  # of the first and last segment of a bent leg
        straight, v_dep, v_arr = leg_parts(sc, p)  # mavferry.timing.detour (issue 24)
        head = np.zeros((n, n, n))
        tail = np.zeros((n, n, n))
        hover = sc.uav.hover_s > 0
        for i in range(n):
            for j in range(n):
                for k in range(n):
                    if i == j or j == k:
                        continue
                    theta = turn_deg(float(arrive[i, j]), float(az[j, k]))
                    v_jk = float(v_dep[j, k])
                    if hover:  # every visit is a hold: restart after it, stop before the next
                        head[i, j, k] = p.restart_s(theta, v_jk)
                        tail[i, j, k] = p.stop_s(float(v_arr[i, j])) + sc.uav.hover_s
                    else:
                        head[i, j, k] = p.post_s(theta, v_jk)
                        tail[i, j, k] = p.pre_s(theta, float(v_arr[i, j]))
        return straight, head, tail

    def leg_tensors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Multicopter parts of a leg j→k for step-by-step users (the env):
        ``straight[j, k]`` = d/v_eff (N×N), ``head[i, j, k]`` (node i before j) and
        ``tail[j, k, l]`` (node l after k), N×N×N; leg = straight + head + tail."""
        return self._tensors

    @cached_property
    def _start(self) -> np.ndarray:
        sc, p = self.scenario, self.vehicle
        v_dep = leg_parts(sc, p)[1]
        n = sc.n
        return np.array(
            [[p.start_s(float(v_dep[k, m])) if k != m else 0.0 for m in range(n)] for k in range(n)]
        )

    def start_tensor(self) -> np.ndarray:
        """``start[k, l]`` (N×N): the head of leg k→l flown first, from hover (S0(v_eff));
        the step-by-step env charges it when the ferry has no previous node."""
        return self._start

    def durations_s(self, idx: Sequence[int]) -> np.ndarray:
        """(m,) duration of leg k of the cycle ``idx``: visit k completes → visit k+1 completes."""
        arr = np.asarray(idx, dtype=np.intp)
        nxt = np.roll(arr, -1)
        if self.kinematics == "constant":
            return np.asarray(self.scenario.leg_time_s[arr, nxt], dtype=float)
        straight, head, tail = self._tensors
        prev, nxt2 = np.roll(arr, 1), np.roll(arr, -2)
        return np.asarray(straight[arr, nxt] + head[prev, arr, nxt] + tail[arr, nxt, nxt2])

    def lap_s(self, idx: Sequence[int]) -> float:
        """Duration of one lap of the cycle (s)."""
        return float(self.durations_s(idx).sum())

    def ad(self, idx: Sequence[int]) -> float:
        """Analytic steady-state AD (s) of the cycle ``idx`` on these durations."""
        return analytic_ad_cycle(self.durations_s(idx), self.scenario.rate_matrix, idx)


@cache
def cycle_times(
    scenario: Scenario, kinematics: Kinematics = "constant", profile: VehicleProfile | None = None
) -> CycleTimes:
    """A cached :class:`CycleTimes` (its turn-angle tensors are built once per scenario)."""
    return CycleTimes(scenario, kinematics, profile)


def lower_bound_under(
    scenario: Scenario, kinematics: Kinematics = "constant", profile: VehicleProfile | None = None
) -> float:
    """Σ λ_ij t_ij / F with t_ij a direct flight: d/v (constant) or d/v_eff (multicopter,
    corners and starts left out, so it stays a bound), plus the hover."""
    if kinematics == "constant":
        t = scenario.leg_time_s
    else:
        p = profile if profile is not None else scenario.vehicle
        t = scenario.distance_m / min(scenario.uav.speed_m_s, p.cap_m_s) + scenario.uav.hover_s
    lam = scenario.rate_matrix
    return float((lam * t).sum() / lam.sum())


def cycle_leg_durations_s(
    scenario: Scenario,
    route: Route | Sequence[int],
    kinematics: Kinematics = "constant",
    profile: VehicleProfile | None = None,
) -> np.ndarray:
    """Durations of the legs of ``route`` flown forever (visit k → visit k+1), in seconds."""
    idx = route.validate(scenario) if isinstance(route, Route) else list(route)
    return cycle_times(scenario, kinematics, profile).durations_s(idx)


def analytic_ad_under(
    scenario: Scenario,
    route: Route,
    kinematics: Kinematics = "constant",
    profile: VehicleProfile | None = None,
) -> float:
    """Analytic steady-state AD (s) of ``route`` under ``kinematics``."""
    return cycle_times(scenario, kinematics, profile).ad(route.validate(scenario))


def lap_time_under(
    scenario: Scenario,
    route: Route,
    kinematics: Kinematics = "constant",
    profile: VehicleProfile | None = None,
) -> float:
    """One lap of ``route`` (s) under ``kinematics``."""
    return cycle_times(scenario, kinematics, profile).lap_s(route.validate(scenario))


__all__ = [
    "DEGENERATE_M",
    "CycleTimes",
    "FlightState",
    "LegTiming",
    "analytic_ad_under",
    "cycle_leg_durations_s",
    "cycle_times",
    "lap_time_under",
    "lower_bound_under",
    "waypoint_leg",
]
