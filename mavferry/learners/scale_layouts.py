"""Issue 28's generated layouts: networks that grow in area with N, so legs stay ~1 km.

Three families, seeded by (seed, n, family), all at 20 m/s, 40 m, no hover; every ordered
pair sends 0.01 msg/s and three random hot sources send 0.05 msg/s to every node (at
200 nodes: 0.01·200·199 + 3·199·0.04 = 422 msg/s in total):

- ``square``: uniform in a square of side 1.4 km·√N (a 2-opt tour's legs ≈ 0.7·side/√N
  ≈ 1 km at any N; 19.8 km at 200 nodes);
- ``valley``: uniform along a 30 km × 1.5 km strip (the 100-node valley of the issue);
- ``clusters``: three Gaussian clusters (σ = 0.25 km·√(N/3)) on a triangle of side
  0.9 km·√N (three clusters of 40 at 120 nodes, ~10 km apart).

:func:`scenario_toml` writes one as a scenario file (``default_rate`` plus one flow per hot
source), which :func:`mavferry.core.scenario.load_scenario` reads back to the same
:class:`Scenario` up to float formatting.
"""

from __future__ import annotations

import math

import numpy as np

from mavferry.core import geo
from mavferry.core.scenario import Node, Scenario, Uav

FAMILIES: tuple[str, ...] = ("square", "valley", "clusters")
PAIR_RATE_MSG_S = 0.01
HOT_RATE_MSG_S = 0.05
HOT_SOURCES = 3


def _xy(n: int, family: str, rng: np.random.Generator) -> np.ndarray:
    if family == "square":
        side = 1400.0 * math.sqrt(n)
        return rng.uniform(-side / 2, side / 2, size=(n, 2))
    if family == "valley":
        return np.column_stack(
            [rng.uniform(-15_000.0, 15_000.0, size=n), rng.uniform(-750.0, 750.0, size=n)]
        )
    side = 900.0 * math.sqrt(n)
    sigma = 250.0 * math.sqrt(n / 3)
    centres = (
        side
        / math.sqrt(3)
        * np.array(
            [[math.cos(a), math.sin(a)] for a in (math.pi / 2, 7 * math.pi / 6, 11 * math.pi / 6)]
        )
    )
    which = np.arange(n) % 3
    return centres[which] + rng.normal(0.0, sigma, size=(n, 2))


def scale_scenario(n: int, family: str = "square", *, seed: int = 0) -> Scenario:
    """The ``family`` layout of ``n`` nodes (module docstring), seeded by (seed, n, family)."""
    if family not in FAMILIES:
        raise ValueError(f"family {family!r} is not one of {', '.join(FAMILIES)}")
    if n < 4:
        raise ValueError(f"n = {n}: a scale layout needs at least 4 nodes")
    rng = np.random.default_rng([seed, n, FAMILIES.index(family), 28])
    xy = _xy(n, family, rng)
    rates = np.full((n, n), PAIR_RATE_MSG_S)
    rates[rng.choice(n, size=HOT_SOURCES, replace=False), :] = HOT_RATE_MSG_S
    return layout_scenario(
        f"{family}{n}-s{seed}",
        xy,
        rates,
        [f"N{k:03d}" for k in range(n)],
        source=f"<scale {family} n={n} seed={seed}>",
    )


def layout_scenario(
    name: str, xy: np.ndarray, rates: np.ndarray, ids: list[str], *, source: str
) -> Scenario:
    """Nodes at ``xy`` (m east, north of 41.3° N 7.75° W), home at the first, 20 m/s at 40 m,
    ``rates`` (msg/s; the diagonal is zeroed)."""
    lats, lons = geo.LocalFrame(41.3, -7.75).to_lat_lon(xy[:, 0], xy[:, 1])
    np.fill_diagonal(rates, 0.0)
    nodes = tuple(Node(ids[k], float(lats[k]), float(lons[k])) for k in range(len(ids)))
    return Scenario(
        name=name,
        uav=Uav(speed_m_s=20.0, altitude_m=40.0),
        nodes=nodes,
        rates=tuple(tuple(float(x) for x in row) for row in rates),
        home_lat_deg=nodes[0].lat_deg,
        home_lon_deg=nodes[0].lon_deg,
        source=source,
    )


def hot_sources(scenario: Scenario) -> list[str]:
    """Ids of the nodes whose every flow is above the pair rate."""
    lam = scenario.rate_matrix
    return [scenario.ids[i] for i in range(scenario.n) if lam[i].max(initial=0.0) > PAIR_RATE_MSG_S]


def scenario_toml(scenario: Scenario) -> str:
    """A scenario file of a :func:`scale_scenario` layout (``default_rate`` + hot flows)."""
    lines = [
        f"name = '{scenario.name}'",
        "[uav]",
        f"speed_m_s = {scenario.uav.speed_m_s!r}",
        f"altitude_m = {scenario.uav.altitude_m!r}",
        f"hover_s = {scenario.uav.hover_s!r}",
    ]
    for nd in scenario.nodes:
        lines += ["[[nodes]]", f"id = '{nd.id}'", f"lat = {nd.lat_deg!r}", f"lon = {nd.lon_deg!r}"]
    lines += ["[traffic]", f"default_rate = {PAIR_RATE_MSG_S!r}"]
    for src in hot_sources(scenario):
        lines += ["[[traffic.flows]]", f"from = '{src}'", "to = '*'", f"rate = {HOT_RATE_MSG_S!r}"]
    return "\n".join(lines) + "\n"
