"""The online ferry: one event-driven simulator for traffic nobody knows in advance.

:class:`OnlineSim` draws a scenario's traffic (:mod:`mavferry.dtn.traffic`: Poisson,
on/off bursts, a schedule, outages) message by message, and flies a ferry that decides
at every node where to go next. A *controller* (:class:`Controller`) makes that decision
from a :class:`Belief`, the state the ferry believes under its :class:`Knowledge`:

- ``full``: the true buffers of every node, the true current rates λ_ij(t) (on/off
  state, schedule period) and which nodes are up;
- ``observed``: only what it picks up. The buffer of node i is believed to be
  λ̂_ij · (t − last pick-up at i); node i is believed down for ``probe_s`` after the
  ferry found it down;
- ``beacons``: every up node reports its buffer counts each ``beacon_period_s`` (phases
  drawn from the seed) over a low-rate link, arriving ``beacon_delay_s`` later; the
  belief is the latest report received (or the last pick-up, whichever is later) plus
  λ̂ · elapsed. A node whose latest due report did not come is believed down.

The ferry always knows what it carries (``aboard``). Rates are estimated online (both
``observed`` and ``beacons``) from every observation of a source i: the messages it
generated over a window (o, τ] of length Δ (known exactly at a pick-up, messages carry
their generation time, or from a report), with exponential forgetting of time
constant M = ``memory_s``::

    A_ij ← A_ij · e^{-(τ - τ_i)/M} + c_ij,   B_i ← B_i · e^{-(τ - τ_i)/M} + Δ,
    λ̂_ij = (A_ij + λ₀ s₀) / (B_i + s₀)

— the posterior mean of a Gamma(λ₀ s₀, s₀) prior (``prior_rate`` λ₀ msg/s per pair,
worth ``prior_s`` s₀ seconds of observation) updated by Poisson counts. With M = ∞ it
converges to λ_ij at the rate of a Poisson mean, |λ̂ − λ| = O(√(λ/T)).

Timing is the constant model of the referee (leg = d/v + hover_s; waiting at a node
lasts the shortest leg, like :class:`mavferry.dtn.env.FerryEnv`). A visit to an up
node delivers every message aboard for it and picks up everything it holds; a visit to
a down node does nothing (no radio). Nothing is ever dropped: messages for a down node
stay aboard, messages at a down node stay there.

Figures (:class:`OnlineResult`): the AD of the messages generated in
[``warmup_s``, ``horizon_s``) and delivered by the end of the drain, with a 95 % CI from
``batches`` batch means over generation time; the delivery ratio of the messages
generated before ``horizon_s`` and delivered by then; ``lost``: messages generated
before ``horizon_s`` still undelivered ``drain_s`` after it (the ferry keeps flying,
and traffic keeps coming, during the drain). :meth:`OnlineSim.window_ad` bins the same
messages into windows of generation time (AD over time, :class:`DelaySeries`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol

import numpy as np

from mavferry.core.scenario import Scenario
from mavferry.dtn.metrics import t975
from mavferry.dtn.traffic import Realisation, generate
from mavferry.timing.flight import FlightModel
from mavferry.timing.legs import FlightState

KnowledgeMode = Literal["full", "observed", "beacons"]
KNOWLEDGE_MODES: tuple[str, ...] = ("full", "observed", "beacons")
Estimator = Literal["gamma", "onoff"]
ESTIMATORS: tuple[str, ...] = ("gamma", "onoff")


@dataclass(frozen=True)
class Knowledge:
    """What the ferry knows in flight (module docstring)."""

    mode: KnowledgeMode = "full"
    beacon_period_s: float = 60.0
    """``beacons``: each up node reports its buffer counts this often (s)."""
    beacon_delay_s: float = 2.0
    """``beacons``: a report arrives this long after it was sent (s)."""
    prior_rate: float = 0.05
    """λ₀: prior mean rate of every pair (msg/s; the seed networks' base rate)."""
    prior_s: float = 60.0
    """s₀: weight of the prior, in seconds of observation of a source."""
    memory_s: float = 1800.0
    """M: forgetting time constant of the rate estimates (s); ``inf``: never forget."""
    probe_s: float = 600.0
    """``observed``: a node found down is believed down this long, then visited again."""
    estimator: Estimator = "gamma"
    """How ``observed`` and ``beacons`` turn observations into rates and counts: ``gamma``
    (λ̂ with forgetting, module docstring) or ``onoff`` (on/off traffic only: the posterior
    probability that each source is on, :func:`onoff_quiet_posterior`; the ferry knows the
    traffic *model* — each pair's on rate, the mean on/off periods and the off factor, as
    the oracle fixed cycle does — not its state)."""

    def __post_init__(self) -> None:
        if self.mode not in KNOWLEDGE_MODES:
            raise ValueError(f"knowledge {self.mode!r} is not one of {', '.join(KNOWLEDGE_MODES)}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator {self.estimator!r} is not one of {', '.join(ESTIMATORS)}")
        for name in ("beacon_period_s", "prior_s", "memory_s", "probe_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)} must be > 0")
        if not (self.beacon_delay_s >= 0 and self.prior_rate >= 0):
            raise ValueError("beacon_delay_s and prior_rate must be >= 0")


def onoff_quiet_posterior(
    p_on: float, gap_s: float, to_off_hz: float, to_on_hz: float, lam_off: float, lam_on: float
) -> float:
    """P(on at the end of a gap of ``gap_s`` with no arrival | P(on) = ``p_on`` at its start)
    for a two-state Markov-modulated Poisson source (the forward filter of its hidden state):
    the unnormalised law is (1 − p, p) · exp(A g), A = Q − diag(λ_off, λ_on), Q the generator
    (off → on at ``to_on_hz``, on → off at ``to_off_hz``). A is 2 × 2 with real distinct
    eigenvalues μ₊ > μ₋ (its discriminant is at least the product of the switching rates), so
    exp(A g) ∝ (A − μ₋ I) − e^{(μ₋ − μ₊) g} (A − μ₊ I) up to the factor e^{μ₊ g}/(μ₊ − μ₋),
    which the normalisation drops (no overflow for long gaps)."""
    a = np.array([[-to_on_hz - lam_off, to_on_hz], [to_off_hz, -to_off_hz - lam_on]])
    half_tr = 0.5 * (a[0, 0] + a[1, 1])
    disc = math.sqrt(0.25 * (a[0, 0] - a[1, 1]) ** 2 + to_on_hz * to_off_hz)
    mu_p, mu_m = half_tr + disc, half_tr - disc
    eye = np.eye(2)
    m = (a - mu_m * eye) - math.exp((mu_m - mu_p) * gap_s) * (a - mu_p * eye)
    w = np.array([1.0 - p_on, p_on]) @ m
    tot = float(w.sum())
    return float(w[1] / tot) if tot > 0 else p_on


@dataclass(frozen=True)
class Belief:
    """The state a controller decides on, at a visit completion."""

    time_s: float
    pos: int
    prev: int | None
    waiting: np.ndarray
    """(N, N) believed messages waiting at node i for j."""
    aboard: np.ndarray
    """(N,) messages aboard per destination (always exact)."""
    rates: np.ndarray
    """(N, N) believed current rates (msg/s)."""
    down: np.ndarray
    """(N,) bool: nodes believed down."""


class Controller(Protocol):
    """Chooses the next node at every visit."""

    name: str

    def reset(self, sim: OnlineSim) -> None:
        """Called once before the flight (the scenario, the leg times, the knowledge)."""
        ...

    def decide(self, belief: Belief) -> int:
        """The next node (``belief.pos`` means: wait there for the shortest leg)."""
        ...


@dataclass(frozen=True)
class OnlineResult:
    """What one online flight delivered (module docstring)."""

    controller: str
    knowledge: str
    ad_s: float
    ad_ci95_s: float
    delivery_ratio: float
    lost: int
    generated: int
    """Messages generated in [0, horizon_s)."""
    counted: int
    """Messages in the AD (generated in [warmup_s, horizon_s), delivered)."""
    horizon_s: float
    warmup_s: float
    drain_s: float
    decisions: int
    batch_ad_s: tuple[float, ...]
    """AD of each batch of generation time (for plots of AD over time); an empty batch is the
    one ``math.nan`` object, so that equal flights compare equal."""
    batch_start_s: tuple[float, ...]
    visit_nodes: tuple[int, ...]
    visit_times_s: tuple[float, ...]
    visit_up: tuple[bool, ...]
    estimator: str = "gamma"
    """The rate estimator of the belief flown (:attr:`Knowledge.estimator`; moot under ``full``)."""
    decide_ms_mean: float = field(default=math.nan, compare=False)
    """Mean wall time of a decision (ms); not part of equality (not deterministic)."""
    decide_ms_max: float = field(default=math.nan, compare=False)

    def to_json(self) -> dict[str, object]:
        """The ``--json`` document (without the visit log)."""
        return {
            "controller": self.controller,
            "knowledge": self.knowledge,
            "estimator": self.estimator,
            "ad_s": self.ad_s,
            "ad_ci95_s": self.ad_ci95_s,
            "delivery_ratio": self.delivery_ratio,
            "lost": self.lost,
            "generated": self.generated,
            "counted": self.counted,
            "horizon_s": self.horizon_s,
            "warmup_s": self.warmup_s,
            "drain_s": self.drain_s,
            "decisions": self.decisions,
            "visits": len(self.visit_nodes),
            "decide_ms_mean": self.decide_ms_mean,
            "decide_ms_max": self.decide_ms_max,
            "batch_ad_s": list(self.batch_ad_s),
            "batch_start_s": list(self.batch_start_s),
        }


@dataclass(frozen=True)
class DelaySeries:
    """AD over time (:meth:`OnlineSim.window_ad`): the mean delay of the messages generated in
    each window of generation time, over the counted span [``warmup_s``, ``horizon_s``)."""

    window_s: float
    start_s: tuple[float, ...]
    """Start of each window; the last one ends at the horizon (it may be shorter)."""
    ad_s: tuple[float, ...]
    """Mean delay of the window's delivered messages (``math.nan`` for none)."""
    delivered: tuple[int, ...]
    """Messages of the window in the AD (delivered by the end of the flight): the weights,
    so that sum(delivered · ad_s) / sum(delivered) is the flight's ``ad_s``."""

    def to_json(self) -> dict[str, object]:
        """Lists of the fields."""
        return {"window_s": self.window_s, "start_s": list(self.start_s),
                "ad_s": list(self.ad_s), "delivered": list(self.delivered)}  # fmt: skip


@dataclass(frozen=True)
class StepInfo:
    """What one action did."""

    duration_s: float
    up: bool
    """The node reached was up (messages exchanged)."""
    delays_s: np.ndarray
    """Delays of the messages delivered on arrival."""
    accrued: float
    """∫ N(t) e^{-β(t - t₀)} dt over the action, N the true undelivered messages (eq. 6
    without its sign, exact on the message arrivals); 0 when the sim has no ``beta``."""


class OnlineSim:
    """The event-driven online ferry (module docstring). Deterministic for a seed.

    ``step(k)`` flies to k and makes the visit; :meth:`belief` is the state a
    controller sees; :func:`run` flies a controller until :attr:`done`. ``leg_time_s``
    (N×N, default the scenario's) replaces the leg times, e.g. :func:`stop_to_stop_legs`.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        horizon_s: float,
        knowledge: Knowledge | None = None,
        seed: int = 0,
        warmup_s: float | None = None,
        drain_s: float = 3600.0,
        start: int = 0,
        batches: int = 20,
        beta: float | None = None,
        leg_time_s: np.ndarray | None = None,
    ) -> None:
        if not horizon_s > 0 or not drain_s >= 0:
            raise ValueError("horizon_s must be > 0 and drain_s >= 0")
        self.scenario = scenario
        self.knowledge = knowledge or Knowledge()
        self.horizon_s = float(horizon_s)
        self.warmup_s = 0.1 * self.horizon_s if warmup_s is None else float(warmup_s)
        if not 0 <= self.warmup_s < self.horizon_s:
            raise ValueError(f"warmup_s = {self.warmup_s} must be in [0, horizon_s)")
        self.drain_s = float(drain_s)
        self.batches = batches
        self.beta = beta
        self.seed = seed
        n = scenario.n
        self.n = n
        self.real: Realisation = generate(scenario, self.horizon_s + self.drain_s, seed=seed)
        self.legs = np.asarray(scenario.leg_time_s if leg_time_s is None else leg_time_s)
        if self.legs.shape != (n, n):
            raise ValueError(f"leg_time_s has shape {self.legs.shape}, not ({n}, {n})")
        self.wait_s = float(self.legs[~np.eye(n, dtype=bool)].min())
        rng = np.random.default_rng([seed, 18])
        self.beacon_phase_s = rng.uniform(0.0, self.knowledge.beacon_period_s, size=n)
        # ---- true state
        self.t = 0.0
        self.pos = start
        self.prev: int | None = None
        self.ptr = np.zeros((n, n), dtype=np.int64)  # first message of pair (i, j) not picked up
        self.aboard = np.zeros(n, dtype=np.int64)
        self._aboard_gen: list[list[np.ndarray]] = [[] for _ in range(n)]
        self._gen_h = [
            int(np.searchsorted(g, self.horizon_s, side="left")) for g in self.real.gen_s
        ]
        self.generated_h = int(sum(self._gen_h))
        self._delivered_h = 0  # delivered messages generated before the horizon
        self._delivered_by_h = 0  # ... and delivered before it
        self._delivered_total = 0
        self._del_gen: list[np.ndarray] = []
        self._del_delay: list[np.ndarray] = []
        self.visits: list[tuple[int, float, bool]] = [(start, 0.0, self.real.up(start, 0.0))]
        self.decisions = 0
        # ---- belief
        self.last_pick = np.zeros(n)  # buffers are empty (and known to be) at t = 0
        self.est_a = np.zeros((n, n))
        self.est_b = np.zeros(n)
        self.est_t = np.zeros(n)
        self.obs_until = np.zeros(n)
        self.seen_down_at = np.full(n, -math.inf)
        self.beacon_seen = np.full(n, -1, dtype=np.int64)  # last beacon index processed
        self.beacon_t = np.full(
            n, -math.inf
        )  # send time of the last report received from an up node
        self.beacon_count = np.zeros((n, n))
        self._keys: list[np.ndarray] | None = None
        self._offs: list[np.ndarray] = []
        self._span = 0.0
        self._set_estimator()

    def _set_estimator(self) -> None:
        """The state of the knowledge's rate estimator (``onoff``: the model's parameters and
        each source's posterior, the prior p_on at t = 0)."""
        scenario, n = self.scenario, self.n
        self._onoff = self.knowledge.estimator == "onoff" and self.knowledge.mode != "full"
        if self.knowledge.estimator == "onoff":
            tr = scenario.traffic
            if tr.model != "onoff" or not tr.mean_off_s > 0:
                raise ValueError(
                    f"{scenario.name}: the onoff estimator needs on/off traffic (model = "
                    f"{tr.model!r}, mean_off_s = {tr.mean_off_s})"
                )
            self._on_rates = np.asarray(scenario.rate_matrix, dtype=float)
            self._on_p = tr.p_on
            self._on_tau = 1.0 / (1.0 / tr.mean_on_s + 1.0 / tr.mean_off_s)
            self._off_f = tr.off_factor
            self.on_post = np.full(n, tr.p_on)
            """P(source i on at ``obs_until[i]``) (the first state is drawn from p_on)."""

    def use_estimator(self, estimator: str) -> None:
        """Fly with the knowledge's ``estimator`` replaced (a controller's choice, made in its
        ``reset``, :class:`mavferry.planners.online.RolloutController`): only before the first
        step, so that every observation goes through the one estimator; the flight's
        :class:`OnlineResult` records the estimator flown."""
        if self.decisions or len(self.visits) > 1 or self.t > 0:
            raise ValueError("the estimator can only change before the first step")
        self.knowledge = replace(self.knowledge, estimator=estimator)  # type: ignore[arg-type]
        self._set_estimator()

    # ---- true quantities ------------------------------------------------------------
    def _counts(self, i: int, t: float) -> np.ndarray:
        """(N,) messages i → j generated at or before t, for every j, in one searchsorted on
        source i's messages keyed j · span + time (span > every generation time)."""
        if self._keys is None:
            span = self.real.horizon_s + 1.0
            n = self.n
            keys, offs = [], []
            for src in range(n):
                parts = [self.real.pair(src, j) + j * span for j in range(n)]
                keys.append(np.concatenate(parts))
                offs.append(np.concatenate([[0], np.cumsum([len(x) for x in parts])[:-1]]))
            self._keys, self._offs, self._span = keys, offs, span
        q = np.arange(self.n) * self._span + min(t, self._span - 0.5)
        return np.searchsorted(self._keys[i], q, side="right") - self._offs[i]

    def true_waiting(self) -> np.ndarray:
        """(N, N) messages waiting at each node now."""
        w = np.stack([self._counts(i, self.t) for i in range(self.n)]) - self.ptr
        return w.astype(float)

    def undelivered(self) -> int:
        """Messages generated so far and not yet delivered."""
        gen = sum(int(np.searchsorted(g, self.t, side="right")) for g in self.real.gen_s)
        return gen - self._delivered_total

    @property
    def done(self) -> bool:
        """Past the horizon with every message of it delivered, or at the end of the drain."""
        if self.t >= self.horizon_s + self.drain_s:
            return True
        return self.t >= self.horizon_s and self._delivered_h == self.generated_h

    # ---- the rate estimator -----------------------------------------------------------
    def _observe(self, i: int, until: float, *, times_known: bool = True) -> None:
        """Source i's generation over (obs_until[i], until] becomes known (module docstring):
        the messages with their generation times at a pick-up, the counts only in a report."""
        lo = self.obs_until[i]
        if until <= lo:
            return
        c = (self._counts(i, until) - self._counts(i, lo)).astype(float)
        if self._onoff:
            self.on_post[i] = self._on_update(i, lo, until, float(c.sum()), times_known)
        decay = math.exp(-(until - self.est_t[i]) / self.knowledge.memory_s)
        self.est_a[i] = self.est_a[i] * decay + c
        self.est_b[i] = self.est_b[i] * decay + (until - lo)
        self.est_t[i] = until
        self.obs_until[i] = until

    def _on_update(self, i: int, lo: float, until: float, count: float, times_known: bool) -> float:
        """P(source i on at ``until``) after observing its messages over (lo, until].

        With the generation times (a pick-up): the prediction from ``lo`` to the last arrival
        t_a (the relaxation to p_on), Bayes' rule for an arrival there (λ_on against λ_off),
        then :func:`onoff_quiet_posterior` over the quiet (t_a, until]; no arrival: the quiet
        gap from ``lo``. With the count only (a report): the prediction to ``until`` and the
        Poisson likelihood of the count at the on and the off rate over the window (the
        state taken as constant over a window, an approximation for windows short against
        the on/off periods: 60 s reports)."""
        tr = self.scenario.traffic
        lam_on = float(self._on_rates[i].sum())
        lam_off = self._off_f * lam_on
        p, tau, pi0 = self._on_p, self._on_tau, float(self.on_post[i])
        to_off, to_on = 1.0 / tr.mean_on_s, 1.0 / tr.mean_off_s
        if times_known:
            t_a = -math.inf
            for j in range(self.n):
                g = self.real.pair(i, j)
                k = int(np.searchsorted(g, until, side="right"))
                if k > 0 and g[k - 1] > lo:
                    t_a = max(t_a, float(g[k - 1]))
            if t_a == -math.inf:
                return onoff_quiet_posterior(pi0, until - lo, to_off, to_on, lam_off, lam_on)
            pred = p + (pi0 - p) * math.exp(-(t_a - lo) / tau)
            at = pred * lam_on / (pred * lam_on + (1.0 - pred) * lam_off)
            return onoff_quiet_posterior(at, until - t_a, to_off, to_on, lam_off, lam_on)
        d = until - lo
        pred = p + (pi0 - p) * math.exp(-d / tau)
        if lam_on <= 0:
            return pred
        log_on = count * math.log(lam_on * d) - lam_on * d
        if lam_off <= 0:
            if count > 0:
                return 1.0
            log_off = 0.0
        else:
            log_off = count * math.log(lam_off * d) - lam_off * d
        odds = (
            math.exp(max(min(log_off - log_on, 700.0), -700.0)) * (1.0 - pred) / max(pred, 1e-300)
        )
        return 1.0 / (1.0 + odds)

    def _on_now(self) -> np.ndarray:
        """(N,) P(source i on now), predicted from its posterior at ``obs_until``."""
        p = self._on_p
        return p + (self.on_post - p) * np.exp(-(self.t - self.obs_until) / self._on_tau)

    def rate_estimates(self) -> np.ndarray:
        """(N, N) λ̂_ij (module docstring; with the ``onoff`` estimator the expected rate now,
        λ_ij (off + (1 − off) P(on now))); zero diagonal."""
        if self._onoff:
            lam = self._on_rates * (self._off_f + (1.0 - self._off_f) * self._on_now())[:, None]
            np.fill_diagonal(lam, 0.0)
            return lam
        k = self.knowledge
        lam = (self.est_a + k.prior_rate * k.prior_s) / (self.est_b[:, None] + k.prior_s)
        np.fill_diagonal(lam, 0.0)
        return lam

    def _beacons(self) -> np.ndarray:
        """Process the reports received by now; return which nodes are believed down by them."""
        k = self.knowledge
        down = np.zeros(self.n, dtype=bool)
        for i in range(self.n):
            last = math.floor(
                (self.t - k.beacon_delay_s - self.beacon_phase_s[i]) / k.beacon_period_s
            )
            for m in range(int(self.beacon_seen[i]) + 1, last + 1):
                b = self.beacon_phase_s[i] + m * k.beacon_period_s
                if not self.real.up(i, b):
                    continue
                if b > self.last_pick[i]:  # a report newer than the ferry's own last pick-up
                    self._observe(i, b, times_known=False)
                    self.beacon_t[i] = b
                    self.beacon_count[i] = self._counts(i, b) - self.ptr[i]
            if last >= 0:
                self.beacon_seen[i] = max(self.beacon_seen[i], last)
                b_last = self.beacon_phase_s[i] + last * k.beacon_period_s
                down[i] = not self.real.up(i, b_last) and self.last_pick[i] < b_last
            down[i] |= self.seen_down_at[i] > max(self.beacon_t[i], self.last_pick[i])
        return down

    def belief(self) -> Belief:
        """The state the ferry believes now (module docstring)."""
        mode = self.knowledge.mode
        aboard = self.aboard.astype(float)
        if mode == "full":
            return Belief(self.t, self.pos, self.prev, self.true_waiting(), aboard,
                          self.real.rates_at(self.t), ~self.real.up_all(self.t))  # fmt: skip
        if mode == "beacons":
            down = self._beacons()
            newer = self.beacon_t > self.last_pick
            ref = np.where(newer, self.beacon_t, self.last_pick)
            base = np.where(newer[:, None], self.beacon_count, 0.0)
        else:
            down = self.t < self.seen_down_at + self.knowledge.probe_s
            ref, base = self.last_pick, np.zeros((self.n, self.n))
        lam = self.rate_estimates()
        if self._onoff:  # the expected count since the last observation: ∫ E λ(s) ds
            p, tau = self._on_p, self._on_tau
            d = self.t - self.obs_until
            on_int = p * d + (self.on_post - p) * tau * -np.expm1(-d / tau)
            gen = self._on_rates * (self._off_f * d + (1.0 - self._off_f) * on_int)[:, None]
            np.fill_diagonal(gen, 0.0)
            waiting = base + gen
        else:
            waiting = base + lam * (self.t - ref)[:, None]
        waiting[self.pos] = 0.0 if not down[self.pos] else waiting[self.pos]
        return Belief(self.t, self.pos, self.prev, waiting, aboard, lam, down)

    # ---- dynamics ----------------------------------------------------------------------
    def _accrued(self, t0: float, t1: float, n0: int) -> float:
        beta = self.beta
        assert beta is not None
        span = t1 - t0
        arrivals = np.concatenate(
            [g[np.searchsorted(g, t0, side="right") : np.searchsorted(g, t1, side="right")]
             for g in self.real.gen_s]
        ) - t0  # fmt: skip
        if beta == 0:
            return n0 * span + float((span - arrivals).sum())
        tail = math.exp(-beta * span)
        a = -math.expm1(-beta * span) / beta
        return n0 * a + float((np.exp(-beta * arrivals) - tail).sum()) / beta

    def step(self, action: int, duration_s: float | None = None) -> StepInfo:
        """Fly to ``action`` (or wait, if it is the current node) and make the visit.

        ``duration_s``: how long the action took, when a vehicle flew it (``mavferry fly``:
        the vehicle's clock); default the leg time (``wait_s`` for a wait)."""
        k = int(action)
        if not 0 <= k < self.n:
            raise ValueError(f"action {k} is not a node index (0..{self.n - 1})")
        if duration_s is not None and not (duration_s >= 0 and math.isfinite(duration_s)):
            raise ValueError(f"duration_s = {duration_s} must be a finite number >= 0")
        if duration_s is not None:
            dur = float(duration_s)
        else:
            dur = self.wait_s if k == self.pos else float(self.legs[self.pos, k])
        t0, t1 = self.t, self.t + dur
        accrued = self._accrued(t0, t1, self.undelivered()) if self.beta is not None else 0.0
        self.t = t1
        if k != self.pos:
            self.prev = self.pos
        self.pos = k
        self.decisions += 1
        up = self.real.up(k, t1)
        delays = np.empty(0)
        if up:
            delays = self._deliver(k)
            self._observe(k, t1)
            for j in range(self.n):
                if j != k:
                    g = self.real.pair(k, j)
                    hi = int(np.searchsorted(g, t1, side="right"))
                    lo = int(self.ptr[k, j])
                    if hi > lo:
                        self._aboard_gen[j].append(g[lo:hi])
                        self.aboard[j] += hi - lo
                    self.ptr[k, j] = hi
            self.last_pick[k] = t1
        else:
            self.seen_down_at[k] = t1
        self.visits.append((k, t1, up))
        return StepInfo(dur, up, delays, accrued)

    def _deliver(self, k: int) -> np.ndarray:
        if not self._aboard_gen[k]:
            return np.empty(0)
        gen = np.concatenate(self._aboard_gen[k])
        self._aboard_gen[k] = []
        self.aboard[k] = 0
        delays = self.t - gen
        self._del_gen.append(gen)
        self._del_delay.append(delays)
        self._delivered_total += len(gen)
        in_h = int((gen < self.horizon_s).sum())
        self._delivered_h += in_h
        if self.t < self.horizon_s:
            self._delivered_by_h += in_h
        return delays

    # ---- figures -----------------------------------------------------------------------
    def window_ad(self, window_s: float) -> DelaySeries:
        """The messages counted in the AD (generated in [warmup_s, horizon_s), delivered so
        far), binned by generation time into windows of ``window_s`` from ``warmup_s``."""
        if not (window_s > 0 and math.isfinite(window_s)):
            raise ValueError(f"window_s = {window_s} must be a finite number > 0")
        gen = np.concatenate(self._del_gen) if self._del_gen else np.empty(0)
        delay = np.concatenate(self._del_delay) if self._del_delay else np.empty(0)
        keep = (gen >= self.warmup_s) & (gen < self.horizon_s)
        k = math.ceil((self.horizon_s - self.warmup_s) / window_s)
        slot = np.minimum(((gen[keep] - self.warmup_s) // window_s).astype(int), k - 1)
        sums = np.bincount(slot, weights=delay[keep], minlength=k)
        counts = np.bincount(slot, minlength=k)
        return DelaySeries(
            window_s=float(window_s),
            start_s=tuple(float(self.warmup_s + i * window_s) for i in range(k)),
            ad_s=tuple(float(s / c) if c else math.nan for s, c in zip(sums, counts, strict=True)),
            delivered=tuple(int(c) for c in counts),
        )

    def result(self, controller: str, decide_s: list[float] | None = None) -> OnlineResult:
        """The figures of the flight so far (module docstring)."""
        gen = np.concatenate(self._del_gen) if self._del_gen else np.empty(0)
        delay = np.concatenate(self._del_delay) if self._del_delay else np.empty(0)
        keep = (gen >= self.warmup_s) & (gen < self.horizon_s)
        g, d = gen[keep], delay[keep]
        span = self.horizon_s - self.warmup_s
        slot = np.minimum(((g - self.warmup_s) / span * self.batches).astype(int), self.batches - 1)
        sums = np.bincount(slot, weights=d, minlength=self.batches)
        counts = np.bincount(slot, minlength=self.batches)
        with np.errstate(invalid="ignore", divide="ignore"):
            batch = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
        means = batch[counts > 0]
        ci = (
            t975(len(means) - 1) * float(means.std(ddof=1)) / math.sqrt(len(means))
            if len(means) > 1
            else math.inf
        )
        ms = [1000.0 * x for x in decide_s or []]
        nodes, times, ups = zip(*self.visits, strict=True) if self.visits else ((), (), ())
        return OnlineResult(
            controller=controller,
            knowledge=self.knowledge.mode,
            estimator=self.knowledge.estimator,
            ad_s=float(d.mean()) if d.size else math.nan,
            ad_ci95_s=ci,
            delivery_ratio=self._delivered_by_h / self.generated_h
            if self.generated_h
            else math.nan,
            lost=self.generated_h - self._delivered_h,
            generated=self.generated_h,
            counted=int(d.size),
            horizon_s=self.horizon_s,
            warmup_s=self.warmup_s,
            drain_s=self.drain_s,
            decisions=self.decisions,
            batch_ad_s=tuple(float(x) if np.isfinite(x) else math.nan for x in batch),
            batch_start_s=tuple(
                float(self.warmup_s + k * span / self.batches) for k in range(self.batches)
            ),
            visit_nodes=tuple(int(x) for x in nodes),
            visit_times_s=tuple(float(x) for x in times),
            visit_up=tuple(bool(x) for x in ups),
            decide_ms_mean=float(np.mean(ms)) if ms else math.nan,
            decide_ms_max=float(np.max(ms)) if ms else math.nan,
        )


def stop_to_stop_legs(scenario: Scenario, flight: FlightModel) -> np.ndarray:
    """(N, N) leg times from a standstill at node i to a standstill at node j (+ hover_s):
    what a vehicle flying one waypoint per mission (``mavferry fly``) takes, under the leg
    law of :meth:`mavferry.timing.flight.FlightModel.leg` (constant: d/v + hover_s, the
    scenario's ``leg_time_s``)."""
    if flight.kinematics == "constant":
        return np.asarray(scenario.leg_time_s)
    n = scenario.n
    out = np.zeros((n, n))
    for i, a in enumerate(scenario.nodes):
        for j, b in enumerate(scenario.nodes):
            if i != j:
                leg = flight.leg(FlightState(), (a.lat_deg, a.lon_deg), (b.lat_deg, b.lon_deg),
                                 scenario.uav.speed_m_s, next_wp=None)  # fmt: skip
                out[i, j] = leg.duration_s + scenario.uav.hover_s
    return out


def run(sim: OnlineSim, controller: Controller) -> OnlineResult:
    """Fly ``controller`` on ``sim`` until :attr:`OnlineSim.done`; time every decision."""
    controller.reset(sim)
    decide_s: list[float] = []
    while not sim.done:
        b = sim.belief()
        t0 = time.perf_counter()
        action = controller.decide(b)
        decide_s.append(time.perf_counter() - t0)
        sim.step(action)
    return sim.result(controller.name, decide_s)


class CycleController:
    """Fly a fixed cycle (node indices) for ever, whatever the belief: the fixed-cycle
    controller (``fixed`` is this on the oracle cycle, :mod:`mavferry.planners.online`)."""

    def __init__(self, cycle: list[int], name: str = "fixed") -> None:
        if len(cycle) < 2:
            raise ValueError("a cycle needs at least 2 visits")
        self.cycle = list(cycle)
        self.name = name
        self._k = 0

    def reset(self, sim: OnlineSim) -> None:
        """Start at the first visit of the ferry's node in the cycle (or fly to the cycle)."""
        self._k = self.cycle.index(sim.pos) if sim.pos in self.cycle else -1

    def decide(self, belief: Belief) -> int:
        """The next visit of the cycle."""
        self._k = (self._k + 1) % len(self.cycle)
        return self.cycle[self._k]


__all__ = [
    "ESTIMATORS",
    "KNOWLEDGE_MODES",
    "Belief",
    "Controller",
    "CycleController",
    "DelaySeries",
    "Knowledge",
    "OnlineResult",
    "OnlineSim",
    "StepInfo",
    "onoff_quiet_posterior",
    "run",
    "stop_to_stop_legs",
]
