"""The ``train`` job: learn a route with a registered learner, compare it with the baselines,
save it; or re-extract the route of a saved model.

:func:`train_and_compare` returns a :class:`TrainReport` that the CLI prints (a table,
or ``--json``) and :mod:`mavferry.pipeline.run` builds on. torch is imported only
when the learner is dqn (or a saved dqn model is loaded).
"""

from __future__ import annotations

import json
import resource
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mavferry.core.errors import MavferryError
from mavferry.core.io import dumps_json
from mavferry.core.progress import progress_bar
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario, resolve_scenario
from mavferry.core.vehicle import Kinematics
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.model import FerryModel, matched_beta
from mavferry.learners import registry
from mavferry.learners.common import CheckedExtraction, TrainResult, learned_extraction, recent_mean
from mavferry.pipeline import plots
from mavferry.planners.compare import route_row
from mavferry.planners.extract import Extraction
from mavferry.timing.flight import FlightModel, flight_model, flight_or_constant

if TYPE_CHECKING:
    from mavferry.pipeline.fleet_learn import FleetComparison

#: Files ``train --out`` writes next to the learner's model files.
OUT_FILES = ("route.json", "metrics.json", "learning_curve.png")


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def output_files(algo: str) -> tuple[str, ...]:
    """Every file ``train --out`` writes for ``algo`` (``--force`` guards all of them)."""
    return (*registry.get(algo).model_files, *OUT_FILES)


def run_training(
    scenario: Scenario,
    algo: str,
    *,
    episodes: int | None,
    seed: int,
    progress: bool,
    flight: FlightModel,
) -> TrainResult:
    """Train ``algo`` with its default config (``episodes`` overrides), with a progress bar on
    stderr when ``progress`` (:mod:`mavferry.core.progress`), on the step durations of
    ``flight``. Under multicopter β is :func:`matched_beta` of the config's (the same discount
    per average action as under constant velocity)."""
    learner = registry.get(algo)
    bar: Any = None
    if progress:
        bar = progress_bar(total=0, unit="ep", desc=f"{algo} {scenario.name}")
    returns: list[float] = []

    def tick(done: int, total: int, eps: float, ret: float) -> None:
        if bar is None:
            return
        bar.total = total
        returns.append(ret)
        bar.update(done - bar.n)
        if done % 10 == 0 or done == total:
            bar.set_postfix(eps=f"{eps:.3f}", ret=f"{recent_mean(returns):.4g}", refresh=False)

    cfg_cls = learner.config_cls
    kw: dict[str, Any] = {"seed": seed}
    if episodes is not None:
        kw["episodes"] = episodes
    kw["beta"] = matched_beta(scenario, cfg_cls().beta, flight)
    cfg = cfg_cls(**kw)
    env = FerryEnv(scenario, beta=cfg.beta, max_steps=cfg.max_steps, flight=flight)
    try:
        result: TrainResult = learner.train(cfg, env, progress=tick)
        return result
    finally:
        if bar is not None:
            bar.close()


def polish(scenario: Scenario, route: Route, flight: FlightModel) -> Route:
    """Local search on the analytic AD (under ``flight``) from ``route`` (``--polish``)."""
    from mavferry.planners.baselines import local_search
    from mavferry.timing.search import best_cycle_under

    max_len = max(2 * scenario.n + 2, len(route))
    if flight.kinematics != "constant":
        return best_cycle_under(
            scenario, flight, starts=[route], max_len=max_len, exhaustive_limit=0, restarts=0
        )
    _, idx = local_search(scenario, route.validate(scenario), max_len=max_len)
    return Route.from_indices(scenario, idx).canonical()


