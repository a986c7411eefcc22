"""The job behind ``mavferry simulate``: one online flight of a controller (issue 18).

:func:`simulate` builds the controller, flies it on :class:`mavferry.dtn.online.OnlineSim`
for ``hours`` and returns a frozen :class:`SimulateReport` (``to_json()`` is the
``--json`` document). Controllers:

- ``fixed``: the oracle fixed cycle (:func:`mavferry.planners.online.oracle_cycle`,
  the best cycle on the true long-run mean rates);
- ``replan``: that cycle re-searched every lap on the ferry's belief
  (:class:`mavferry.planners.online.ReplanController`);
- ``td0`` / ``dqn``: a learner's policy deciding at every node on the believed state
  (:class:`mavferry.learners.online.PolicyController`, with a starvation guard of
  ``GUARD_LAPS`` laps of the oracle cycle). Without ``model_dir`` it is
  trained first, seeded: the learner's own training on the scenario's mean rates
  (:func:`mavferry.dtn.traffic.mean_scenario`), then, for td0, ``online_episodes``
  flights of online TD(0) on the scenario's traffic model with the chosen knowledge
  (:func:`mavferry.learners.online.train_online`). ``train_s`` is the wall time of both.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavferry.core import limits
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.online import (
    KNOWLEDGE_MODES,
    Controller,
    DelaySeries,
    Knowledge,
    OnlineResult,
    OnlineSim,
    run,
)
from mavferry.dtn.traffic import mean_rates, mean_scenario
from mavferry.learners import registry
from mavferry.learners.online import OnlineTD0Config, PolicyController, train_online
from mavferry.planners.online import (
    ReplanController,
    fixed_controller,
    oracle_cycle,
    regime_cycle_ad,
    rollout_controller,
)

CONTROLLERS: tuple[str, ...] = ("fixed", "replan", "rollout", "rollout-plain", *registry.names())
#: Default online TD(0) flights after the mean-rate training (docs/adaptive.md).
ONLINE_EPISODES = 0
#: A learning controller's starvation guard, in laps of the oracle cycle (PolicyController).
GUARD_LAPS = 2.0


@dataclass(frozen=True)
class SimulateReport:
    """One online flight and how its controller came to be."""

    scenario: str
    controller: str
    knowledge: Knowledge
    seed: int
    hours: float
    oracle_route: tuple[str, ...]
    """The oracle fixed cycle (fixed flies it; replan starts from it)."""
    train_s: float | None
    """Training wall time of a learning controller trained here (None otherwise)."""
    result: OnlineResult

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` document."""
        return {
            "scenario": self.scenario,
            "controller": self.controller,
            "knowledge": self.knowledge.mode,
            # the knowledge flown: a rollout may have replaced the estimator asked for
            # (result.estimator, issue 26), so that knowledge_params and estimator agree
            "knowledge_params": {**asdict(self.knowledge), "estimator": self.result.estimator},
            "seed": self.seed,
            "hours": self.hours,
            "oracle_route": list(self.oracle_route),
            "train_s": self.train_s,
            **{
                k: v
                for k, v in self.result.to_json().items()
                if k not in ("controller", "knowledge")
            },
        }


def check_volume(scenario: Scenario, horizon_s: float, drain_s: float) -> None:
    """Refuse a flight whose expected messages exceed ``limits.MAX_ONLINE_MESSAGES``, and a
    fleet (the online ferry is one UAV)."""
    if scenario.uavs > 1:
        raise MavferryError(
            f"{scenario.source}: fleet.uavs = {scenario.uavs}: the online ferry (simulate, fly, "
            "bench adaptive) flies one UAV"
        )
    expected = float(mean_rates(scenario).sum()) * (horizon_s + drain_s)
    if expected > limits.MAX_ONLINE_MESSAGES:
        raise MavferryError(
            f"--duration-h {horizon_s / 3600:g}: {scenario.name} would generate ~{expected:,.0f} messages; "
            f"mavferry simulates at most {limits.MAX_ONLINE_MESSAGES:,} (fewer hours)"
        )


@dataclass(frozen=True)
class OnlineTraining:
    """A learner trained for the online ferry (:func:`train_for_online`)."""

    agent: Any
    train_s: float
    """Wall time of the whole training (mean-rate training plus online episodes)."""
    episodes: int | None
    """Episodes of the learner's own training (its default resolved, or those asked; None
    where its config does not say)."""


