"""The small benches' jobs and typed results: ``bench env`` (FerryEnv's steps per second) and
``bench sorties`` (how long planning sorties takes, issue 16: under 10 s)."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mavferry.core.io import bundled_scenario
from mavferry.core.scenario import Scenario, load_scenario, random_scenario


def bench_scenarios(random_sizes: tuple[int, ...]) -> list[Scenario]:
    """network1-4 (bundled) and random scenarios of the given sizes (seed 0)."""
    out = [load_scenario(bundled_scenario(f"network{k}")) for k in range(1, 5)]
    out.extend(random_scenario(n, seed=0) for n in random_sizes)
    return out


@dataclass(frozen=True)
class EnvRate:
    """FerryEnv's throughput on one scenario."""

    scenario: str
    nodes: int
    steps: int
    steps_per_s: float


@dataclass(frozen=True)
class EnvBench:
    """``bench env``."""

    results: tuple[EnvRate, ...]

    def to_json(self) -> dict[str, Any]:
        """``bench env --json``."""
        return {"bench": "env", "results": [dataclasses.asdict(r) for r in self.results]}


def bench_env(steps: int) -> EnvBench:
    """Steps per second of FerryEnv under a random valid policy (seed 0) on network1-4 and
    random scenarios of 20 and 50 nodes."""
    from mavferry.dtn.env import FerryEnv

    rows = []
    for sc in bench_scenarios((20, 50)):
        env = FerryEnv(sc, max_steps=steps + 1)
        env.reset(seed=0)
        picks = np.random.default_rng(0).integers(1, sc.n, size=steps)
        t0 = time.perf_counter()
        for k in range(steps):
            env.step((env.pos + int(picks[k])) % sc.n)
        rows.append(EnvRate(sc.name, sc.n, steps, steps / (time.perf_counter() - t0)))
    return EnvBench(tuple(rows))


@dataclass(frozen=True)
class SortiesTiming:
    """plan_sorties on one scenario's best cycle: its wall time and ADs, or why it failed."""

    scenario: str
    route: str
    plan_s: float | None = None
    sorties: int | None = None
    ad_with_swaps_s: float | None = None
    ad_without_swaps_s: float | None = None
    split: str | None = None
    error: str | None = None

    def to_json(self) -> dict[str, Any]:
        """One row (a failed one has only its scenario, route and error)."""
        if self.error is not None:
            return {"scenario": self.scenario, "route": self.route, "error": self.error}
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SortiesBench:
    """``bench sorties``."""

    battery_mah: float
    laps: int
    results: tuple[SortiesTiming, ...]

    def to_json(self) -> dict[str, Any]:
        """``bench sorties --json``."""
        return {"bench": "sorties", "battery_mah": self.battery_mah, "laps": self.laps,
                "results": [r.to_json() for r in self.results]}  # fmt: skip


def bench_sorties(battery_mah: float, laps: int) -> SortiesBench:
    """Wall time of plan_sorties (multicopter, the SITL quad with a ``battery_mah`` pack) on
    network1-4's best cycles, with the long-run AD with and without the swaps."""
    from mavferry.core.vehicle import VehicleProfile
    from mavferry.mission.sorties import EnergyError, plan_sorties
    from mavferry.planners.baselines import best_cycle
    from mavferry.timing.flight import MulticopterFlight

    rows = []
    for sc in bench_scenarios(()):
        sc = dataclasses.replace(sc, vehicle=VehicleProfile(battery_mah=battery_mah))
        route = best_cycle(sc)
        t0 = time.perf_counter()
        try:
            plan = plan_sorties(sc, route, laps=laps, flight=MulticopterFlight(sc.vehicle))
        except EnergyError as exc:
            rows.append(SortiesTiming(sc.name, str(route), error=str(exc)))
            continue
        rows.append(SortiesTiming(sc.name, str(route), time.perf_counter() - t0,
                                  len(plan.sorties), plan.ad_s, plan.ad_without_swaps_s,
                                  plan.describe(plan.choices[0])))  # fmt: skip
    return SortiesBench(battery_mah, laps, tuple(rows))
