"""The flight model: how long a leg, a lap, a sortie take one vehicle, and what they cost its pack.

One :class:`FlightModel` is built per run (:func:`flight_model`: the scenario's
``[vehicle]``, ``--kinematics``, ``--vehicle FILE`` and, with ``--connect``, the
vehicle's own parameters through :meth:`FlightModel.with_profile`) and passed
down instead of a ``(kinematics, profile)`` pair. Two implementations:

- :class:`ConstantFlight`: the design card's point mass, leg = d/v;
- :class:`MulticopterFlight`: ArduCopter's WPNAV as calibrated in
  :mod:`mavferry.core.vehicle` (speed cap, acceleration, corners, holds).

**The one place a leg is timed** is :meth:`FlightModel.leg` (start, end,
commanded speed, the vehicle's :class:`~mavferry.timing.legs.FlightState`): the
mission interpreter, the stub autopilot and the step tables of the online
simulator call it, and :class:`CycleTimes` (a cycle flown for ever) uses the same
profile methods in closed form. Its energy is :meth:`FlightModel.leg_energy_j`.
A term that changes a leg (wind, a detour around a zone) enters in ``leg`` and in
:meth:`CycleTimes.durations_s`; nothing else times a leg.

Energy always follows the multicopter timing (:attr:`FlightModel.energy`): the
battery belongs to the real vehicle, whatever timing the plan uses.

:class:`CycleTimes` gives the duration of each leg of a cycle flown for ever,
visit completion to visit completion: with ``hover_s == 0`` every node is flown
through, leg j→k = d/v_eff + post(θ_ijk) + pre(θ_jkl); with a hover every visit
is a hold, leg j→k = R(θ_ijk) + d/v_eff + F + hover_s. The turn angles come from
geodesic azimuths. :meth:`CycleTimes.ad` is the analytic AD
(:func:`mavferry.timing.cycles.analytic_ad_cycle`) on those durations; under
``constant`` it is exactly :func:`mavferry.dtn.metrics.analytic_ad`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cache, cached_property
from typing import ClassVar

import numpy as np

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import Kinematics, VehicleProfile, turn_deg
from mavferry.core.wind import CALM, Wind
from mavferry.timing import corners
from mavferry.timing import wind as windlaw
from mavferry.timing.cycles import analytic_ad_cycle
from mavferry.timing.detour import LegParts, leg_parts
from mavferry.timing.energy import J_PER_WH, CycleEnergy, hover_energy_j, leg_energy_j
from mavferry.timing.legs import DEGENERATE_M, FlightState, LegGeometry, LegTiming, leg_geometry


def _idx(scenario: Scenario, route: Route | Sequence[int]) -> list[int]:
    return route.validate(scenario) if isinstance(route, Route) else [int(i) for i in route]


@dataclass(frozen=True)
class FlightModel(ABC):
    """One vehicle's timing and energy (module docstring). Frozen and hashable: a cache key."""

    profile: VehicleProfile
    """The vehicle: speed cap, WPNAV figures, power model, pack."""
    wind: Wind = CALM
    """The wind it flies in (issue 23, :mod:`mavferry.timing.wind`): the multicopter legs are
    flown at the wind's ground speed, and the energy (both models) at the air speed."""
    kinematics: ClassVar[Kinematics]

    # ---- the leg: the one place ----------------------------------------------------
    def leg(
        self,
        state: FlightState,
        start: tuple[float, float],
        wp: tuple[float, float],
        speed_m_s: float,
        *,
        next_wp: tuple[float, float] | None,
        hold_s: float = 0.0,
    ) -> LegTiming:
        """Time the leg from ``start`` (lat, lon) to waypoint ``wp`` at commanded ``speed_m_s``,
        from ``state``; ``next_wp`` is the next waypoint when the vehicle flies through ``wp``
        (None: it stops there: a hold, the last waypoint, RTL or LAND next). A leg shorter
        than :data:`~mavferry.timing.legs.DEGENERATE_M` is reached at once, the state kept."""
        g = leg_geometry(start, wp, next_wp)
        if g.dist_m <= DEGENERATE_M:
            end = FlightState(True, state.arrival_az_deg, None, True) if hold_s > 0 else state
            return LegTiming(0.0, g.dist_m, speed_m_s, 0.0, 0.0, 0.0, 0.0, end, g.az_out_deg)
        end = FlightState(g.tail_theta_deg is None, g.arrival_az_deg, g.tail_theta_deg, hold_s > 0)
        return replace(self._timed(state, g, speed_m_s, end), track_az_deg=g.az_out_deg)

    @abstractmethod
    def _timed(
        self, state: FlightState, g: LegGeometry, speed_m_s: float, end: FlightState
    ) -> LegTiming:
        """The model's law for a leg of geometry ``g`` flown from ``state`` (ending in ``end``)."""

    def leg_energy_j(self, leg: LegTiming) -> float:
        """Energy of one timed leg (J), :func:`mavferry.timing.energy.leg_energy_j`."""
        return leg_energy_j(self.profile, leg, self.wind)

    def hover_energy_j(self, seconds: float) -> float:
        """Energy of a hold (J), at P(w) in wind."""
        return hover_energy_j(self.profile, seconds, self.wind)

    @property
    def wind_factor(self) -> float:
        """P(w) / P_hover: what the wind adds to the take-off, the landing and RTL's loiter."""
        return windlaw.wind_factor(self.profile, self.wind)

    def with_wind(self, wind: Wind) -> FlightModel:
        """The same model in another wind (``[wind]``, ``--wind``)."""
        return replace(self, wind=wind)

    # ---- derived models ---------------------------------------------------------------
    def with_profile(self, profile: VehicleProfile) -> FlightModel:
        """The same timing law for another vehicle (``--vehicle``, parameters read over MAVLink)."""
        return replace(self, profile=profile)

    @property
    def energy(self) -> MulticopterFlight:
        """The model the battery follows: the multicopter timing of this vehicle."""
        return MulticopterFlight(self.profile, self.wind)

    # ---- cycles ------------------------------------------------------------------------
    def cycles(self, scenario: Scenario) -> CycleTimes:
        """The leg durations of cycles of ``scenario`` under this model (cached per scenario)."""
        return _cycle_times(scenario, self)

    def durations_s(self, scenario: Scenario, route: Route | Sequence[int]) -> np.ndarray:
        """Durations of the legs of ``route`` flown for ever (visit k → visit k+1), in seconds."""
        return self.cycles(scenario).durations_s(_idx(scenario, route))

    def lap_s(self, scenario: Scenario, route: Route | Sequence[int]) -> float:
        """One lap of ``route`` (s)."""
        return self.cycles(scenario).lap_s(_idx(scenario, route))

    def ad(self, scenario: Scenario, route: Route | Sequence[int]) -> float:
        """Analytic steady-state AD (s) of ``route`` flown for ever."""
        return self.cycles(scenario).ad(_idx(scenario, route))

    @abstractmethod
    def direct_s(self, scenario: Scenario) -> np.ndarray:
        """(N, N) the shortest time from i to j that any flight takes (a bound: corners and
        starts left out), hover included."""

    def lower_bound_s(self, scenario: Scenario) -> float:
        """Σ λ_ij t_ij / F with t_ij = :meth:`direct_s`: no route delivers a lower AD."""
        lam = scenario.rate_matrix
        return float((lam * self.direct_s(scenario)).sum() / lam.sum())

    # ---- energy of a cycle -----------------------------------------------------------
    def cycle_leg_energy_wh(self, scenario: Scenario, route: Route | Sequence[int]) -> np.ndarray:
        """(m,) energy of leg k of the cycle flown for ever (Wh), on the multicopter durations
        (holds included): cruise power over d/v_eff, hover power over the rest; a leg bent
        around a zone segment by segment, each at its own speed and track
        (:meth:`CycleTimes.bent_cruise`)."""
        p, wind = self.profile, self.wind
        idx = _idx(scenario, route)
        arr = np.asarray(idx, dtype=np.intp)
        nxt = np.roll(arr, -1)
        times = self.energy.cycles(scenario)
        durations = times.durations_s(idx)
        dist = scenario.distance_m[arr, nxt]
        speed = times.cruise_matrix[arr, nxt]
        az = windlaw.azimuths_deg(scenario)[arr, nxt] if not wind.calm else np.zeros(len(arr))
        bent_s, bent_j = (x[arr, nxt] for x in times.bent_cruise())
        hover_w = windlaw.hover_power_w(p, wind)
        out = np.empty(len(arr))
        for k in range(len(arr)):
            d, v = float(dist[k]), float(speed[k])
            if not np.isnan(bent_s[k]):  # a leg bent around a zone: its segments' own cruise
                cruise_s, cruise_j = float(bent_s[k]), float(bent_j[k])
            else:
                cruise_s = d / v if v > 0 else 0.0
                cruise_j = windlaw.cruise_power_w(p, wind, v, float(az[k])) * cruise_s
            lost_s = max(0.0, float(durations[k]) - cruise_s)
            out[k] = (cruise_j + hover_w * lost_s) / J_PER_WH
        return out

    def cycle_energy(self, scenario: Scenario, route: Route | Sequence[int]) -> CycleEnergy:
        """Energy per lap of the cycle and the pack it is drawn from."""
        idx = _idx(scenario, route)
        lap_wh = float(self.cycle_leg_energy_wh(scenario, idx).sum())
        lap_s = self.energy.lap_s(scenario, idx)
        return CycleEnergy(lap_wh, lap_s, self.profile.capacity_wh, self.profile.usable_wh)


