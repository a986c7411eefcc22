"""Observations and actions relative to a reference cycle ρ: ``Ferry-v0``'s spaces that do not
grow with N (issue 28, off-the-shelf RL at scale).

The node-indexed observation of :class:`mavferry.dtn.env.FerryEnv` has N² + 2N entries and
its action space N: an MLP sees every node as a different input, nothing it learns about one
node carries to another, and at 20 nodes MaskablePPO at its defaults wanders (issue 28). This
module describes the state the way the anchored td0 learner does (docs/learners.md, "At
20-80 nodes"): relative to a reference cycle ρ = v_0 … v_{m−1} (a route visiting every node),
at the phase q of ρ the ferry is in, with a fixed number K of *action slots*:

- slot 0: **the next visit of ρ**, v_{q+1};
- slots 1 … K−1: **a skip to one of the K−1 nearest other nodes** of the current one (by leg
  time, ρ's next excluded), nearest first; a slot with no node (N − 1 < K) is masked.

For each slot the expected consequence on the expected-count model is scored by the *value
of flying ρ afterwards* (a policy-improvement step over ρ, as in anchored td0): with the
discount β_a (``beta``) and g(x) = (1 − e^{−β_a x}) / β_a,

    V^ρ(s, q) = −c Σ_ij waiting_ij g(R_q[i] + R_{n(q,i)}[j]) − c Σ_j aboard_j g(R_q[j]) + Φ_q
    Q_k      = r_k + e^{−β_a t_k} V^ρ(s'_k, q'_k)

R_q[w] is the time from visit q to ρ's next visit of w, n(q, i) the index of that visit
(:func:`mavferry.timing.adsearch.tables`), r_k the scaled eq. 6 reward of the leg (β_a), s'_k
the expected state on arrival (messages generated during t_k, the exchange at the node), q'_k
the next visit of that node in ρ after q, and c = 1 / (F · mean_leg²). Each message costs
exactly g(its remaining delay) under eq. 6, so V^ρ is the exact discounted value of flying ρ
for ever from s; Φ_q is the cost of the traffic not yet generated, in closed form (below).

The phase q is part of the state (the env's :attr:`~mavferry.dtn.env.FerryEnv.phase`): after a
reset, the first visit of the start node in ρ; after flying to node u, the next visit of u in
ρ after q (slot 0: q + 1). A node ρ visits twice is so told apart by where in ρ the ferry
is, not guessed from the counts.

**Observation** (``4 K + 1`` floats, whatever N): per slot k, ``[valid_k, (Q_k − Q_0) / S,
t_k / mean_leg, r_k / S]`` (invalid slots all 0), then ``N₀ / (F · AD_ρ)``: the backlog over
ρ's steady-state backlog (Little's law: F · AD_ρ messages in the system). S = c F (AD_ρ ℓ +
ℓ²/2), ℓ = L_ρ / m, the scaled eq. 6 cost of a mean leg of ρ in steady state, so that the
advantages are in "legs of cost". Slot 0's advantage is 0 by construction; a positive value
in another slot is a skip that the model says beats ρ.

**Φ in closed form.** A message i→j generated at s during leg p of ρ (visit p at T_p, leg
ℓ_p) is delivered at D = T_p + R_p[i] + R_{n(p,i)}[j], costing ∫_s^D e^{−β t} dt; integrated
over the leg, ``h_p = Σ_ij λ_ij [(1 − e^{−β ℓ_p}) / β − ℓ_p e^{−β Del_p[i,j]}] / β`` (Del_p =
D − T_p), and over the laps from phase q, ``Φ_q = −c Σ_p e^{−β τ_qp} h_p / (1 − e^{−β L})``
with τ_qp = (T_p − T_q) mod L. It equals the discounted sum of eq. 6 rewards of flying ρ
from empty buffers (tests/test_env_reference.py checks V^ρ against a long expected-count
rollout).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mavferry.dtn.model import FerryModel, reward_integrals
from mavferry.timing import adsearch

#: Default number of action slots (ρ's next and 7 nearest other nodes).
DEFAULT_SLOTS = 8
#: Default discount of the features (1/s): the anchored learner's ``anchor_beta``.
DEFAULT_BETA = 0.001
#: Features per slot in the observation.
SLOT_FEATURES = 4


class ReferenceFrame:
    """Slots, phase and features of states relative to the reference cycle ``ref`` (module
    docstring), on the constant-velocity legs of ``model``'s scenario."""

    def __init__(
        self,
        model: FerryModel,
        ref: Sequence[int],
        *,
        slots: int = DEFAULT_SLOTS,
        beta: float = DEFAULT_BETA,
    ) -> None:
        if model.multicopter:
            raise ValueError("a reference frame is for the constant-velocity model only")
        if slots < 1:
            raise ValueError(f"slots = {slots} must be >= 1")
        if not (beta > 0 and math.isfinite(beta)):
            raise ValueError(f"reference beta = {beta} must be a number > 0 (1/s)")
        sc = model.scenario
        n = sc.n
        self.ref = np.asarray([int(x) for x in ref], dtype=np.intp)
        if not adsearch.valid_cycle(self.ref) or sorted(set(self.ref.tolist())) != list(range(n)):
            raise ValueError("the reference cycle must visit every node, none twice in a row")
        self.n, self.m, self.slots, self.beta = n, len(self.ref), int(slots), float(beta)
        self.legs = np.asarray(sc.leg_time_s, dtype=float)
        self.rates = np.asarray(sc.rate_matrix, dtype=float)
        self.out_rate = self.rates.sum(axis=1)
        self.total_rate = float(self.rates.sum())
        self.mean_leg_s = model.mean_leg_s
        self.c = 1.0 / (self.total_rate * self.mean_leg_s**2)
        self.tab = adsearch.tables(self.legs, self.rates, self.ref)
        self.ad_s = self.tab.J / (self.total_rate * self.tab.lap)
        """Analytic AD of ρ (s)."""
        ell = self.tab.lap / self.m
        self.step_cost = self.c * self.total_rate * (self.ad_s * ell + ell * ell / 2)
        """S: scaled eq. 6 cost of a mean leg of ρ in steady state (module docstring)."""
        self.visits = [np.flatnonzero(self.ref == k) for k in range(n)]
        self.near = np.argsort(
            np.where(np.eye(n, dtype=bool), np.inf, self.legs), axis=1, kind="stable"
        )[:, : n - 1]
        self.phi = self._phi()

    @property
    def obs_size(self) -> int:
        """Length of the observation vector: 4 K + 1."""
        return SLOT_FEATURES * self.slots + 1

    def _g(self, x: np.ndarray) -> np.ndarray:
        return -np.expm1(-self.beta * x) / self.beta

    def _delivery(self, q: np.ndarray | int) -> np.ndarray:
        """(…, N, N) time from visit q until ρ delivers a message waiting at i for j."""
        r = self.tab.R[q]
        return r[..., :, None] + self.tab.R[self.tab.nxt[q]]

    def _phi(self) -> np.ndarray:
        """(m,) Φ_q in closed form (module docstring)."""
        b, tab = self.beta, self.tab
        ps = np.arange(self.m)
        dl = self._delivery(ps)  # (m, N, N)
        ell = tab.ell
        h = (
            self.total_rate * (-np.expm1(-b * ell)) / b
            - ell * (self.rates[None] * np.exp(-b * dl)).sum(axis=(1, 2))
        ) / b
        t0 = np.concatenate(([0.0], np.cumsum(ell)[:-1]))
        tau = np.mod(t0[None, :] - t0[:, None], tab.lap)
        return -self.c * (np.exp(-b * tau) @ h) / (-math.expm1(-b * tab.lap))

    # ---- state ------------------------------------------------------------------------
    def start_phase(self, pos: int) -> int:
        """The phase after a reset at ``pos``: its first visit in ρ."""
        return int(self.visits[pos][0])

    def next_phase(self, q: int, node: int) -> int:
        """The phase after flying from visit q to ``node``: its next visit in ρ after q."""
        return int(self.tab.nxt[q, node])

    def slot_nodes(self, q: int, pos: int) -> np.ndarray:
        """(K,) the node of each slot at visit q (the ferry at ``pos``), −1 where a slot has
        none."""
        nxt = int(self.ref[(q + 1) % self.m])
        out = np.full(self.slots, -1, dtype=np.intp)
        out[0] = nxt
        others = self.near[pos][self.near[pos] != nxt][: self.slots - 1]
        out[1 : 1 + len(others)] = others
        return out

    def value(self, waiting: np.ndarray, aboard: np.ndarray, q: int) -> float:
        """V^ρ(s, q): the scaled discounted value of flying ρ for ever from visit q."""
        held = float((waiting * self._g(self._delivery(q))).sum())
        ride = float(aboard @ self._g(self.tab.R[q]))
        return -self.c * (held + ride) + float(self.phi[q])

    def slot_q(
        self, waiting: np.ndarray, aboard: np.ndarray, pos: int, q: int, nodes: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For the valid slots' ``nodes`` at visit q: (Q_k, r_k, t_k) on the expected-count
        model."""
        t = self.legs[pos, nodes]
        n0 = float(waiting.sum() + aboard.sum())
        r = -self.c * reward_integrals(n0, self.total_rate, t, self.beta)
        out = np.empty(len(nodes))
        for k, (u, tk) in enumerate(zip(nodes.tolist(), t.tolist(), strict=True)):
            w = waiting + tk * self.rates
            a = aboard.astype(float)
            a[u] = 0.0
            a += w[u]
            w[u] = 0.0
            out[k] = r[k] + math.exp(-self.beta * tk) * self.value(w, a, int(self.tab.nxt[q, u]))
        return out, r, t

    def observe(self, waiting: np.ndarray, aboard: np.ndarray, pos: int, q: int) -> np.ndarray:
        """The observation at visit q (module docstring), float32, length 4 K + 1."""
        nodes = self.slot_nodes(q, pos)
        ok = nodes >= 0
        qv, r, t = self.slot_q(waiting, aboard, pos, q, nodes[ok])
        feats = np.zeros((self.slots, SLOT_FEATURES))
        feats[ok, 0] = 1.0
        feats[ok, 1] = (qv - qv[0]) / self.step_cost
        feats[ok, 2] = t / self.mean_leg_s
        feats[ok, 3] = r / self.step_cost
        backlog = float(waiting.sum() + aboard.sum()) / (self.total_rate * self.ad_s)
        return np.concatenate([feats.reshape(-1), [backlog]]).astype(np.float32)
