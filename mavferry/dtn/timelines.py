"""Planned vs flown: replay the same seeded traffic on two visit timelines.

A timeline is the list of visit completions of the cycle's nodes (node index,
seconds), on any clock. Both are aligned on their first visit (t = 0 there). The
average delay and the delivery ratio of each are exact: the referee's closed form over
the visits (:func:`mavferry.dtn.metrics.timeline_ad`), which needs no messages; this is
how ``validate`` proves that the vehicle delivers the delay the planner promised. The
same seeded Poisson messages (same seed, same window, at most
:data:`~mavferry.core.limits.SIM_MESSAGE_BUDGET` of them: a thinned sample beyond) are
also replayed on each, a message-level cross-check that gives the confidence interval
and whose size (``sample``) the result states.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavferry.core import limits
from mavferry.core.scenario import Scenario
from mavferry.dtn.metrics import ReplayResult, replay, timeline_ad


@dataclass(frozen=True)
class Visit:
    """One visit completion: the node (scenario index) and when it completed (s)."""

    node: int
    time_s: float


@dataclass(frozen=True)
class TimelineFigures:
    """One timeline's figures: exact from the closed form, the CI from the sampled replay."""

    ad_s: float
    """Exact expected AD of the messages the timeline delivers (s; :func:`timeline_ad`)."""
    delivery_ratio: float
    """Exact expected share of the window's messages the timeline delivers."""
    ci95_s: float
    """Half-width of the 95 % CI of the sampled replay's AD (one traffic realisation)."""
    sample: ReplayResult
    """The sampled replay itself (its AD, messages and ``share`` of the traffic)."""


def figures(
    nodes: Sequence[int],
    times: Sequence[float],
    rates: np.ndarray,
    *,
    start_s: float,
    end_s: float,
    seed: int,
    max_messages: int | None = limits.SIM_MESSAGE_BUDGET,
) -> TimelineFigures:
    """Exact figures of ``[start_s, end_s]`` on the timeline and a seeded sampled replay."""
    exact = timeline_ad(nodes, times, rates, start_s=start_s, end_s=end_s)
    sample = replay(
        nodes, times, rates, start_s=start_s, end_s=end_s, rng=np.random.default_rng(seed),
        max_messages=max_messages,
    )  # fmt: skip
    return TimelineFigures(exact.ad_s, exact.delivery_ratio, sample.ci95_s, sample)


@dataclass(frozen=True)
class Comparison:
    """The planned and the flown timeline's figures over one window."""

    planned: TimelineFigures
    flown: TimelineFigures
    flown_flight: TimelineFigures
    """Over the whole flown timeline: its ``delivery_ratio`` is the mission's."""
    window_s: float
    """Messages generated in [0, window_s] after the first visit are compared."""

    @property
    def relative_gap(self) -> float:
        """(flown AD - planned AD) / planned AD (exact figures)."""
        return (self.flown.ad_s - self.planned.ad_s) / self.planned.ad_s

    @property
    def sim_messages(self) -> int:
        """Messages simulated by the sampled replay of the flown window."""
        return self.flown.sample.generated

    @property
    def sim_share(self) -> float:
        """Share of the traffic that replay simulated (1: all of it)."""
        return self.flown.sample.share


def aligned(visits: Sequence[Visit]) -> tuple[list[int], list[float]]:
    """Nodes and times with the first visit at t = 0."""
    if not visits:
        raise ValueError("an empty timeline")
    t0 = visits[0].time_s
    return [v.node for v in visits], [v.time_s - t0 for v in visits]


def compare_timelines(
    scenario: Scenario,
    planned: Sequence[Visit],
    flown: Sequence[Visit],
    *,
    lap_visits: int,
    seed: int = 0,
    max_messages: int | None = limits.SIM_MESSAGE_BUDGET,
) -> Comparison:
    """Exact figures of both timelines and the same seeded sampled messages on each (see
    the module docstring; ``max_messages`` per replay).

    The comparison window ends two planned laps before the planned timeline ends
    (``lap_visits`` visits per lap), so that in the plan every message of the
    window is delivered; with fewer than three laps the whole plan is used.
    """
    p_nodes, p_times = aligned(planned)
    f_nodes, f_times = aligned(flown)
    slack = 2 * lap_visits
    window = p_times[-1 - slack] if len(p_times) > slack + lap_visits else p_times[-1]
    if not window > 0:
        raise ValueError("the planned timeline is too short to compare")
    rates = scenario.rate_matrix
    plan = figures(p_nodes, p_times, rates, start_s=0.0, end_s=window, seed=seed,
                   max_messages=max_messages)  # fmt: skip
    fly = figures(f_nodes, f_times, rates, start_s=0.0, end_s=window, seed=seed,
                  max_messages=max_messages)  # fmt: skip
    end = f_times[-1]
    if end > 0:
        whole = figures(f_nodes, f_times, rates, start_s=0.0, end_s=end, seed=seed + 1,
                        max_messages=max_messages)  # fmt: skip
    else:
        empty = ReplayResult(math.nan, math.nan, 0.0, 0, 0)
        whole = TimelineFigures(math.nan, 0.0, math.nan, empty)
    return Comparison(planned=plan, flown=fly, flown_flight=whole, window_s=window)
