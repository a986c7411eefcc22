"""Results on disk under ``--out``: one file per finished task, written atomically.

Layout::

    OUT/tasks/<task id>.json   one per task, as it finishes (ok or failed)
    OUT/results.jsonl          one row per task of the current grid, rewritten as they finish
    OUT/baselines.json         TSP and best-cycle AD per scenario (computed once)
    OUT/summary.json, OUT/summary.txt, OUT/ad_by_setting.png   written at the end

Every file is written to a temporary name in the same folder and moved into place
with :func:`os.replace`, so an interrupted sweep leaves either the old file or the new
one, never half of one. On a re-run, a task whose file holds an ``ok`` result for the
same task (same scenario content, algorithm, parameters and seed) is skipped; failed
tasks are run again.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mavferry.core.errors import MavferryError
from mavferry.core.io import dumps_json
from mavferry.sweep.grid import TaskSpec


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, tuple | set):
        return list(value)
    return str(value)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and :func:`os.replace`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def dumps(obj: Any, *, indent: int | None = None) -> str:
    """Standard JSON (:func:`mavferry.core.io.dumps_json`: inf/NaN are null; a row whose
    route misses a node says ``"complete": false``)."""
    return dumps_json(obj, default=_json_default, indent=indent)


def atomic_write_json(path: Path, obj: Any) -> None:
    """:func:`atomic_write_text` of ``obj`` as indented JSON."""
    atomic_write_text(path, dumps(obj, indent=2) + "\n")


class ResultStore:
    """The ``--out`` folder of a sweep."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        if self.out.exists() and not self.out.is_dir():
            raise MavferryError(f"--out {self.out}: exists and is not a folder")
        self.tasks_dir = self.out / "tasks"
        self.tasks_dir.mkdir(parents=True, exist_ok=True)
        self.results_path = self.out / "results.jsonl"
        self._rows: dict[str, dict[str, Any]] = {}

    def task_path(self, spec: TaskSpec) -> Path:
        return self.tasks_dir / f"{spec.task_id}.json"

    def load(self, spec: TaskSpec) -> dict[str, Any] | None:
        """The stored row of ``spec`` if it is this task's (else None: unreadable or stale)."""
        path = self.task_path(spec)
        try:
            row = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(row, dict) or row.get("key") != json.loads(dumps(spec.key())):
            return None
        return row

    def finished(self, specs: Iterable[TaskSpec]) -> dict[str, dict[str, Any]]:
        """Task id → stored ``ok`` row, for the specs already done (resume)."""
        out = {}
        for spec in specs:
            row = self.load(spec)
            if row is not None and row.get("status") == "ok":
                out[spec.task_id] = row
        return out

    def put(self, spec: TaskSpec, row: dict[str, Any]) -> None:
        """Record one finished task (its own file, atomically) and remember it for the jsonl."""
        row = {**row, "key": spec.key()}
        atomic_write_json(self.task_path(spec), row)
        self._rows[spec.task_id] = row

    def remember(self, spec: TaskSpec, row: dict[str, Any]) -> None:
        """Take a row found on disk (a skipped task) into ``results.jsonl``."""
        self._rows[spec.task_id] = row

    def write_results(self, order: Iterable[TaskSpec]) -> list[dict[str, Any]]:
        """Rewrite ``results.jsonl`` (rows of the grid in grid order); return those rows."""
        rows = [self._rows[s.task_id] for s in order if s.task_id in self._rows]
        atomic_write_text(self.results_path, "".join(dumps(r) + "\n" for r in rows))
        return rows

    def read_json(self, name: str) -> Any:
        """A top-level JSON file of the folder, or None."""
        try:
            return json.loads((self.out / name).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None

    def write_json(self, name: str, obj: Any) -> Path:
        path = self.out / name
        atomic_write_json(path, obj)
        return path