def baseline_plans(
    scenario: Scenario,
    flight: FlightModel,
    *,
    learned: Route | None = None,
    with_greedy: bool = False,
) -> dict[str, Route]:
    """The non-learning planners' routes (and, under multicopter, the best cycle under that
    model, started from them and from ``learned`` when it visits every node)."""
    from mavferry.planners.baselines import best_cycle, greedy, round_robin, tsp

    plans = {"round-robin": round_robin(scenario), "tsp": tsp(scenario)}
    if with_greedy:
        plans["greedy"] = greedy(scenario)
    plans["best-cycle"] = best_cycle(scenario)
    if flight.kinematics == "multicopter":
        from mavferry.timing.search import best_cycle_under

        starts = list(plans.values())
        if learned is not None and set(learned.nodes) == set(scenario.ids):
            starts.append(learned)
        plans["best-cycle-mc"] = best_cycle_under(scenario, flight, starts=starts)
    return plans


@dataclass(frozen=True)
class TrainReport:
    """What ``mavferry train`` found: the learned route scored against the baselines."""

    scenario: Scenario
    algo: str
    seed: int
    kinematics: Kinematics
    extraction: Extraction
    rows: list[dict[str, Any]]
    """One :func:`~mavferry.planners.compare.route_row` per planner; the learned route first."""
    lower_bound_s: float
    train_s: float | None
    """Wall time of the training (None for a re-extracted saved model)."""
    peak_rss_mb: float
    result: TrainResult | None = None
    """The training run (None for ``--from``)."""
    polished: dict[str, Any] | None = None
    written: list[Path] = field(default_factory=list)
    """Files written by ``--out``."""
    fallback: str | None = None
    """``run --fallback``: the route flown instead of the learned one, and why."""

    @property
    def route(self) -> Route:
        """The learned route."""
        return self.extraction.route

    @property
    def learned(self) -> dict[str, Any]:
        """The learned route's row."""
        return self.rows[0]

    @property
    def missing(self) -> list[str]:
        """Nodes the learned route never visits (empty when it covers the network)."""
        return list(self.rows[0].get("missing", []))

    def warning(self) -> str | None:
        """The first line ``train`` and ``run`` print when the learned route is not a
        settled cycle over every node (issue 12: never compiled or flown silently)."""
        if self.missing:
            return (
                f"warning: {self.algo}'s policy never visits {', '.join(self.missing)}: its "
                "route misses nodes (AD infinite) and must not be flown"
            )
        if not self.extraction.settled:
            return (
                f"warning: {self.algo}'s policy never settled into a cycle: the route is the "
                "best window cut from its rollout, not a cycle the policy flies"
            )
        return None

    def how(self) -> str:
        """Where the route came from, in words."""
        if self.missing:
            return (
                f"a rollout of the policy; it never visits {', '.join(self.missing)} (AD infinite)"
            )
        ex = self.extraction
        if isinstance(ex, CheckedExtraction) and ex.from_reference:
            return (
                f"the reference route ({ex.reference}, AD {ex.reference_ad_s:.2f} s), not the "
                f"policy's: the policy's own route ({ex.policy_ad_s:.2f} s) is worse"
            )
        if self.extraction.settled:
            return "repeating cycle"
        return "never settled: best window of the rollout"

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` document (and ``metrics.json`` without config and curve)."""
        res = self.result
        return {
            "scenario": self.scenario.name,
            "algo": self.algo,
            "seed": self.seed,
            "kinematics": self.kinematics,
            "route": list(self.route.nodes),
            "ad_s": self.learned["ad_s"],
            "sim_ad_s": self.learned["sim_ad_s"],
            "sim_ci95_s": self.learned["sim_ci95_s"],
            "extraction": self.extraction.how,
            "missing": self.missing,
            "warning": self.warning(),
            "fallback": self.fallback,
            "train_s": self.train_s,
            "peak_rss_mb": self.peak_rss_mb,
            "lower_bound_s": self.lower_bound_s,
            "episodes": None if res is None else res.config["episodes"],
            "steps": None if res is None else res.steps,
            "polished": self.polished,
            "acceptance": (
                self.extraction.acceptance()
                if isinstance(self.extraction, CheckedExtraction)
                else None
            ),
            "routes": self.rows,
        }


def learned_mark(extraction: Extraction) -> dict[str, Any]:
    """The keys that mark a learner's row: ``learned``, and ``route_from`` where the policy's
    own route lost the acceptance test and the row flies the reference route (the tables
    print it through :func:`mavferry.planners.compare.planner_label`)."""
    mark: dict[str, Any] = {"learned": True}
    if isinstance(extraction, CheckedExtraction) and extraction.from_reference:
        mark["route_from"] = f"reference: {extraction.reference}"
    return mark


def compare(
    scenario: Scenario,
    algo: str,
    extraction: Extraction,
    *,
    seed: int,
    laps: int,
    flight: FlightModel,
    polish_route: bool = False,
    with_greedy: bool = False,
) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """Rows of the learned route (first), its polished version and the baselines."""
    row_kw: dict[str, Any] = {"seed": seed, "laps": laps, "flight": flight}
    route = extraction.route
    rows = [route_row(scenario, algo, route, **row_kw) | learned_mark(extraction)]
    polished = None
    if polish_route and not rows[0].get("missing"):
        polished = route_row(
            scenario, f"{algo}+local-search", polish(scenario, route, flight),
            **row_kw,
        )  # fmt: skip
        rows.append(polished)
    plans = baseline_plans(scenario, flight, learned=route, with_greedy=with_greedy)
    rows += [route_row(scenario, name, plan, **row_kw) for name, plan in plans.items()]
    return rows, polished


def train_and_compare(
    scenario: Scenario,
    algo: str,
    *,
    episodes: int | None = None,
    seed: int = 0,
    laps: int = 400,
    flight: FlightModel | None = None,
    polish_route: bool = False,
    progress: bool = False,
    with_greedy: bool = False,
) -> TrainReport:
    """Train ``algo`` on ``scenario`` and score its route against the baselines, under
    ``flight`` (default: constant, the scenario's ``[vehicle]``); ``with_greedy`` adds the
    greedy planner to the baselines (``run``'s table)."""
    flight = flight_or_constant(scenario, flight)
    res = run_training(
        scenario, algo, episodes=episodes, seed=seed, progress=progress, flight=flight
    )
    rss = peak_rss_mb()
    rows, polished = compare(
        scenario, algo, res.extraction, seed=seed, laps=laps, flight=flight,
        polish_route=polish_route, with_greedy=with_greedy,
    )  # fmt: skip
    return TrainReport(
        scenario, algo, seed, flight.kinematics, res.extraction, rows,
        flight.lower_bound_s(scenario), res.train_s, rss, res, polished,
    )  # fmt: skip


@dataclass(frozen=True)
class SavedRun:
    """A ``train --out`` folder: which scenario and learner, and the re-extracted route."""

    scenario_arg: str
    algo: str
    train_s: float | None
    extract: Callable[[Scenario], tuple[Extraction, FerryModel]]


def load_saved(model_dir: Path, scenario: str | None) -> SavedRun:
    """Read route.json / metrics.json of a saved run; :attr:`SavedRun.extract` re-extracts
    its route (under the model the agent recorded) and returns it with that model."""
    doc_path = model_dir / "route.json"
    if not doc_path.is_file():
        raise MavferryError(
            f"{doc_path}: not found (is {model_dir} a `mavferry train --out` folder?)"
        )
    try:
        doc = json.loads(doc_path.read_text())
    except json.JSONDecodeError as exc:
        raise MavferryError(f"{doc_path}: not valid JSON ({exc})") from None
    scenario = scenario or doc.get("scenario_file") or doc.get("scenario")
    if not scenario:
        raise MavferryError(f"{doc_path}: names no scenario; pass SCENARIO")
    train_s = None
    metrics = model_dir / "metrics.json"
    if metrics.is_file():
        try:
            train_s = json.loads(metrics.read_text()).get("train_s")
        except json.JSONDecodeError as exc:
            raise MavferryError(f"{metrics}: not valid JSON ({exc})") from None

    def extract(sc: Scenario) -> tuple[Extraction, FerryModel]:
        try:
            agent = registry.load_agent(model_dir, sc)
        except (FileNotFoundError, ValueError) as exc:
            raise MavferryError(str(exc)) from None
        return learned_extraction(sc, agent), agent.model

    return SavedRun(str(scenario), str(doc.get("algo", "td0")), train_s, extract)


def reextract_and_compare(
    saved: SavedRun,
    scenario: Scenario,
    *,
    seed: int = 0,
    laps: int = 400,
    kinematics: Kinematics | None = None,
    flight: FlightModel | None = None,
    polish_route: bool = False,
) -> TrainReport:
    """``train --from``: the saved model's route for ``scenario``, scored like a new one,
    under ``flight``; None: ``kinematics`` (None: the model's own) for the model's profile."""
    extraction, model = saved.extract(scenario)
    if flight is None:
        flight = flight_model(kinematics or model.kinematics, model.flight.profile, scenario.wind)
    rows, polished = compare(
        scenario, saved.algo, extraction, seed=seed, laps=laps, flight=flight,
        polish_route=polish_route,
    )  # fmt: skip
    return TrainReport(
        scenario, saved.algo, seed, flight.kinematics, extraction, rows,
        flight.lower_bound_s(scenario), saved.train_s, peak_rss_mb(), None, polished,
    )  # fmt: skip


def save_outputs(out: Path, report: TrainReport, *, scenario_arg: str) -> list[Path]:
    """Model, route.json, metrics.json and learning_curve.png into ``out``."""
    res = report.result
    if res is None:
        raise MavferryError("--out needs a training run (not --from)")
    out.mkdir(parents=True, exist_ok=True)
    written = [res.agent.save(out)]
    route_doc = {
        "route": list(res.route.nodes),
        "scenario": res.scenario.name,
        "scenario_file": str(Path(scenario_arg).resolve())
        if Path(scenario_arg).exists()
        else scenario_arg,
        "algo": res.algo,
        "seed": report.seed,
        "ad_s": report.learned["ad_s"],
        "extraction": res.extraction.how,
        "kinematics": res.agent.model.kinematics,
    }
    (out / "route.json").write_text(dumps_json(route_doc, indent=2) + "\n")
    metrics = {**report.to_json(), "config": res.config, "curve": res.curve.as_dict()}
    (out / "metrics.json").write_text(dumps_json(metrics, indent=2) + "\n")
    plots.learning_curve(res, out / "learning_curve.png")
    written += [out / name for name in OUT_FILES]
    return written


def train_fleet(
    scenario: Scenario,
    k: int,
    *,
    algo: str = "td0",
    episodes: int | None = None,
    seed: int = 0,
    laps: int = 400,
    progress: bool = False,
) -> FleetComparison:
    """``train --uavs K``: the fleet learner ``algo`` (:data:`registry.FLEET_LEARNERS`, its
    default config; ``episodes`` overrides) next to every fleet planner
    (:func:`mavferry.pipeline.fleet_learn.compare_learned`); a progress bar when ``progress``."""
    from mavferry.pipeline.fleet_learn import compare_learned

    kw: dict[str, Any] = {"seed": seed}
    if episodes is not None:
        kw["episodes"] = episodes
    cfg = registry.get_fleet(algo).config_cls(**kw)
    bar: Any = None
    if progress:
        bar = progress_bar(total=cfg.episodes, unit="ep", desc=f"{algo} x{k} {scenario.name}")

    def tick(done: int, total: int, eps: float, ret: float) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    try:
        return compare_learned(scenario, k, cfg, algo=algo, laps=laps, progress=tick)
    finally:
        if bar is not None:
            bar.close()


__all__ = [
    "OUT_FILES",
    "SavedRun",
    "TrainReport",
    "baseline_plans",
    "compare",
    "load_saved",
    "output_files",
    "peak_rss_mb",
    "polish",
    "reextract_and_compare",
    "resolve_scenario",
    "run_training",
    "save_outputs",
    "train_and_compare",
    "train_fleet",
]
