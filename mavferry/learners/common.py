"""What every learner returns: the trained agent, its learning curve and its route."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario, network_fingerprint
from mavferry.core.vehicle import VehicleProfile
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.metrics import analytic_ad_idx
from mavferry.dtn.model import FerryModel
from mavferry.planners.extract import Extraction, extract_route
from mavferry.timing.flight import scenario_flight

#: Called once per episode: (episode done, total episodes, ε, return of that episode).
Progress = Callable[[int, int, float, float], None]


@dataclass
class LearningCurve:
    """One entry per training episode."""

    returns: list[float] = field(default_factory=list)
    """Undiscounted sum of the eq. 6 rewards of the episode (≈ −total delay accrued)."""
    ad_s: list[float] = field(default_factory=list)
    """Mean delay of the messages delivered during the episode (nan if none)."""
    epsilon: list[float] = field(default_factory=list)
    """Exploration rate used in the episode."""
    loss: list[float] = field(default_factory=list)
    """Mean training loss of the episode's gradient steps (nan when it took none, or the
    learner has no loss: TD(0))."""

    def add(
        self, ret: float, delays: list[tuple[int, float]], eps: float, *, loss: float = math.nan
    ) -> None:
        """Record an episode from its return, what it delivered (per step: the env's
        ``(info["delivered"], info["delay_sum_s"])``), its ε and its loss."""
        self.returns.append(ret)
        count = sum(c for c, _ in delays)
        self.ad_s.append(sum(d for _, d in delays) / count if count else float("nan"))
        self.epsilon.append(eps)
        self.loss.append(loss)

    def as_dict(self) -> dict[str, list[float]]:
        """JSON-friendly form (for metrics.json; ``loss`` only from a learner that has one)."""
        doc = {"returns": self.returns, "ad_s": self.ad_s, "epsilon": self.epsilon}
        if any(math.isfinite(x) for x in self.loss):
            doc["loss"] = self.loss
        return doc


@dataclass
class TrainResult:
    """A finished training run (td0 or dqn)."""

    algo: str
    scenario: Scenario
    agent: Any
    """:class:`mavferry.learners.td0.TD0Agent` or :class:`mavferry.learners.dqn.DQNAgent`."""
    config: dict[str, Any]
    curve: LearningCurve
    train_s: float
    """Wall time of training (extraction excluded)."""
    extraction: Extraction
    steps: int
    """Environment steps taken during training."""

    @property
    def route(self) -> Route:
        """The learner's route: the one its trained greedy policy flies (Algorithm 4), or its
        reference route where that is worse (``extraction.how == "reference"``,
        :func:`accept`)."""
        return self.extraction.route


#: :func:`accept`: the policy's route is kept when its AD ≤ the reference's × (1 + this)
#: (the same cycle scored from another rotation differs by rounding only).
ACCEPT_RTOL = 1e-9


@dataclass(frozen=True)
class Reference:
    """The route a learner's result is held against (issue 12: the learned route is never
    worse than it): the anchored learners' warm-start cycle ρ, or the TSP tour."""

    name: str
    """Which planner gave it: ``"best-cycle"`` or ``"tsp"``."""
    indices: tuple[int, ...]
    """The cycle, as node indices."""

    def as_dict(self) -> dict[str, object]:
        """For a saved model's metadata."""
        return {"name": self.name, "route": list(self.indices)}

    @classmethod
    def from_meta(cls, doc: object, n: int) -> Reference | None:
        """The reference a saved model recorded (None for a model saved without one)."""
        if not isinstance(doc, dict):
            return None
        idx = tuple(int(x) for x in doc["route"])
        if sorted(set(idx)) != list(range(n)):
            raise ValueError("the saved reference route does not visit every node")
        return cls(str(doc["name"]), idx)