def train_for_online(
    scenario: Scenario,
    algo: str,
    knowledge: Knowledge,
    *,
    seed: int,
    online_episodes: int = ONLINE_EPISODES,
    episodes: int | None = None,
    max_gap_s: float | None = None,
) -> OnlineTraining:
    """Train ``algo`` for the online ferry (module docstring). ``episodes``: the learner's
    training episodes (None: its default)."""
    learner = registry.get(algo)
    kw = {} if episodes is None else {"episodes": episodes}
    t0 = time.perf_counter()
    res = learner.train(learner.config_cls(seed=seed, **kw), FerryEnv(mean_scenario(scenario)))
    agent = res.agent
    if algo == "td0" and online_episodes > 0:
        agent = train_online(
            agent,
            scenario,
            knowledge,
            OnlineTD0Config(episodes=online_episodes, seed=seed, max_gap_s=max_gap_s),
        )
    ep = res.config.get("episodes")
    return OnlineTraining(agent, time.perf_counter() - t0, None if ep is None else int(ep))


def learned_agent(
    scenario: Scenario,
    algo: str,
    knowledge: Knowledge,
    *,
    seed: int,
    online_episodes: int = ONLINE_EPISODES,
    episodes: int | None = None,
    max_gap_s: float | None = None,
) -> tuple[Any, float]:
    """:func:`train_for_online` as (agent, train_s)."""
    tr = train_for_online(
        scenario, algo, knowledge, seed=seed, online_episodes=online_episodes,
        episodes=episodes, max_gap_s=max_gap_s,
    )  # fmt: skip
    return tr.agent, tr.train_s


def make_controller(
    scenario: Scenario,
    name: str,
    knowledge: Knowledge,
    *,
    seed: int = 0,
    oracle: Route | None = None,
    model_dir: Path | None = None,
    online_episodes: int = ONLINE_EPISODES,
    episodes: int | None = None,
) -> tuple[Controller, float | None]:
    """The controller called ``name`` and its training time (None when nothing was trained)."""
    if name not in CONTROLLERS:
        raise MavferryError(f"--controller {name!r}: choose one of {', '.join(CONTROLLERS)}")
    if model_dir is not None and name in ("fixed", "replan", "rollout", "rollout-plain"):
        raise MavferryError(
            f"--from: only for a learning controller ({', '.join(registry.names())})"
        )
    oracle = oracle or oracle_cycle(scenario)
    guard = GUARD_LAPS * oracle.lap_time_s(scenario)
    if name == "fixed":
        return fixed_controller(scenario, oracle), None
    if name == "replan":
        return ReplanController(oracle.validate(scenario)), None
    if name in ("rollout", "rollout-plain"):  # issue 26: the oracle cycle improved by rollout
        # rollout: the variant the family search chose for the knowledge mode; rollout-plain:
        # one step, the truncated horizon, the knowledge's own estimator (for comparison)
        return rollout_controller(scenario, oracle, plain=name == "rollout-plain"), None
    if model_dir is not None:
        try:
            agent = registry.load_agent(model_dir, scenario)
        except (FileNotFoundError, ValueError) as exc:
            raise MavferryError(f"--from {exc}") from None
        if agent.algo != name:
            raise MavferryError(f"--from {model_dir}: a {agent.algo} model, not {name}")
        return PolicyController(agent, name, max_gap_s=guard), None
    agent, train_s = learned_agent(
        scenario, name, knowledge, seed=seed, online_episodes=online_episodes, episodes=episodes,
        max_gap_s=guard,
    )  # fmt: skip
    return PolicyController(agent, name, max_gap_s=guard), train_s


