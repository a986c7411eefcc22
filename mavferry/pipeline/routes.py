"""The jobs behind ``evaluate`` and ``baselines`` for one ferry: scored routes with their
energy, under the run's flight model; the CLI prints the :class:`RouteTable`."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.planners.compare import route_row, sim_laps_note
from mavferry.timing.flight import FlightModel

Spinner = Callable[[str], contextlib.AbstractContextManager[Any]]


@dataclass(frozen=True)
class RouteTable:
    """Route rows scored under ``flight`` (``route_row`` with an ``energy`` part each)."""

    scenario: Scenario
    flight: FlightModel
    rows: tuple[dict[str, Any], ...]
    sim_laps: int

    @property
    def lower_bound_s(self) -> float:
        """The direct-flight lower bound under the model."""
        return self.flight.lower_bound_s(self.scenario)

    @property
    def note(self) -> str | None:
        """Said when a row was simulated over fewer than ``sim_laps`` laps (the budget)."""
        return sim_laps_note(list(self.rows), self.sim_laps)

    def to_json(self) -> dict[str, Any]:
        """``evaluate --json`` / ``baselines --json``."""
        return {
            "scenario": self.scenario.name,
            "kinematics": self.flight.kinematics,
            "wind": self.flight.wind.to_json(),
            "lower_bound_s": self.lower_bound_s,
            "routes": list(self.rows),
        }


def energy_fields(scenario: Scenario, route: Route, flight: FlightModel) -> dict[str, Any]:
    """The battery figures of a route (mavferry.timing.energy, multicopter timing): energy
    per lap, and with a declared pack laps per battery, endurance and the long-run AD with
    the sorties and swaps (mavferry.mission.sorties)."""
    from mavferry.mission.sorties import EnergyError, laps_per_battery, long_run_plan

    ce = flight.cycle_energy(scenario, route)
    energy: dict[str, Any] = {
        "lap_wh": ce.lap_wh,
        "mean_power_w": ce.mean_power_w,
        "capacity_wh": ce.capacity_wh,
        "usable_wh": ce.usable_wh,
        "laps_per_battery": laps_per_battery(scenario, route, flight),
        "endurance_s": ce.endurance_s,
        "ad_with_swaps_s": None,
        "sortie_split": None,
    }
    if ce.usable_wh is not None:
        try:
            plan = long_run_plan(scenario, route, flight=flight)
        except EnergyError:
            plan = None  # the pack cannot fly this route at all: AD with swaps stays None
        if plan is not None:
            energy["ad_with_swaps_s"] = plan.ad_s
            energy["sortie_split"] = plan.describe(plan.choices[0])
    return {"energy": energy}


def evaluate_route(
    scenario: Scenario, route: Route, flight: FlightModel, *, seed: int, laps: int
) -> RouteTable:
    """One route (checked against the scenario) scored, with its energy."""
    route.validate(scenario)
    row = route_row(scenario, "route", route, seed=seed, laps=laps, flight=flight)
    return RouteTable(scenario, flight, (row | energy_fields(scenario, route, flight),), laps)


def baseline_routes(
    scenario: Scenario,
    flight: FlightModel,
    *,
    seed: int,
    laps: int,
    spinner: Spinner = lambda what: contextlib.nullcontext(),
) -> RouteTable:
    """Every non-learning planner's route scored; under multicopter a ``best-cycle-mc`` row
    adds the local-search optimum of the multicopter AD (:mod:`mavferry.timing.search`).
    ``spinner(what)`` shows each planner while it plans."""
    from mavferry.planners.baselines import BASELINES

    routes = {}
    for k, (name, plan) in enumerate(BASELINES.items(), start=1):
        with spinner(f"baselines: {name} ({k}/{len(BASELINES)}) on {scenario.n} nodes"):
            routes[name] = plan(scenario)
    if flight.kinematics == "multicopter":
        from mavferry.timing.search import best_cycle_under

        routes["best-cycle-mc"] = best_cycle_under(scenario, flight, starts=list(routes.values()))
    rows = tuple(
        route_row(scenario, name, r, seed=seed, laps=laps, flight=flight)
        | energy_fields(scenario, r, flight)
        for name, r in routes.items()
    )
    return RouteTable(scenario, flight, rows, laps)


__all__ = ["RouteTable", "baseline_routes", "energy_fields", "evaluate_route"]
