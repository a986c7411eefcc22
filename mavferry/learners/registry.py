"""The learners mavferry can train, by name: one :class:`Learner` entry each.

Adding a learner is one module (``mavferry/learners/<name>.py`` with a frozen
``<Name>Config`` dataclass, ``train(cfg, env, *, progress=None) -> TrainResult``
and an agent class with ``load(path, scenario)``) plus one line in
:data:`LEARNERS`. ``mavferry train``, ``run``, ``sweep``, ``bench learners`` and
:func:`load_agent` read this table; nothing else names a learner.

Modules are imported only when a learner is used, so choosing td0 never imports torch.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavferry.core.errors import MavferryError
from mavferry.core.scenario import Scenario


@dataclass(frozen=True)
class Learner:
    """Where a learner lives and what it saves."""

    name: str
    """The ``--algo`` name."""
    module: str
    """Its module, imported on first use."""
    config: str
    """Name of its frozen config dataclass in ``module``."""
    agent: str
    """Name of its agent class (``load(path, scenario)``) in ``module``."""
    model_files: tuple[str, ...]
    """Files a saved model consists of; the first one marks a saved model (``--force`` guards
    all); empty for a learner that saves none (the fleet learners)."""
    summary: str
    """One line for ``--help`` and the docs."""
    time_target_s: float = 120.0
    """``mavferry bench learners``: the most training wall time per seed network (issue 3)."""
    rss_target_mb: float = 600.0
    """``mavferry bench learners``: the most peak RSS of one training run (issue 3)."""

    def _attr(self, name: str) -> Any:
        return getattr(importlib.import_module(self.module), name)

    @property
    def config_cls(self) -> Any:
        """The config dataclass."""
        return self._attr(self.config)

    @property
    def train(self) -> Any:
        """``train(cfg, env, *, progress=None) -> TrainResult``."""
        return self._attr("train")

    @property
    def agent_cls(self) -> Any:
        """The agent class."""
        return self._attr(self.agent)

    @property
    def config_ref(self) -> str:
        """``module:Config``, for workers that import it themselves (the sweep)."""
        return f"{self.module}:{self.config}"

    @property
    def train_ref(self) -> str:
        """``module:train``."""
        return f"{self.module}:train"


#: Every learner by ``--algo`` name; the first is the default.
LEARNERS: dict[str, Learner] = {
    "td0": Learner("td0", "mavferry.learners.td0", "TD0Config", "TD0Agent", ("td0.npz",),
                   "TD(0) with linear value approximation (seed eq. 7, 12, 13)", 30.0, 150.0),
    "dqn": Learner("dqn", "mavferry.learners.dqn", "DQNConfig", "DQNAgent", ("dqn.pt", "dqn.json"),
                   "Deep Q-Learning with experience replay (seed Algorithm 2; torch)", 120.0, 600.0),
}  # fmt: skip


#: Learners for K ferries (``train --uavs K``, ``bench fleet``), by ``--algo`` name: entries of
#: the same kind, whose ``train(cfg, scenario, *, uavs, reference=None, reference_s=0.0,
#: progress=None)`` returns a :class:`~mavferry.learners.fleet_td0.FleetTrainResult`; they
#: save no model (``model_files`` empty). :mod:`mavferry.pipeline.fleet_learn` reads this table.
FLEET_LEARNERS: dict[str, Learner] = {
    "td0": Learner("td0", "mavferry.learners.fleet_td0", "FleetTD0Config", "FleetTD0Agent", (),
                   "Decentralised TD(0) for K ferries on shared buffers (issue 17 item 3c)"),
}  # fmt: skip


def names() -> tuple[str, ...]:
    """The registered ``--algo`` names."""
    return tuple(LEARNERS)


def get(name: str) -> Learner:
    """The learner called ``name`` (a :class:`MavferryError` naming the choices otherwise)."""
    return _entry(LEARNERS, name, "choose one of")


def get_fleet(name: str) -> Learner:
    """The fleet learner called ``name`` (a :class:`MavferryError` naming the choices otherwise)."""
    return _entry(FLEET_LEARNERS, name, "a learner for K ferries is one of")


def _entry(table: dict[str, Learner], name: str, choose: str) -> Learner:
    try:
        return table[name]
    except KeyError:
        raise MavferryError(f"--algo {name!r}: {choose} {', '.join(table)}") from None


def load_agent(model_dir: Path, scenario: Scenario) -> Any:
    """Load the agent saved in ``model_dir`` by whichever learner saved it, for ``scenario``.

    Only the saving learner's module is imported (a td0 model never imports torch).
    Raises FileNotFoundError when the folder holds no saved model, ValueError
    when the model does not fit the scenario.
    """
    model_dir = Path(model_dir)
    for learner in LEARNERS.values():
        path = model_dir / learner.model_files[0]
        if path.is_file():
            return learner.agent_cls.load(path, scenario)
    marks = ", ".join(lr.model_files[0] for lr in LEARNERS.values())
    raise FileNotFoundError(f"{model_dir}: no saved model ({marks}) in it")


__all__ = ["FLEET_LEARNERS", "LEARNERS", "Learner", "get", "get_fleet", "load_agent", "names"]
