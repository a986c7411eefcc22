"""Traffic nobody knows in advance: seeded, exact message generation for every traffic model.

A scenario's :class:`mavferry.core.scenario.Traffic` says how its rates λ_ij vary:
constant (``poisson``), per-source on/off bursts (``onoff``), a repeating day of
piecewise-constant factors (``schedule``), and node outages under any of them. In
every case the rate of pair (i, j) is piecewise constant in time,

    λ_ij(t) = λ_ij · f_i(t) · up_i(t),

with f_i the source's factor (1; on/off state; period) and up_i ∈ {0, 1}. Messages are
drawn exactly on each constant piece [a, b): a Poisson count of mean λ_ij f (b − a),
then uniform times on the piece (the order statistics of a Poisson process), so there is
no thinning error and no time step. On/off sojourns are exponential with means
``mean_on_s``/``mean_off_s``, the first state drawn from the stationary law
(on with p_on = mean_on / (mean_on + mean_off)); with ``mean_off_s = 0`` a source is on
for ever and the draw is exactly that of Poisson traffic at the on rates, message for
message (same seed, same messages).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mavferry.core.scenario import Scenario, Traffic


@dataclass(frozen=True)
class Segments:
    """Piecewise-constant factor of one source: ``factors[k]`` on ``[breaks[k], breaks[k+1])``."""

    breaks_s: np.ndarray
    """(K+1,) increasing, from 0 to the horizon."""
    factors: np.ndarray
    """(K,)"""

    def at(self, t_s: float) -> float:
        """f_i(t) (the last piece beyond the horizon)."""
        k = int(np.searchsorted(self.breaks_s, t_s, side="right")) - 1
        return float(self.factors[min(max(k, 0), len(self.factors) - 1)])


@dataclass(frozen=True)
class Realisation:
    """One seeded draw of a scenario's traffic over ``[0, horizon_s)``.

    ``gen_s[p]`` holds the generation times (sorted) of the messages of pair p = i·N + j.
    """

    scenario: Scenario
    horizon_s: float
    segments: tuple[Segments, ...]
    """Per source node."""
    gen_s: tuple[np.ndarray, ...]
    """Per ordered pair, row-major (diagonal empty): sorted generation times."""

    @property
    def n(self) -> int:
        """Number of nodes."""
        return self.scenario.n

    def pair(self, i: int, j: int) -> np.ndarray:
        """Sorted generation times of the i → j messages."""
        return self.gen_s[i * self.n + j]

    @cached_property
    def _outages(self) -> tuple[tuple[tuple[float, float], ...], ...]:
        out: list[list[tuple[float, float]]] = [[] for _ in range(self.n)]
        for o in self.scenario.traffic.outages:
            out[o.node].append((o.start_s, o.end_s))
        return tuple(tuple(x) for x in out)

    def up(self, i: int, t_s: float) -> bool:
        """Node i is up at ``t_s`` (not inside any of its outages)."""
        return not any(a <= t_s < b for a, b in self._outages[i])

    def up_all(self, t_s: float) -> np.ndarray:
        """(N,) bool: which nodes are up at ``t_s``."""
        return np.array([self.up(i, t_s) for i in range(self.n)])

    def rates_at(self, t_s: float) -> np.ndarray:
        """(N, N) true instantaneous rates λ_ij(t) (module docstring)."""
        f = np.array([seg.at(t_s) for seg in self.segments]) * self.up_all(t_s)
        return np.asarray(self.scenario.rate_matrix) * f[:, None]

    @property
    def total(self) -> int:
        """Messages generated over the horizon."""
        return int(sum(len(g) for g in self.gen_s))


def mean_rates(scenario: Scenario) -> np.ndarray:
    """(N, N) long-run mean rates λ_ij · E[f_i] (outages left out): what the oracle plans on."""
    f = scenario.traffic.mean_factors(scenario.n)
    return np.asarray(scenario.rate_matrix) * f[:, None]


def mean_scenario(scenario: Scenario) -> Scenario:
    """The scenario with its rates replaced by :func:`mean_rates` (Poisson model)."""
    rates = mean_rates(scenario)
    return dataclasses.replace(
        scenario, rates=tuple(tuple(float(x) for x in row) for row in rates), traffic=Traffic()
    )


def _onoff(traffic: Traffic, horizon_s: float, rng: np.random.Generator) -> Segments:
    if traffic.mean_off_s == 0.0:
        return Segments(np.array([0.0, horizon_s]), np.array([1.0]))
    on = bool(rng.random() < traffic.p_on)
    breaks, factors = [0.0], []
    t = 0.0
    while t < horizon_s:
        mean = traffic.mean_on_s if on else traffic.mean_off_s
        t = min(t + float(rng.exponential(mean)), horizon_s)
        factors.append(1.0 if on else traffic.off_factor)
        breaks.append(t)
        on = not on
    return Segments(np.array(breaks), np.array(factors))


def _schedule(traffic: Traffic, i: int, horizon_s: float) -> Segments:
    day = traffic.day_s
    breaks, factors = [], []
    d = 0
    while d * day < horizon_s:
        for p in traffic.periods:
            start = d * day + p.start_s
            if start >= horizon_s:
                break
            breaks.append(start)
            factors.append(p.factors[i])
        d += 1
    breaks.append(horizon_s)
    return Segments(np.array(breaks), np.array(factors))


def segments(scenario: Scenario, horizon_s: float, rng: np.random.Generator) -> list[Segments]:
    """Per source, the factor f_i(t) over ``[0, horizon_s)`` (on/off states drawn from ``rng``)."""
    tr = scenario.traffic
    out = []
    for i in range(scenario.n):
        if tr.model == "onoff":
            out.append(_onoff(tr, horizon_s, rng))
        elif tr.model == "schedule":
            out.append(_schedule(tr, i, horizon_s))
        else:
            out.append(Segments(np.array([0.0, horizon_s]), np.array([1.0])))
    return out


def generate(scenario: Scenario, horizon_s: float, *, seed: int) -> Realisation:
    """Draw the scenario's traffic over ``[0, horizon_s)`` (module docstring); deterministic
    for a seed. Messages of a source inside one of its outages are not generated."""
    if not horizon_s > 0:
        raise ValueError(f"horizon_s = {horizon_s} must be > 0")
    rng = np.random.default_rng(seed)
    n = scenario.n
    segs = segments(scenario, horizon_s, rng)
    lam = np.asarray(scenario.rate_matrix)
    outages = [
        [(o.start_s, o.end_s) for o in scenario.traffic.outages if o.node == i] for i in range(n)
    ]
    gen: list[np.ndarray] = []
    for i in range(n):
        seg = segs[i]
        a, length = seg.breaks_s[:-1], np.diff(seg.breaks_s)
        for j in range(n):
            if i == j or lam[i, j] <= 0:
                gen.append(np.empty(0))
                continue
            counts = rng.poisson(lam[i, j] * seg.factors * length)
            total = int(counts.sum())
            t = np.repeat(a, counts) + rng.uniform(0.0, 1.0, size=total) * np.repeat(length, counts)
            for lo, hi in outages[i]:
                t = t[(t < lo) | (t >= hi)]
            t.sort()
            gen.append(t)
    return Realisation(scenario, float(horizon_s), tuple(segs), tuple(gen))


__all__ = ["Realisation", "Segments", "generate", "mean_rates", "mean_scenario", "segments"]
