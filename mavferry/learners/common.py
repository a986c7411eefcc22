"""What every learner returns: the trained agent, its learning curve and its route."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavferry.core.route import Route
from mavferry.core.scenario import Scenario, network_fingerprint
from mavferry.core.vehicle import VehicleProfile, check_kinematics
from mavferry.dtn.model import FerryModel
from mavferry.planners.extract import Extraction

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
        self, ret: float, delays: list[np.ndarray], eps: float, *, loss: float = math.nan
    ) -> None:
        """Record an episode from its return, the delays it delivered, its ε and its loss."""
        self.returns.append(ret)
        d = np.concatenate(delays) if delays else np.empty(0)
        self.ad_s.append(float(d.mean()) if d.size else float("nan"))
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
        """The route the trained greedy policy flies (Algorithm 4)."""
        return self.extraction.route


def recent_mean(values: list[float], k: int = 20) -> float:
    """Mean of the last ``k`` values (for the progress bar)."""
    tail = values[-k:]
    return float(np.mean(tail)) if tail else float("nan")


def model_from_meta(meta: dict[str, object], scenario: Scenario) -> FerryModel:
    """The :class:`FerryModel` a saved agent was trained on (``kinematics`` and ``profile``
    recorded since issue 7; older files are constant-velocity)."""
    kin = check_kinematics(str(meta.get("kinematics", "constant")))
    prof = meta.get("profile")
    profile = VehicleProfile(**prof) if isinstance(prof, dict) else None
    wait = meta.get("wait_s")
    wait_s = float(wait) if isinstance(wait, int | float) and math.isfinite(wait) else None
    beta = meta["beta"]
    assert isinstance(beta, int | float)
    return FerryModel.of(scenario, beta=float(beta), wait_s=wait_s, kinematics=kin, profile=profile)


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
