"""Planned vs flown: replay the same seeded traffic on two visit timelines.

A timeline is the list of visit completions of the cycle's nodes (node index,
seconds), on any clock. Both are aligned on their first visit (t = 0 there), the
same Poisson messages (same seed, same window) are replayed on each, and the
average delays are compared: this is how ``validate`` proves that the vehicle
delivers the delay the planner promised.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavferry.core.scenario import Scenario
from mavferry.dtn.metrics import ReplayResult, replay


@dataclass(frozen=True)
class Visit:
    """One visit completion: the node (scenario index) and when it completed (s)."""

    node: int
    time_s: float


@dataclass(frozen=True)
class Comparison:
    """The result of replaying one traffic sample on the planned and the flown timeline."""

    planned: ReplayResult
    flown: ReplayResult
    flown_flight: ReplayResult
    """Replay over the whole flown timeline: its ``delivery_ratio`` is the mission's."""
    window_s: float
    """Messages generated in [0, window_s] after the first visit are compared."""

    @property
    def relative_gap(self) -> float:
        """(flown AD - planned AD) / planned AD."""
        return (self.flown.ad_s - self.planned.ad_s) / self.planned.ad_s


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
) -> Comparison:
    """Replay the same seeded messages on both timelines (see the module docstring).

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
    plan = replay(
        p_nodes, p_times, rates, start_s=0.0, end_s=window, rng=np.random.default_rng(seed)
    )
    fly = replay(
        f_nodes, f_times, rates, start_s=0.0, end_s=window, rng=np.random.default_rng(seed)
    )
    end = f_times[-1]
    whole = (
        replay(f_nodes, f_times, rates, start_s=0.0, end_s=end, rng=np.random.default_rng(seed + 1))
        if end > 0
        else ReplayResult(math.nan, math.nan, 0.0, 0, 0)
    )
    return Comparison(planned=plan, flown=fly, flown_flight=whole, window_s=window)
