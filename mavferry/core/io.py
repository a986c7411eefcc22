"""Files in and out: JSON that scripts can read (numpy scalars become Python numbers,
inf/NaN become null) and where the bundled scenarios live."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from mavferry.core.errors import MavferryError


def json_ready(value: Any) -> Any:
    """A copy of ``value`` that :func:`json.dumps` writes as strict JSON.

    numpy scalars and 0-d arrays become Python numbers, non-finite floats become
    ``None`` (null), tuples become lists and dictionary keys strings.
    """
    if hasattr(value, "item") and not isinstance(value, list | dict | str):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value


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