@dataclass(frozen=True)
class ConstantFlight(FlightModel):
    """The point mass: every leg d/v at the commanded speed, no cap, no corners."""

    kinematics: ClassVar[Kinematics] = "constant"

    def _timed(
        self, state: FlightState, g: LegGeometry, speed_m_s: float, end: FlightState
    ) -> LegTiming:
        """d / v."""
        v = speed_m_s
        return LegTiming(g.dist_m / v, g.dist_m, v, 0.0, 0.0, v, v, end)

    def direct_s(self, scenario: Scenario) -> np.ndarray:
        """The scenario's ``leg_time_s`` (d/v + hover_s)."""
        return np.asarray(scenario.leg_time_s)


@dataclass(frozen=True)
class MulticopterFlight(FlightModel):
    """ArduCopter's WPNAV: d/v_eff + head + tail (:mod:`mavferry.core.vehicle`)."""

    kinematics: ClassVar[Kinematics] = "multicopter"

    def _timed(
        self, state: FlightState, g: LegGeometry, speed_m_s: float, end: FlightState
    ) -> LegTiming:
        """d/v_eff + head (start, restart after a hold, or the post part of the corner it flies
        through) + tail (a stop, or the pre part of the next corner)."""
        p = self.profile
        tail_theta = g.tail_theta_deg
        head_theta = state.turn_deg
        if state.stopped:
            known = state.after_hold and state.arrival_az_deg is not None
            head_theta = turn_deg(state.arrival_az_deg or 0.0, g.az_out_deg) if known else None
        v = windlaw.cruise_m_s(p, self.wind, speed_m_s, g.dist_m, g.az_out_deg)
        if v <= 0:  # the wind stops the vehicle on this track: refused, never timed as 0 s
            leg = f"of {g.dist_m:.0f} m to the next waypoint"
            raise windlaw.refuse_unflyable(p, self.wind, speed_m_s, g.az_out_deg, leg,
                                           where="the flight model")  # fmt: skip
        head = p.head_s(v, head_theta, stopped=state.stopped)
        tail = p.tail_s(v, tail_theta)
        v_head = 0.0 if state.stopped else p.corner_speed_m_s(state.turn_deg or 0.0, v)
        v_tail = 0.0 if tail_theta is None else p.corner_speed_m_s(tail_theta, v)
        return LegTiming(g.dist_m / v + head + tail, g.dist_m, v, head, tail, v_head, v_tail, end)

    def direct_s(self, scenario: Scenario) -> np.ndarray:
        """d / min(v, cap) + hover_s; in wind each direction at its own ground speed
        (:func:`mavferry.timing.wind.ground_speed_m_s`)."""
        if self.wind.calm:
            v = min(scenario.uav.speed_m_s, self.profile.cap_m_s)
            return np.asarray(scenario.distance_m / v + scenario.uav.hover_s)
        p, w, v0 = self.profile, self.wind, scenario.uav.speed_m_s
        windlaw.check_legs(scenario, p, w)
        az = windlaw.azimuths_deg(scenario)
        g = np.vectorize(lambda a: windlaw.ground_speed_m_s(v0, p.cap_m_s, w, a))(az)
        return np.asarray(scenario.distance_m / g + scenario.uav.hover_s)