def simulate(
    scenario: Scenario,
    controller: str,
    knowledge: Knowledge,
    *,
    hours: float,
    seed: int = 0,
    model_dir: Path | None = None,
    warmup_s: float | None = None,
    drain_s: float = 3600.0,
    online_episodes: int = ONLINE_EPISODES,
    episodes: int | None = None,
) -> SimulateReport:
    """Build ``controller`` and fly it online for ``hours`` on seeded traffic."""
    if not hours > 0:
        raise MavferryError(f"--duration-h {hours}: must be > 0")
    horizon = 3600.0 * hours
    if warmup_s is not None and not 0 <= warmup_s < horizon:
        raise MavferryError(f"--warmup-s {warmup_s}: must be in [0, {horizon:g}) (the horizon)")
    if episodes is not None and episodes < 1:
        raise MavferryError(f"--episodes {episodes}: must be >= 1")
    check_volume(scenario, horizon, drain_s)
    if controller not in CONTROLLERS:
        raise MavferryError(f"--controller {controller!r}: choose one of {', '.join(CONTROLLERS)}")
    if model_dir is not None and controller in ("fixed", "replan", "rollout"):
        raise MavferryError(
            f"--from: only for a learning controller ({', '.join(registry.names())})"
        )
    learns = controller not in ("fixed", "replan", "rollout") and model_dir is None
    if episodes is not None and not learns:
        raise MavferryError(
            "--episodes: only when a learning controller is trained here (not with "
            "fixed/replan or --from)"
        )
    if online_episodes != ONLINE_EPISODES and not (learns and controller == "td0"):
        raise MavferryError(
            "--online-episodes: only when td0 is trained here (not with another controller "
            "or --from)"
        )
    oracle = oracle_cycle(scenario)
    ctl, train_s = make_controller(
        scenario, controller, knowledge, seed=seed, oracle=oracle, model_dir=model_dir,
        online_episodes=online_episodes, episodes=episodes,
    )  # fmt: skip
    sim = OnlineSim(scenario, horizon_s=horizon, knowledge=knowledge, seed=seed,
                    warmup_s=warmup_s, drain_s=drain_s)  # fmt: skip
    result = run(sim, ctl)
    return SimulateReport(
        scenario=scenario.name,
        controller=controller,
        knowledge=knowledge,
        seed=seed,
        hours=hours,
        oracle_route=oracle.nodes,
        train_s=train_s,
        result=result,
    )


#: ``mavferry bench adaptive``'s scenarios: the issue's on/off networks, a schedule, an
#: outage, and stationary Poisson (the ``observed`` target).
BENCH_SCENARIOS: tuple[str, ...] = (
    "network1-onoff", "network2-onoff", "network3-onoff", "network4-onoff",
    "network1-schedule", "network1-outage", "network1",
)  # fmt: skip


@dataclass(frozen=True)
class GridCell:
    """One flight of :func:`fly_grid`."""

    controller: str
    knowledge: str
    result: OnlineResult
    train_s: float | None
    """Training wall time of a learner (the same training in every mode's cell when it does
    not depend on the knowledge); None for fixed and replan."""
    episodes: int | None
    """A learner's training episodes; None for fixed and replan."""
    series: DelaySeries | None
    """AD over time (:meth:`mavferry.dtn.online.OnlineSim.window_ad`) when ``window_s`` is given."""


def grid_hours(scenario: Scenario, hours: float) -> float:
    """The flight of a grid: ``hours``, and at least one day of a ``schedule`` scenario."""
    if scenario.traffic.model == "schedule":
        return max(hours, scenario.traffic.day_s / 3600.0)
    return hours


def fly_grid(
    scenario: Scenario,
    *,
    hours: float,
    seed: int = 0,
    modes: tuple[str, ...] = KNOWLEDGE_MODES,
    controllers: tuple[str, ...] = ("fixed", "replan", "td0"),
    online_episodes: int = ONLINE_EPISODES,
    episodes: Mapping[str, int | None] | None = None,
    window_s: float | None = None,
    progress: Callable[[str], None] | None = None,
    leg_time_s: np.ndarray | None = None,
) -> list[GridCell]:
    """Every controller under every knowledge mode, mode by mode, on the same seeded traffic
    (:func:`grid_hours` of flight; the caller has checked the volume). ``leg_time_s``: the
    flights' leg times (default the scenario's, d/v + hover; e.g.
    :func:`mavferry.dtn.online.stop_to_stop_legs` of a multicopter), on which the oracle
    cycle (``fixed`` and the rollout's base) is planned too; the learners train on the
    scenario's.

    ``fixed`` does not depend on the knowledge: it is flown once and its cell repeated in
    every mode. A learner is trained once (``episodes[name]``, default its own) and shared
    by the modes, since its training does not see the knowledge — except td0 with
    ``online_episodes`` > 0, trained again in each mode.
    """
    h = grid_hours(scenario, hours)
    oracle = oracle_cycle(scenario, leg_time_s)  # planned on the legs flown
    idx = np.asarray(oracle.validate(scenario))
    legs = np.asarray(scenario.leg_time_s if leg_time_s is None else leg_time_s)
    guard = GUARD_LAPS * float(legs[idx, np.roll(idx, -1)].sum())
    fixed_cell: GridCell | None = None
    trained: dict[str, OnlineTraining] = {}
    cells: list[GridCell] = []
    for mode in modes:
        know = Knowledge(mode=mode)  # type: ignore[arg-type]
        for name in controllers:
            if name == "fixed" and fixed_cell is not None:
                cells.append(dataclasses.replace(fixed_cell, knowledge=mode))
                continue
            if progress is not None:
                progress(f"{scenario.name} {mode} {name}")
            tr: OnlineTraining | None = None
            if name in registry.names():
                tr = trained.get(name)
                if tr is None or (name == "td0" and online_episodes > 0):
                    if progress is not None:
                        n_ep = (episodes or {}).get(name)
                        progress(f"{scenario.name}: training {name} "
                                 f"({'its default' if n_ep is None else n_ep} episodes)")  # fmt: skip
                    tr = train_for_online(
                        scenario, name, know, seed=seed, online_episodes=online_episodes,
                        episodes=(episodes or {}).get(name), max_gap_s=guard,
                    )  # fmt: skip
                    trained[name] = tr
                ctl: Controller = PolicyController(tr.agent, name, max_gap_s=guard)
            else:
                ctl, _ = make_controller(scenario, name, know, seed=seed, oracle=oracle)
            sim = OnlineSim(scenario, horizon_s=3600.0 * h, knowledge=know, seed=seed,
                            leg_time_s=leg_time_s)  # fmt: skip
            res = run(sim, ctl)
            cell = GridCell(
                controller=name,
                knowledge=mode,
                result=res,
                train_s=None if tr is None else tr.train_s,
                episodes=None if tr is None else tr.episodes,
                series=None if window_s is None else sim.window_ad(window_s),
            )
            if name == "fixed":
                fixed_cell = cell
            cells.append(cell)
    return cells


