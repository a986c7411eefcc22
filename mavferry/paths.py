"""Where the bundled scenarios live (``missions/`` at the top of the source tree)."""

from __future__ import annotations

from pathlib import Path

from mavferry.errors import MavferryError

#: The repository's ``missions/`` folder (mavferry is installed from a checkout, editable).
MISSIONS_DIR = Path(__file__).resolve().parent.parent / "missions"


def bundled_scenario(name: str) -> Path:
    """``missions/<name>.toml`` of the source tree, e.g. ``bundled_scenario("network1")``."""
    path = MISSIONS_DIR / f"{name}.toml"
    if not path.is_file():
        raise MavferryError(
            f"{path}: bundled scenario {name!r} not found (is mavferry installed from its source tree?)"
        )
    return path