def flight_model(
    kinematics: Kinematics | str, profile: VehicleProfile | None = None, wind: Wind = CALM
) -> FlightModel:
    """The model named ``kinematics`` for the vehicle ``profile`` (default: the ArduCopter
    SITL quad's :class:`VehicleProfile`) in ``wind``; ValueError naming the choices for
    another name."""
    p = profile if profile is not None else VehicleProfile()
    if kinematics == "constant":
        return ConstantFlight(p, wind)
    if kinematics == "multicopter":
        return MulticopterFlight(p, wind)
    raise ValueError(f"kinematics {kinematics!r} must be one of: constant, multicopter")


def scenario_flight(
    scenario: Scenario,
    kinematics: Kinematics | str = "constant",
    vehicle: VehicleProfile | None = None,
) -> FlightModel:
    """The run's model: ``kinematics`` for ``vehicle`` (``--vehicle FILE``, or the profile read
    from the autopilot), default the scenario's ``[vehicle]``, in the scenario's wind
    (``[wind]`` or ``--wind``). Built once, passed down."""
    return flight_model(
        kinematics, vehicle if vehicle is not None else scenario.vehicle, scenario.wind
    )


def flight_or_constant(scenario: Scenario, flight: FlightModel | None) -> FlightModel:
    """``flight``, or (None) the constant model of the scenario's ``[vehicle]``: the one default
    of every caller that may be given no model."""
    return flight if flight is not None else ConstantFlight(scenario.vehicle, scenario.wind)


