"""Rollout with several base policies (issue 26, third round): the oracle cycle and the same
cycle with the nodes believed idle skipped.

Bertsekas, *Rollout, Policy Iteration and Distributed Reinforcement Learning* (2020), §2.4,
"rollout with multiple heuristics": score every candidate move u under each base policy b,
Q̃(x, u) = min_b Q_b(x, u), and take the minimiser. The superheuristic "the best base from
here" has cost min_b J_b(x), and the rollout's cost is never above it under the model (the
argument of :class:`mavferry.planners.online.RolloutController`, with min_b J_b in place of
J_base) — against every base at once.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mavferry.core.scenario import Scenario
from mavferry.dtn.online import Belief
from mavferry.planners.online import RolloutController, rollout_controller

#: A big time for the compacted plans' empty slots: past any horizon, so never visited.
_NEVER_S = 1e18


class MultiBaseRollout(RolloutController):
    """:class:`~mavferry.planners.online.RolloutController` whose plans are scored under two
    bases or more, the cycle and the cycle *skipping the idle nodes*, each plan's score the
    lowest (:meth:`score`). After the move (one or two steps) a plan's continuation is the
    cycle from the phase; its skipping twin drops from that continuation every visit of a
    node believed idle within the first ``skip_laps`` laps of the plan: live, nothing aboard
    for it, fewer than ``idle_waiting`` messages believed waiting there, and a believed rate
    below ``idle_rate`` times its long-run mean (an on/off source believed off). The phase
    is the cycle's either way (the skipping twin is the cycle's subsequence), so the ferry
    resumes the cycle at the chosen node as the one-base rollout does; the decision's
    default is still the cycle's next visit, any other move wins only by the margin.
    ``others``: more base cycles (e.g. the shortest tour), each plan's continuation after its
    move then the cycle from the first occurrence of the move's last node. Everything else
    (drain, lookahead, guard, variant by knowledge mode) is the parent's."""

    def __init__(
        self,
        cycle: list[int],
        legs: np.ndarray,
        *,
        skip_laps: float = 1.0,
        idle_waiting: float = 1.0,
        idle_rate: float = 0.5,
        others: tuple[list[int], ...] = (),
        **kw: Any,
    ) -> None:
        kw.setdefault("name", "rollout-mb")
        self.skip_laps, self.idle_waiting, self.idle_rate = skip_laps, idle_waiting, idle_rate
        self.others = [np.asarray(c) for c in others]
        self._prefix = 1
        super().__init__(cycle, legs, **kw)

    def tables_reach_s(self) -> float:
        """The parent's plan tails, ``skip_laps`` laps longer (the skipping twins need them)."""
        return super().tables_reach_s() + self.skip_laps * self.lap_s

    def _set_legs(self, legs: np.ndarray) -> None:
        """The parent's, and the tails of the other base cycles over the scoring window."""
        super()._set_legs(legs)
        reach = self.horizon_s + self.drain_s
        self._other_tails = []
        for cyc in self.others:  # from node k: the visits after k's first occurrence
            step = legs[cyc, np.roll(cyc, -1)]
            m = int(np.ceil(reach / step.sum()) + 1) * len(cyc)
            first = {int(k): q for q, k in reversed(list(enumerate(cyc)))}
            at = np.array([first.get(k, -1) for k in range(legs.shape[0])])
            ahead = (at[:, None] + 1 + np.arange(m)[None, :]) % len(cyc)
            offs = np.cumsum(step[(ahead - 1) % len(cyc)], axis=1)
            self._other_tails.append((cyc[ahead], np.where(at[:, None] < 0, _NEVER_S, offs)))

    def plans(self, pos: int, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The parent's one-step plans (the move is one visit)."""
        self._prefix = 1
        return super().plans(pos, candidates)

    def plans2(
        self, pos: int, firsts: np.ndarray, live: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The parent's two-step plans (the move is two visits)."""
        self._prefix = 2
        return super().plans2(pos, firsts, live)

    def idle(self, belief: Belief) -> np.ndarray:
        """(N,) bool: the nodes the skipping base leaves out (class docstring)."""
        rate = belief.rates.sum(axis=1)
        ref = rate if self.mean_rates is None else self.mean_rates.sum(axis=1)
        return (
            ~belief.down
            & (belief.aboard <= 0)
            & (belief.waiting.sum(axis=1) < self.idle_waiting)
            & (rate < self.idle_rate * ref)
        )

    def skipping(
        self, belief: Belief, seqs: np.ndarray, times: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The skipping twins of the plans (nodes, times), or None if no visit is dropped; the
        empty slots at the end get times past any horizon."""
        idle = self.idle(belief)
        drop = idle[seqs] & (times < self._prefix_end(times) + self.skip_laps * self.lap_s)
        drop[:, : self._prefix] = False
        if not drop.any():
            return None
        order = np.argsort(drop, axis=1, kind="stable")  # kept visits first, in order
        nodes = np.take_along_axis(seqs, order, axis=1)
        kept = ~np.take_along_axis(drop, order, axis=1)
        step = self.legs[nodes[:, :-1], nodes[:, 1:]]
        t = np.concatenate([times[:, :1], times[:, :1] + np.cumsum(step, axis=1)], axis=1)
        return nodes, np.where(kept, t, _NEVER_S + np.arange(seqs.shape[1]))

    def _prefix_end(self, times: np.ndarray) -> np.ndarray:
        return times[:, self._prefix - 1 : self._prefix]

    def score(self, belief: Belief, seqs: np.ndarray, times: np.ndarray) -> np.ndarray:
        """min over the bases of the plan's cost (:func:`rollout_costs` on the belief)."""
        cost = super().score(belief, seqs, times)
        twin = self.skipping(belief, seqs, times) if self.skip_laps > 0 else None
        if twin is not None:
            cost = np.minimum(cost, super().score(belief, *twin))
        pre, last = self._prefix, seqs[:, self._prefix - 1]
        for nodes, offs in self._other_tails:
            t = np.concatenate([times[:, :pre], times[:, pre - 1 : pre] + offs[last]], axis=1)
            seq = np.concatenate([seqs[:, :pre], nodes[last]], axis=1)
            cost = np.minimum(cost, super().score(belief, seq, t))
        return cost


def multibase_controller(scenario: Scenario, route: Any = None, **kw: Any) -> MultiBaseRollout:
    """:class:`MultiBaseRollout` built as :func:`mavferry.planners.online.rollout_controller`
    builds the one-base rollout (its rates relaxing to the long-run means on on/off traffic)."""
    ctl = rollout_controller(scenario, route, cls=MultiBaseRollout, **kw)
    assert isinstance(ctl, MultiBaseRollout)
    return ctl


__all__ = ["MultiBaseRollout", "multibase_controller"]
