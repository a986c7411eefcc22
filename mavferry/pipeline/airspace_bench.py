"""``mavferry bench airspace``: what no-fly zones cost the planner (issue 24 target: with 20
zones at 50 nodes, planning within 2 × the time without them).

Each seed draws :func:`mavferry.core.scenario.random_scenario` (``nodes`` nodes in a
``span_m`` square) and ``zones`` random zones on it (half circles of radius 60-200 m, half
star-shaped polygons of 4-7 vertices, none within margin + 20 m of a node), then times the
same planning on both: the scenario's leg matrices (the visibility graph with zones), the
TSP tour and the best cycle (:func:`mavferry.planners.baselines.best_cycle`). Zones that
wall a node in are redrawn (the next draw of the same generator).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mavferry.core import geo
from mavferry.core.airspace import Airspace, AirspaceError, Zone, leg_geometry
from mavferry.core.scenario import Scenario, random_scenario
from mavferry.dtn.metrics import analytic_ad
from mavferry.planners.baselines import best_cycle, tsp


def random_airspace(sc: Scenario, zones: int, *, seed: int, margin_m: float) -> Airspace:
    """``zones`` random zones clear of every node of ``sc`` by the margin + 20 m."""
    rng = np.random.default_rng(seed)
    frame = geo.LocalFrame.around([n.lat_deg for n in sc.nodes], [n.lon_deg for n in sc.nodes])
    x, y = frame.to_xy([n.lat_deg for n in sc.nodes], [n.lon_deg for n in sc.nodes])
    lo, hi = min(x.min(), y.min()), max(x.max(), y.max())
    out: list[Zone] = []
    while len(out) < zones:
        cx, cy = rng.uniform(lo, hi, size=2)
        r = float(rng.uniform(60.0, 200.0))
        if float(np.min(np.hypot(x - cx, y - cy))) < r + margin_m + 20.0:
            continue
        if rng.random() < 0.5:
            lat, lon = frame.to_lat_lon(cx, cy)
            out.append(Zone(f"c{len(out)}", center=(float(lat[0]), float(lon[0])), radius_m=r))
            continue
        k = int(rng.integers(4, 8))
        ang = 2 * np.pi * (np.arange(k) + rng.uniform(0, 0.8, size=k)) / k
        lat, lon = frame.to_lat_lon(cx + r * np.cos(ang), cy + r * np.sin(ang))
        pts = tuple((float(a), float(b)) for a, b in zip(lat, lon, strict=True))
        out.append(Zone(f"p{len(out)}", points=pts))
    return Airspace(tuple(out), margin_m=margin_m)


@dataclass(frozen=True)
class AirspaceBenchRow:
    """One seed: the same planning without and with the zones."""

    seed: int
    nodes: int
    zones: int
    bent_legs: float
    """Share of the node pairs whose leg bends around a zone."""
    geometry_s: float
    """Building the leg matrices with zones (visibility graph, detour lengths)."""
    plan_plain_s: float
    plan_zones_s: float
    """Leg matrices + TSP + best cycle, without and with the zones."""
    ad_plain_s: float
    ad_zones_s: float
    """AD of each scenario's own best cycle (the zones' with the detours)."""

    @property
    def ratio(self) -> float:
        """Planning time with zones / without."""
        return self.plan_zones_s / self.plan_plain_s

    def to_json(self) -> dict[str, Any]:
        """The row's JSON, ratio included."""
        return {**dataclasses.asdict(self), "ratio": self.ratio}


def _plan(sc: Scenario, kicks: int | None) -> tuple[float, float, float]:
    """(seconds of the leg matrices, seconds of leg matrices + TSP + best cycle, its AD)."""
    t0 = time.perf_counter()
    _ = sc.leg_time_s
    t_geo = time.perf_counter() - t0
    tsp(sc)
    route = best_cycle(sc, kicks=kicks)
    return t_geo, time.perf_counter() - t0, analytic_ad(sc, route)


@dataclass(frozen=True)
class AirspaceBench:
    """``bench airspace``: one row per seed."""

    results: tuple[AirspaceBenchRow, ...]

    def to_json(self) -> dict[str, Any]:
        return {"bench": "airspace", "results": [r.to_json() for r in self.results]}


def bench_airspace(
    *, nodes: int, zones: int, seeds: int, span_m: float, margin_m: float, kicks: int | None
) -> AirspaceBench:
    """One row per seed (module docstring)."""
    rows = []
    for seed in range(seeds):
        plain = random_scenario(nodes, seed=seed, span_m=span_m)
        draw = seed
        while True:
            zoned = dataclasses.replace(
                random_scenario(nodes, seed=seed, span_m=span_m),
                airspace=random_airspace(plain, zones, seed=draw, margin_m=margin_m),
            )
            try:
                _ = zoned.geometry
                break
            except AirspaceError:
                draw += 1000
        zoned = dataclasses.replace(zoned)  # a fresh object: nothing cached from the check
        leg_geometry.cache_clear()  # nor the graph core.airspace keeps for copies
        _, t_plain, ad_plain = _plan(plain, kicks)
        t_geo, t_zones, ad_zones = _plan(zoned, kicks)
        g = zoned.geometry
        assert g is not None
        n = zoned.n
        bent = sum(1 for i in range(n) for j in range(i + 1, n) if g.turns(i, j))
        rows.append(
            AirspaceBenchRow(
                seed=seed,
                nodes=nodes,
                zones=zones,
                bent_legs=bent / (n * (n - 1) / 2),
                geometry_s=t_geo,
                plan_plain_s=t_plain,
                plan_zones_s=t_zones,
                ad_plain_s=ad_plain,
                ad_zones_s=ad_zones,
            )
        )
    return AirspaceBench(tuple(rows))
