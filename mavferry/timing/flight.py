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
from mavferry.timing.cycles import analytic_ad_cycle
from mavferry.timing.detour import leg_parts
from mavferry.timing.energy import J_PER_WH, CycleEnergy, hover_energy_j, leg_energy_j
from mavferry.timing.legs import DEGENERATE_M, FlightState, LegGeometry, LegTiming, leg_geometry


def _idx(scenario: Scenario, route: Route | Sequence[int]) -> list[int]:
    return route.validate(scenario) if isinstance(route, Route) else [int(i) for i in route]


@dataclass(frozen=True)
class FlightModel(ABC):
    """One vehicle's timing and energy (module docstring). Frozen and hashable: a cache key."""

    profile: VehicleProfile
    """The vehicle: speed cap, WPNAV figures, power model, pack."""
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
            return LegTiming(0.0, g.dist_m, speed_m_s, 0.0, 0.0, 0.0, 0.0, end)
        end = FlightState(g.tail_theta_deg is None, g.arrival_az_deg, g.tail_theta_deg, hold_s > 0)
        return self._timed(state, g, speed_m_s, end)

    @abstractmethod
    def _timed(
        self, state: FlightState, g: LegGeometry, speed_m_s: float, end: FlightState
    ) -> LegTiming:
        """The model's law for a leg of geometry ``g`` flown from ``state`` (ending in ``end``)."""

    def leg_energy_j(self, leg: LegTiming) -> float:
        """Energy of one timed leg (J), :func:`mavferry.timing.energy.leg_energy_j`."""
        return leg_energy_j(self.profile, leg)

    def hover_energy_j(self, seconds: float) -> float:
        """Energy of a hold (J)."""
        return hover_energy_j(self.profile, seconds)

    # ---- derived models ---------------------------------------------------------------
    def with_profile(self, profile: VehicleProfile) -> FlightModel:
        """The same timing law for another vehicle (``--vehicle``, parameters read over MAVLink)."""
        return replace(self, profile=profile)

    @property
    def energy(self) -> MulticopterFlight:
        """The model the battery follows: the multicopter timing of this vehicle."""
        return MulticopterFlight(self.profile)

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
        (holds included): cruise power over d/v_eff, hover power over the rest."""
        p = self.profile
        idx = _idx(scenario, route)
        arr = np.asarray(idx, dtype=np.intp)
        durations = self.energy.durations_s(scenario, idx)
        dist = scenario.distance_m[arr, np.roll(arr, -1)]
        out = np.empty(len(arr))
        for k in range(len(arr)):
            d = float(dist[k])
            v = p.cruise_m_s(scenario.uav.speed_m_s, d)
            cruise_s = d / v if v > 0 else 0.0
            lost_s = max(0.0, float(durations[k]) - cruise_s)
            out[k] = (p.cruise_power_w(v) * cruise_s + p.hover_power_w * lost_s) / J_PER_WH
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
        v = p.cruise_m_s(speed_m_s, g.dist_m)
        if v <= 0:
            return LegTiming(0.0, g.dist_m, v, 0.0, 0.0, 0.0, 0.0, end)
        head = p.head_s(v, head_theta, stopped=state.stopped)
        tail = p.tail_s(v, tail_theta)
        v_head = 0.0 if state.stopped else p.corner_speed_m_s(state.turn_deg or 0.0, v)
        v_tail = 0.0 if tail_theta is None else p.corner_speed_m_s(tail_theta, v)
        return LegTiming(g.dist_m / v + head + tail, g.dist_m, v, head, tail, v_head, v_tail, end)

    def direct_s(self, scenario: Scenario) -> np.ndarray:
        """d / min(v, cap) + hover_s."""
        v = min(scenario.uav.speed_m_s, self.profile.cap_m_s)
        return np.asarray(scenario.distance_m / v + scenario.uav.hover_s)


def flight_model(
    kinematics: Kinematics | str, profile: VehicleProfile | None = None
) -> FlightModel:
    """The model named ``kinematics`` for the vehicle ``profile`` (default: the ArduCopter
    SITL quad's :class:`VehicleProfile`); ValueError naming the choices for another name."""
    p = profile if profile is not None else VehicleProfile()
    if kinematics == "constant":
        return ConstantFlight(p)
    if kinematics == "multicopter":
        return MulticopterFlight(p)
    raise ValueError(f"kinematics {kinematics!r} must be one of: constant, multicopter")


def scenario_flight(
    scenario: Scenario,
    kinematics: Kinematics | str = "constant",
    vehicle: VehicleProfile | None = None,
) -> FlightModel:
    """The run's model: ``kinematics`` for ``vehicle`` (``--vehicle FILE``, or the profile read
    from the autopilot), default the scenario's ``[vehicle]``. Built once, passed down."""
    return flight_model(kinematics, vehicle if vehicle is not None else scenario.vehicle)


def flight_or_constant(scenario: Scenario, flight: FlightModel | None) -> FlightModel:
    """``flight``, or (None) the constant model of the scenario's ``[vehicle]``: the one default
    of every caller that may be given no model."""
    return flight if flight is not None else ConstantFlight(scenario.vehicle)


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
        v_dep = leg_parts(sc, p)[1]  # the first segment's speed of a bent leg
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
        if self.model.kinematics == "constant":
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
