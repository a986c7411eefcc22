"""Files in and out: JSON that scripts can read (numpy scalars become Python numbers,
inf/NaN become null) and where the bundled scenarios live.

The one rule for JSON: everything mavferry writes as JSON (files, ``--json``, the
sweep's results, saved models' metadata, worker pipes) goes through :func:`dumps_json`,
which writes standard JSON only (no ``NaN``/``Infinity``: a non-finite float is
``null``, and the document says what it means, e.g. ``"complete": false``)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mavferry.core.errors import MavferryError


def json_ready(value: Any) -> Any:
    """A copy of ``value`` that :func:`json.dumps` writes as strict JSON.

    numpy scalars and arrays become Python numbers and lists, non-finite floats become
    ``None`` (null), tuples become lists and dictionary keys strings.
    """
    if hasattr(value, "tolist") and not isinstance(value, list | dict | str):
        value = value.tolist()  # numpy scalars and arrays
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value


def dumps_json(
    value: Any,
    *,
    indent: int | None = None,
    sort_keys: bool = False,
    default: Callable[[Any], Any] | None = None,
) -> str:
    """``value`` as standard JSON (:func:`json_ready`, then ``allow_nan=False``): the one
    way mavferry writes JSON. ``default`` converts other objects, as in :func:`json.dumps`."""
    return json.dumps(
        json_ready(value), indent=indent, sort_keys=sort_keys, default=default, allow_nan=False
    )


#: The repository's ``missions/`` folder (mavferry is installed from a checkout, editable).
MISSIONS_DIR = Path(__file__).resolve().parent.parent.parent / "missions"


def bundled_scenario(name: str) -> Path:
    """``missions/<name>.toml`` of the source tree, e.g. ``bundled_scenario("network1")``."""
    path = MISSIONS_DIR / f"{name}.toml"
    if not path.is_file():
        raise MavferryError(
            f"{path}: bundled scenario {name!r} not found (is mavferry installed from its source tree?)"
        )
    return path