@dataclass(frozen=True)
class CheckedExtraction(Extraction):
    """A learner's route after the acceptance test of :func:`accept`: the policy's own route
    (``from_reference`` False: the fields are the policy's extraction) or, where that was
    worse, the reference route (``how == "reference"``, ``settled`` and ``covers`` True, the
    rollout still the policy's)."""

    reference: str = ""
    """Name of the reference route (:attr:`Reference.name`)."""
    reference_ad_s: float = math.nan
    """Analytic AD of the reference route (under the model's kinematics)."""
    policy: Extraction | None = None
    """The policy's own extraction (its route, how it was found, its AD)."""
    from_reference: bool = False
    """True: the policy's route was worse than the reference's, and ``route`` is the reference."""

    @property
    def how(self) -> str:
        """``"reference"`` where the route is the reference, else the policy's ``how``."""
        return "reference" if self.from_reference else super().how

    @property
    def policy_ad_s(self) -> float:
        """Analytic AD of the policy's own route (inf when it misses nodes)."""
        return self.ad_s if self.policy is None else self.policy.ad_s

    def acceptance(self) -> dict[str, object]:
        """The test's figures, for tables and JSON."""
        pol = self.policy
        return {
            "reference": self.reference,
            "reference_ad_s": self.reference_ad_s,
            "policy_ad_s": self.policy_ad_s,
            "policy_route": None if pol is None else list(pol.route.nodes),
            "policy_extraction": None if pol is None else pol.how,
            "accepted": not self.from_reference,
        }


def route_ad(scenario: Scenario, model: FerryModel, idx: Sequence[int]) -> float:
    """Analytic AD of the cycle ``idx`` under ``model``'s kinematics (the referee
    :func:`~mavferry.planners.extract.extract_route` scores routes with)."""
    if model.multicopter:
        return model.flight.ad(scenario, list(idx))
    return analytic_ad_idx(scenario.leg_time_s, scenario.rate_matrix, list(idx))


def accept(
    scenario: Scenario, model: FerryModel, policy_ex: Extraction, ref: Reference
) -> CheckedExtraction:
    """The acceptance test of policy iteration, on the exact AD: the policy's route is the
    learner's result only if its analytic AD is no worse than the reference's (relative
    tolerance :data:`ACCEPT_RTOL`); otherwise the result is the reference route, labelled so
    (``how == "reference"``) and carrying both ADs. A route that misses nodes (AD inf) always
    loses. Deterministic: the same policy and reference always give the same answer."""
    ref_ad = route_ad(scenario, model, ref.indices)
    kw: dict[str, Any] = {"reference": ref.name, "reference_ad_s": ref_ad, "policy": policy_ex}
    if policy_ex.ad_s <= ref_ad * (1.0 + ACCEPT_RTOL):
        return CheckedExtraction(
            route=policy_ex.route, settled=policy_ex.settled, rollout=policy_ex.rollout,
            ad_s=policy_ex.ad_s, covers=policy_ex.covers, **kw,
        )  # fmt: skip
    route = Route.from_indices(scenario, list(ref.indices)).canonical()
    return CheckedExtraction(
        route=route, settled=True, rollout=policy_ex.rollout,
        ad_s=route_ad(scenario, model, route.indices(scenario)), covers=True,
        from_reference=True, **kw,
    )  # fmt: skip


def reference_of(
    scenario: Scenario, model: FerryModel, *, search: bool, seed: int = 0
) -> Reference:
    """The reference a learner is held against: the TSP tour, or (``search``) the better of
    :func:`~mavferry.planners.baselines.best_cycle` (``seed``) and the TSP tour by
    :func:`route_ad` under ``model`` (a tie goes to the search's route)."""
    from mavferry.planners.baselines import best_cycle, tsp

    t = tuple(tsp(scenario).indices(scenario))
    if not search:
        return Reference("tsp", t)
    b = tuple(best_cycle(scenario, seed=seed).indices(scenario))
    if route_ad(scenario, model, b) <= route_ad(scenario, model, t):
        return Reference("best-cycle", b)
    return Reference("tsp", t)


