"""The algorithms a sweep can train, as import references (``"module:attribute"``) of
their config dataclass and ``train`` function, read from the learner registry. The
references travel inside each task and are imported in the worker, so a worker
needs nothing from the driver but the task itself."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from mavferry.learners.registry import LEARNERS


@dataclass(frozen=True)
class AlgoRef:
    """Where an algorithm's config dataclass and train function live (``module:name``)."""

    config: str
    train: str


#: Algorithms a sweep can train. Tests add pseudo-algorithms here (monkeypatch), never the code.
ALGORITHMS: dict[str, AlgoRef] = {
    name: AlgoRef(learner.config_ref, learner.train_ref) for name, learner in LEARNERS.items()
}


def resolve(ref: str) -> Any:
    """Import ``"package.module:attr"`` and return the attribute."""
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)
