"""Families of generated on/off scenarios (issue 26): networks the online controllers were
not built on.

:func:`family` draws ``count`` scenarios from a seed, member by member (member m from
``default_rng([seed, 26, m])``, so a member does not depend on how many are drawn):

- **nodes** 6–15;
- **layout**: ``uniform`` (a square 1.5–4 km across), ``clusters`` (2–3 clusters 300 m
  across on a circle of 1.2–2 km radius) or ``villages`` (two villages 2.5–4 km apart and
  relays between them);
- **traffic** ``all`` (all-to-all, every source at one of 0.01 / 0.05 / 0.15 msg/s per pair
  when on) or ``local`` (0.05–0.15 msg/s inside a cluster, a tenth or a hundredth of it
  across);
- **bursts**: on/off sources (exponential sojourns, :mod:`mavferry.dtn.traffic`) with a
  mean on period either shorter than a lap (0.3–0.7 laps) or longer (1.5–4 laps), the lap
  estimated by the nearest-neighbour tour at the scenario's speed; a mean off period 3–8
  times the on period (long silences); silent (off factor 0) or murmuring (0.1) when off.

Member 0 of every family is the issue's seven-node case (:func:`two_villages`): two
villages of three nodes 3.4 km apart and a relay between them, all-to-all at 0.15 msg/s
per pair (0.05 from the relay), each source on for 400 s and off for 2,000 s on average.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavferry.core import geo
from mavferry.core.scenario import Node, Scenario, Traffic, Uav

SPEED_M_S = 20.0


@dataclass(frozen=True)
class Member:
    """One generated scenario and how it was drawn (for the tables)."""

    index: int
    scenario: Scenario
    layout: str
    traffic: str
    lap_estimate_s: float
    """Nearest-neighbour tour at the scenario's speed (the bursts are sized on it)."""
    burst: str
    """``short`` (mean on period below a lap) or ``long``."""

    def to_json(self) -> dict[str, object]:
        """What the bench's JSON says of the member."""
        tr = self.scenario.traffic
        return {"index": self.index, "name": self.scenario.name, "nodes": self.scenario.n,
                "layout": self.layout, "traffic": self.traffic, "burst": self.burst,
                "lap_estimate_s": self.lap_estimate_s, "mean_on_s": tr.mean_on_s,
                "mean_off_s": tr.mean_off_s, "off_factor": tr.off_factor}  # fmt: skip


def _scenario(
    name: str, xy: np.ndarray, rates: np.ndarray, traffic: Traffic, ids: list[str]
) -> Scenario:
    frame = geo.LocalFrame(41.3, -7.75)
    lats, lons = frame.to_lat_lon(xy[:, 0], xy[:, 1])
    nodes = tuple(Node(ids[k], float(lats[k]), float(lons[k])) for k in range(len(ids)))
    n = len(ids)
    return Scenario(
        name=name,
        uav=Uav(speed_m_s=SPEED_M_S, altitude_m=40.0),
        nodes=nodes,
        rates=tuple(
            tuple(0.0 if i == j else float(rates[i, j]) for j in range(n)) for i in range(n)
        ),
        home_lat_deg=nodes[0].lat_deg,
        home_lon_deg=nodes[0].lon_deg,
        source=f"<family member {name}>",
        traffic=traffic,
    )


def nn_lap_s(xy: np.ndarray, speed_m_s: float = SPEED_M_S) -> float:
    """The nearest-neighbour tour from node 0, back to it, at ``speed_m_s`` (s)."""
    n = len(xy)
    left = set(range(1, n))
    at, total = 0, 0.0
    while left:
        nxt = min(left, key=lambda k: float(np.hypot(*(xy[k] - xy[at]))))
        total += float(np.hypot(*(xy[nxt] - xy[at])))
        left.discard(nxt)
        at = nxt
    total += float(np.hypot(*(xy[at] - xy[0])))
    return total / speed_m_s