@dataclass(frozen=True)
class CycleTimes:
    """Durations of the legs of cycles in ``scenario`` under ``model`` (module docstring)."""

    scenario: Scenario
    model: FlightModel

    @property
    def vehicle(self) -> VehicleProfile:
        """The profile in use."""
        return self.model.profile

    @property
    def kinematics(self) -> Kinematics:
        """The model's name."""
        return self.model.kinematics

    @cached_property
    def _geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(N, N) forward azimuth leaving i towards j and direction of travel on reaching j
        from i (of the first and last segment of a leg bent around a zone, issue 24), and the
        cruise speeds v_eff leaving i and arriving at j (a bent leg's first and last
        segment's; the same for a straight leg), computed once per scenario."""
        az, arrive = self.scenario.leg_azimuths_deg
        parts = self._parts
        return az, arrive, parts.v_depart_m_s, parts.v_arrive_m_s

    @cached_property
    def _parts(self) -> LegParts:
        """(N, N) straight-part time, v_depart and v_arrive of every leg: d / v_eff of the
        cruise matrix for a straight leg, segment by segment for a bent one, and a bent
        leg's cruise time and energy (:func:`mavferry.timing.detour.leg_parts`, in the
        model's wind)."""
        return leg_parts(self.scenario, self.vehicle, self.model.wind, self.cruise_matrix)

    def _corner_costs(
        self, before: np.ndarray, at: np.ndarray, after: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The costs of the corners before → at → after (index arrays of one shape):
        the head of leg at→after and the tail of leg before→at charged there (hover: the
        restart and the stop plus the hold; else the post and pre parts of C(θ, v)); 0
        where a leg is degenerate (before == at or at == after). Vectorised
        (:mod:`mavferry.timing.corners`, issue 28): O(corners), no Python call per corner."""
        sc, p = self.scenario, self.vehicle
        az, arrive, v_dep, v_arr = self._geometry
        ok = (before != at) & (at != after)
        theta = corners.turn_deg(arrive[before, at], az[at, after])
        v_out, v_in = v_dep[at, after], v_arr[before, at]
        if sc.uav.hover_s > 0:  # every visit is a hold: restart after it, stop before the next
            head = corners.restart_s(p, theta, v_out)
            tail = corners.per_speed(p, v_in, "stop_s") + sc.uav.hover_s
        else:
            head = corners.post_s(p, theta, v_out)
            tail = corners.pre_s(p, theta, v_in)
        return np.where(ok, head, 0.0), np.where(ok, tail, 0.0)

    @cached_property
    def _straight(self) -> np.ndarray:
        """(N, N) time of the straight part of leg j→k (d/v_eff; a bent leg's segments and
        inner corners)."""
        return self._parts.straight_s

    def bent_cruise(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, N) cruise time (s) and cruise energy (J) of the legs bent around zones,
        segment by segment in the wind; NaN for a straight leg (:class:`LegParts`)."""
        return self._parts.cruise_s, self._parts.cruise_j

    @cached_property
    def _tensors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, N) time of the straight part; (N, N, N) head and tail costs of leg j→k
        given the node before (i) and after (l): head[i, j, k] and tail[j, k, l]."""
        n = self.scenario.n
        head = np.zeros((n, n, n))
        tail = np.zeros((n, n, n))
        j, k = (x.ravel() for x in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))
        for i in range(n):  # one N×N slice at a time: the memory stays O(N²) beyond the result
            h, t = self._corner_costs(np.full(n * n, i), j, k)
            head[i], tail[i] = h.reshape(n, n), t.reshape(n, n)
        return self._straight, head, tail

    @cached_property
    def cruise_matrix(self) -> np.ndarray:
        """(N, N) v_eff of leg j→k in the model's wind (directed: upwind legs are slower,
        :func:`mavferry.timing.wind.cruise_m_s`); refused when a leg cannot be flown."""
        sc, p, w = self.scenario, self.vehicle, self.model.wind
        windlaw.check_legs(sc, p, w)
        dist, v0, n = sc.distance_m, sc.uav.speed_m_s, sc.n
        if w.calm:  # O(N²) array work (issue 28): the cap, bisected only on legs too short for it
            v = min(v0, p.cap_m_s)
            speed = np.full((n, n), v)
            short = ~(v * p.ramp_s(v) <= dist)  # too short for a full start and stop: bisect
            for j, k in zip(*np.nonzero(short), strict=True):
                speed[j, k] = p.cruise_m_s(v0, float(dist[j, k]))
            return speed
        az = windlaw.azimuths_deg(sc)
        return np.array(
            [
                [
                    windlaw.cruise_m_s(p, w, v0, float(dist[j, k]), float(az[j, k]))
                    for k in range(sc.n)
                ]
                for j in range(sc.n)
            ]
        )

    def leg_tensors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Multicopter parts of a leg j→k for step-by-step users (the env):
        ``straight[j, k]`` = d/v_eff (N×N), ``head[i, j, k]`` (node i before j) and
        ``tail[j, k, l]`` (node l after k), N×N×N; leg = straight + head + tail."""
        return self._tensors

    @cached_property
    def _start(self) -> np.ndarray:
        v_dep = self._geometry[2]  # the first segment's speed of a bent leg
        start = corners.per_speed(self.vehicle, v_dep, "start_s")
        np.fill_diagonal(start, 0.0)
        return start

    def start_tensor(self) -> np.ndarray:
        """``start[k, l]`` (N×N): the head of leg k→l flown first, from hover (S0(v_eff));
        the step-by-step env charges it when the ferry has no previous node."""
        return self._start

    def durations_s(self, idx: Sequence[int]) -> np.ndarray:
        """(m,) duration of leg k of the cycle ``idx``: visit k completes → visit k+1 completes."""
        arr = np.asarray(idx, dtype=np.intp)
        nxt = np.roll(arr, -1)
        if self.model.kinematics == "constant":
            return np.asarray(self.scenario.leg_time_s[arr, nxt], dtype=float)
        prev = np.roll(arr, 1)
        if "_tensors" in self.__dict__:  # built already (the env's): look the corners up
            straight, head, tail = self._tensors
            nxt2 = np.roll(arr, -2)
            return np.asarray(straight[arr, nxt] + head[prev, arr, nxt] + tail[arr, nxt, nxt2])
        # only the cycle's m corners: corner k (prev → arr[k] → nxt) gives leg k its head
        # and leg k−1 its tail
        head, tail = self._corner_costs(prev, arr, nxt)
        return np.asarray(self._straight[arr, nxt] + head + np.roll(tail, -1))

    def lap_s(self, idx: Sequence[int]) -> float:
        """Duration of one lap of the cycle (s)."""
        return float(self.durations_s(idx).sum())

    def ad(self, idx: Sequence[int]) -> float:
        """Analytic steady-state AD (s) of the cycle ``idx`` on these durations."""
        return analytic_ad_cycle(self.durations_s(idx), self.scenario.rate_matrix, idx)


@cache
def _cycle_times(scenario: Scenario, model: FlightModel) -> CycleTimes:
    """A cached :class:`CycleTimes` (its turn-angle tensors are built once per scenario)."""
    return CycleTimes(scenario, model)


#: The constant model of the SITL quad: a default for callers that time nothing else.
CONSTANT = ConstantFlight(VehicleProfile())

__all__ = [
    "CONSTANT",
    "ConstantFlight",
    "CycleTimes",
    "FlightModel",
    "MulticopterFlight",
    "flight_model",
    "flight_or_constant",
    "scenario_flight",
]
