"""The small benches' jobs and typed results: ``bench env`` (FerryEnv's steps per second),
``bench sorties`` (how long planning sorties takes, issue 16: under 10 s), ``bench fleet``
and ``bench adaptive``."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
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
        return {"bench": "env", **dataclasses.asdict(self)}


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
        return {
            "bench": "sorties",
            "battery_mah": self.battery_mah,
            "laps": self.laps,
            "results": [r.to_json() for r in self.results],
        }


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
        rows.append(
            SortiesTiming(
                sc.name,
                str(route),
                time.perf_counter() - t0,
                len(plan.sorties),
                plan.ad_s,
                plan.ad_without_swaps_s,
                plan.describe(plan.choices[0]),
            )
        )
    return SortiesBench(battery_mah, laps, tuple(rows))


#: ``bench fleet``'s scenarios by name.
FLEET_SCENARIOS = ("network3", "network4", "random20", "villages")


def _fleet_scenarios(names: list[str]) -> list[Scenario]:
    """The named :data:`FLEET_SCENARIOS` (MavferryError naming every other name)."""
    from mavferry.core.errors import MavferryError
    from mavferry.core.scenario import villages_scenario

    if unknown := [x for x in names if x not in FLEET_SCENARIOS]:
        raise MavferryError(
            f"bench fleet: unknown scenario {', '.join(unknown)} (one of {', '.join(FLEET_SCENARIOS)})"
        )
    return [
        load_scenario(bundled_scenario(x))
        if x.startswith("network")
        else random_scenario(20, seed=0)
        if x == "random20"
        else villages_scenario()
        for x in names
    ]


@dataclass(frozen=True)
class FleetBench:
    """``bench fleet``: every strategy's row per scenario and K, the learner's, and an
    ``(all)`` row with the planners' total time."""

    results: tuple[dict[str, Any], ...]
    sim_laps: int

    def note(self) -> str | None:
        """The note on rows simulated with fewer laps than asked (:func:`sim_laps_note`)."""
        from mavferry.planners.compare import sim_laps_note

        named = [
            r | {"name": f"{r['scenario']} K={r['uavs']} {r['strategy']}"}
            for r in self.results
            if "sim_laps" in r
        ]
        return sim_laps_note(named, self.sim_laps)

    def best_k(self) -> dict[tuple[str, int], float]:
        """The best planner's AD per (scenario, K), the learner's row left out."""
        best: dict[tuple[str, int], float] = {}
        for r in self.results:
            if r["strategy"] != "(all)" and "extraction" not in r:
                key = (r["scenario"], r["uavs"])
                best[key] = min(best.get(key, float("inf")), r["ad_s"])
        return best

    def to_json(self) -> dict[str, Any]:
        return {"bench": "fleet", "results": list(self.results)}


def bench_fleet(names: list[str], ks: list[int], sim_laps: int, *, learner: bool) -> FleetBench:
    """Every fleet strategy (:func:`mavferry.planners.fleet.compare_fleet`) for each K on the
    named scenarios, and with ``learner`` td0 for K ferries warm-started from the best shared
    plan (not in the ``(all)`` time: that is the planners' comparison)."""
    from mavferry.learners.fleet_td0 import FleetTD0Config
    from mavferry.pipeline.fleet_learn import learn_beside
    from mavferry.planners.fleet import compare_fleet

    rows: list[dict[str, Any]] = []
    for sc in _fleet_scenarios(names):
        for k in ks:
            t0 = time.perf_counter()
            planned = compare_fleet(sc, k, laps=sim_laps)
            rows += [{"scenario": sc.name, "nodes": sc.n, **row} for row in planned]
            total_s = time.perf_counter() - t0
            if learner:
                _, row = learn_beside(sc, k, planned, FleetTD0Config(), laps=sim_laps)
                rows.append({"scenario": sc.name, "nodes": sc.n, **row})
            rows.append(
                {
                    "scenario": sc.name,
                    "nodes": sc.n,
                    "uavs": k,
                    "strategy": "(all)",
                    "plan_s": total_s,
                }
            )
    return FleetBench(tuple(rows), sim_laps)


@dataclass(frozen=True)
class FamilyBench:
    """``bench adaptive --family N``: what :func:`mavferry.pipeline.adaptive_family.bench_family`
    measured (its rows, summary per controller × knowledge, members and training)."""

    figures: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        """``bench adaptive --family N --json``: the figures as measured."""
        return dict(self.figures)


@dataclass(frozen=True)
class AdaptiveBench:
    """``bench adaptive`` on scenarios: one row per scenario × knowledge × controller, and
    what knowing the on/off state can buy a cyclic ferry (:func:`regime_rows`)."""

    hours: float
    seed: int
    results: tuple[dict[str, Any], ...]
    regimes: tuple[dict[str, Any], ...]

    def to_json(self) -> dict[str, Any]:
        return {"bench": "adaptive", **dataclasses.asdict(self)}


def bench_adaptive(
    scenarios: list[Scenario],
    *,
    hours: float,
    seed: int,
    online_episodes: int,
    progress: Callable[[str], None] | None = None,
) -> AdaptiveBench:
    """:func:`mavferry.pipeline.simulate.bench_adaptive` and its regime rows, typed."""
    from mavferry.pipeline.simulate import bench_adaptive as grid
    from mavferry.pipeline.simulate import regime_rows

    rows = grid(
        scenarios, hours=hours, seed=seed, online_episodes=online_episodes, progress=progress
    )
    return AdaptiveBench(hours, seed, tuple(rows), tuple(regime_rows(scenarios)))