def two_villages() -> Member:
    """The issue's seven-node case (module docstring): villages A1-A3 and B1-B3 3.4 km apart
    (nodes 300 m apart inside), relay R half-way."""
    a = np.array([[0.0, 0.0], [300.0, 0.0], [150.0, 260.0]])
    b = a + np.array([3400.0, 0.0])
    xy = np.vstack([a, [[1850.0, 130.0]], b])
    ids = ["A1", "A2", "A3", "R", "B1", "B2", "B3"]
    rates = np.full((7, 7), 0.15)
    rates[3, :] = 0.05
    tr = Traffic(model="onoff", mean_on_s=400.0, mean_off_s=2000.0, off_factor=0.0)
    sc = _scenario("two-villages-relay", xy, rates, tr, ids)
    return Member(
        0, sc, "villages", "all", nn_lap_s(xy), "short" if nn_lap_s(xy) > 400.0 else "long"
    )


def member(seed: int, index: int) -> Member:
    """Member ``index`` of family ``seed`` (module docstring); 0 is :func:`two_villages`."""
    if index == 0:
        return two_villages()
    rng = np.random.default_rng([seed, 26, index])
    n = int(rng.integers(6, 16))
    layout = str(rng.choice(["uniform", "clusters", "villages"]))
    if layout == "uniform":
        span = float(rng.uniform(1500.0, 4000.0))
        xy = rng.uniform(-span / 2, span / 2, size=(n, 2))
        # a "local" traffic pattern on a uniform layout: two halves by x
        owner = (xy[:, 0] > np.median(xy[:, 0])).astype(int)
    elif layout == "clusters":
        groups = int(rng.integers(2, 4))
        radius = float(rng.uniform(1200.0, 2000.0))
        owner = np.arange(n) % groups
        ang = 2 * np.pi * owner / groups + float(rng.uniform(0, 2 * np.pi))
        xy = radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        xy += rng.uniform(-150.0, 150.0, size=(n, 2))
    else:
        gap = float(rng.uniform(2500.0, 4000.0))
        relays = 1 if n < 10 else 2
        village = n - relays
        owner = np.array([0] * (village // 2) + [1] * (village - village // 2) + [2] * relays)
        xy = np.zeros((n, 2))
        xy[owner == 0] = rng.uniform(-150.0, 150.0, size=(int((owner == 0).sum()), 2))
        xy[owner == 1] = rng.uniform(-150.0, 150.0, size=(int((owner == 1).sum()), 2))
        xy[owner == 1, 0] += gap
        xy[owner == 2] = np.stack(
            [gap * (np.arange(1, relays + 1) / (relays + 1)), rng.uniform(-200, 200, relays)],
            axis=1,
        )
    kind = str(rng.choice(["all", "local"]))
    if kind == "all":
        per_src = rng.choice([0.01, 0.05, 0.15], size=n)
        rates = np.repeat(per_src[:, None], n, axis=1)
    else:
        local = float(rng.uniform(0.05, 0.15))
        far = local * float(rng.choice([0.1, 0.01]))
        rates = np.where(owner[:, None] == owner[None, :], local, far)
    lap = nn_lap_s(xy)
    burst = str(rng.choice(["short", "long"]))
    on = lap * float(rng.uniform(0.3, 0.7) if burst == "short" else rng.uniform(1.5, 4.0))
    off = on * float(rng.uniform(3.0, 8.0))
    off_factor = float(rng.choice([0.0, 0.1]))
    tr = Traffic(
        model="onoff", mean_on_s=round(on, 1), mean_off_s=round(off, 1), off_factor=off_factor
    )
    ids = [f"N{k + 1}" for k in range(n)]
    name = f"fam{seed}-{index:02d}-{layout}-{kind}-{burst}-n{n}"
    return Member(index, _scenario(name, xy, rates, tr, ids), layout, kind, lap, burst)


def family(seed: int, count: int, *, start: int = 0) -> list[Member]:
    """Members ``start`` … ``start + count - 1`` of family ``seed``."""
    if count < 1:
        raise ValueError(f"count = {count} must be >= 1")
    return [member(seed, start + k) for k in range(count)]


__all__ = ["Member", "family", "member", "nn_lap_s", "two_villages"]
