"""Files in and out: JSON that scripts can read (numpy scalars become Python numbers,
inf/NaN become null), where the bundled scenarios live, and safe output paths (folder
names from user text, nothing written outside the output folder or through a symlink).

The one rule for JSON: everything mavferry writes as JSON (files, ``--json``, the
sweep's results, saved models' metadata, worker pipes) goes through :func:`dumps_json`,
which writes standard JSON only (no ``NaN``/``Infinity``: a non-finite float is
``null``, and the document says what it means, e.g. ``"complete": false``)."""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mavferry.core.errors import MavferryError, read_user_text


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


def bundled_names() -> list[str]:
    """The names of the bundled scenarios (``missions/*.toml``), sorted."""
    return sorted(p.stem for p in MISSIONS_DIR.glob("*.toml")) if MISSIONS_DIR.is_dir() else []


def unknown_scenario_hint(name: str) -> str:
    """What to say after a scenario name that is neither a file nor bundled: the closest
    bundled names (difflib), and where the list is."""
    import difflib

    names = bundled_names()
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
    said = f"did you mean {' or '.join(close)}? " if close else ""
    return f"{said}bundled: {', '.join(names)} (`mavferry scenarios` describes them)"


def bundled_scenario(name: str) -> Path:
    """``missions/<name>.toml`` of the source tree, e.g. ``bundled_scenario("network1")``."""
    path = MISSIONS_DIR / f"{name}.toml"
    if not path.is_file():
        raise MavferryError(
            f"{path}: bundled scenario {name!r} not found (is mavferry installed from its source tree?)"
        )
    return path


# --------------------------------------------------------------------------- safe paths

_UNSAFE_NAME = re.compile(r"[^A-Za-z0-9._-]+")

#: Longest folder name derived from a scenario name.
MAX_FOLDER_NAME = 64


def safe_folder_name(name: str) -> str:
    """One path component derived from ``name`` (a scenario's, say): every run of characters
    other than ASCII letters, digits, ``.``, ``_`` and ``-`` becomes ``_``, leading dots go
    (no hidden folders, no ``..``), at most :data:`MAX_FOLDER_NAME` characters; never empty.

    ``"../../escaped"`` → ``"_.._escaped"``, ``"/etc/x"`` → ``"_etc_x"``.
    """
    slug = _UNSAFE_NAME.sub("_", name).lstrip(".")[:MAX_FOLDER_NAME]
    return slug if slug.strip("._-") else "scenario"


def path_inside(root: Path, *parts: str) -> Path:
    """``root / parts``, refusing (MavferryError) a path that leaves ``root`` once ``..``
    and symbolic links are resolved."""
    path = root.joinpath(*parts)
    base = root.resolve()
    try:
        path.resolve().relative_to(base)
    except ValueError:
        raise MavferryError(
            f"{path}: resolves outside the output folder {root} (a '..' or a symbolic link)"
        ) from None
    return path


def check_new_file(path: Path, force: bool) -> None:
    """Refuse to write over what the user has unless ``force``: an existing file, or a
    symbolic link (even a dangling one: writing would create or change its target)."""
    if force:
        return
    if path.is_symlink():
        raise MavferryError(
            f"{path}: is a symbolic link (to {os.readlink(path)}); refusing to write through it "
            "(use --force)"
        )
    if path.exists():
        raise MavferryError(f"{path}: already exists (use --force to overwrite)")


# --------------------------------------------------------------------------- user JSON


def parse_json(text: str, where: str, error: type[MavferryError] = MavferryError) -> Any:
    """``json.loads`` with every parser failure as one ``error`` line naming ``where``:
    invalid JSON (with its line), an integer of more than 4,300 digits, nesting too deep."""
    try:
        return json.loads(text.lstrip("\ufeff"))
    except json.JSONDecodeError as exc:
        raise error(f"{where}:{exc.lineno}: invalid JSON: {exc.msg}") from None
    except RecursionError:
        raise error(f"{where}: invalid JSON: arrays or objects nested too deep") from None
    except (ValueError, MemoryError) as exc:  # e.g. the int digits limit
        raise error(f"{where}: invalid JSON: {str(exc).split(':')[0][:120]}") from None


def read_user_json(path: Path, what: str, *, max_bytes: int = 16 << 20) -> Any:
    """A small JSON file the user points at (a train folder's ``route.json``): a regular
    file of at most ``max_bytes``, parsed with :func:`parse_json`."""
    return parse_json(read_user_text(path, what, max_bytes=max_bytes), str(path))