def bench_adaptive(
    scenarios: list[Scenario],
    *,
    hours: float,
    seed: int = 0,
    modes: tuple[str, ...] = KNOWLEDGE_MODES,
    controllers: tuple[str, ...] = ("fixed", "replan", "td0"),
    online_episodes: int = ONLINE_EPISODES,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """One row per scenario × knowledge × controller, on the same seeded traffic
    (:func:`fly_grid`).

    A ``schedule`` scenario flies at least one of its days. ``fixed`` does not depend on
    the knowledge: it is flown once per scenario and repeated in every mode's rows.
    ``vs_fixed`` is (AD − AD_fixed) / AD_fixed.
    """
    rows: list[dict[str, Any]] = []
    for sc in scenarios:
        h = grid_hours(sc, hours)
        check_volume(sc, 3600.0 * h, 3600.0)
        oracle = oracle_cycle(sc)
        cells = fly_grid(
            sc, hours=hours, seed=seed, modes=modes, controllers=controllers,
            online_episodes=online_episodes, progress=progress,
        )  # fmt: skip
        fixed_ad = {c.knowledge: c.result.ad_s for c in cells if c.controller == "fixed"}
        for c in cells:
            res, f_ad = c.result, fixed_ad.get(c.knowledge, math.nan)
            rows.append({
                "scenario": sc.name, "traffic": sc.traffic.model, "knowledge": c.knowledge,
                "controller": c.controller, "hours": h, "ad_s": res.ad_s,
                "ad_ci95_s": res.ad_ci95_s,
                "vs_fixed": res.ad_s / f_ad - 1.0 if math.isfinite(f_ad) else math.nan,
                "delivery_ratio": res.delivery_ratio, "lost": res.lost,
                "decide_ms_mean": res.decide_ms_mean, "decide_ms_max": res.decide_ms_max,
                "train_s": c.train_s, "oracle_route": list(oracle.nodes),
            })  # fmt: skip
    return rows


def regime_rows(scenarios: list[Scenario]) -> list[dict[str, Any]]:
    """For each on/off scenario, :func:`mavferry.planners.online.regime_cycle_ad`: the oracle
    cycle's AD and that of a clairvoyant per-regime best cycle with no switching cost."""
    rows = []
    for sc in scenarios:
        if sc.traffic.model != "onoff":
            continue
        regime, fixed = regime_cycle_ad(sc)
        rows.append({"scenario": sc.name, "fixed_ad_s": fixed, "regime_ad_s": regime,
                     "gain": 1.0 - regime / fixed})  # fmt: skip
    return rows


__all__ = [
    "BENCH_SCENARIOS",
    "CONTROLLERS",
    "GridCell",
    "OnlineTraining",
    "SimulateReport",
    "bench_adaptive",
    "check_volume",
    "fly_grid",
    "grid_hours",
    "learned_agent",
    "make_controller",
    "regime_rows",
    "simulate",
    "train_for_online",
]