def learned_extraction(scenario: Scenario, agent: Any) -> Extraction:
    """The route of a (trained or loaded) agent, as its learner reports it: the policy's
    extraction (``agent.extract_policy(scenario)`` where the agent has one, e.g. the anchored
    agents' few starts; else :func:`extract_route` from every start), then :func:`accept`
    against ``agent.reference`` where the agent has one."""
    own = getattr(agent, "extract_policy", None)
    ex = own(scenario) if own is not None else extract_route(scenario, agent.model, agent.policy)
    ref = getattr(agent, "reference", None)
    return ex if ref is None else accept(scenario, agent.model, ex, ref)


def ferry_env(env_or_scenario: FerryEnv | Scenario, *, beta: float, max_steps: int) -> FerryEnv:
    """The environment a learner trains on: the given one (its timing kept; the learner sets
    its ``max_steps``), or the constant-velocity env of a scenario at ``beta``."""
    if isinstance(env_or_scenario, FerryEnv):
        return env_or_scenario
    return FerryEnv(env_or_scenario, beta=beta, max_steps=max_steps)


def recent_mean(values: list[float], k: int = 20) -> float:
    """Mean of the last ``k`` values (for the progress bar)."""
    tail = values[-k:]
    return float(np.mean(tail)) if tail else float("nan")


def flight_meta(model: FerryModel) -> dict[str, object]:
    """What a saved agent records of its flight model (read back by :func:`model_from_meta`):
    ``kinematics`` and, under multicopter, the vehicle's ``profile`` (None under constant:
    the scenario's leg times)."""
    prof = asdict(model.flight.profile) if model.multicopter else None
    return {"kinematics": model.kinematics, "profile": prof}


def model_from_meta(meta: dict[str, object], scenario: Scenario) -> FerryModel:
    """The :class:`FerryModel` a saved agent was trained on: its flight model from
    ``kinematics`` and ``profile`` (recorded since issue 7; older files are constant-velocity;
    no profile: the scenario's ``[vehicle]``), in the scenario's wind."""
    prof = meta.get("profile")
    profile = VehicleProfile(**prof) if isinstance(prof, dict) else None
    flight = scenario_flight(scenario, str(meta.get("kinematics", "constant")), profile)
    wait = meta.get("wait_s")
    wait_s = float(wait) if isinstance(wait, int | float) and math.isfinite(wait) else None
    beta = meta["beta"]
    assert isinstance(beta, int | float)
    return FerryModel.of(scenario, beta=float(beta), wait_s=wait_s, flight=flight)


def scenario_meta(scenario: Scenario) -> dict[str, object]:
    """What a saved model records of the scenario it was trained on (checked by
    :func:`check_scenario_meta` when it is loaded)."""
    return {
        "scenario": scenario.name,
        "n": scenario.n,
        "network_fingerprint": network_fingerprint(scenario),
    }


def check_scenario_meta(meta: dict[str, Any], path: Path, algo: str, scenario: Scenario) -> None:
    """ValueError (one line naming ``path``) unless ``meta`` is an ``algo`` model saved for
    ``scenario`` (same nodes, positions and rates: :func:`network_fingerprint`)."""
    if meta.get("algo") != algo:
        raise ValueError(f"{path}: a {meta.get('algo')} model, not {algo}")
    want = network_fingerprint(scenario)
    got = meta.get("network_fingerprint")
    if got is None:
        raise ValueError(
            f"{path}: saved without a scenario fingerprint (an older mavferry); "
            f"retrain it on {scenario.name!r}"
        )
    if got != want:
        raise ValueError(
            f"{path}: a {algo} model trained on scenario {meta.get('scenario')!r} "
            f"({meta.get('n')} nodes, fingerprint {got}), not on {scenario.name!r} "
            f"({scenario.n} nodes, fingerprint {want}): nodes, positions or rates differ"
        )
