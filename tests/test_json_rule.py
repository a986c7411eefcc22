"""One rule for the JSON mavferry writes: standard JSON (no NaN/Infinity), via dumps_json."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mavferry.core.io import dumps_json

ROOT = Path(__file__).resolve().parent.parent


def test_non_finite_is_null_and_numpy_is_plain():
    doc = {"inf": math.inf, "nan": np.float64("nan"), "arr": np.arange(3), 1: (np.int64(2),)}
    text = dumps_json(doc)
    assert json.loads(text) == {"inf": None, "nan": None, "arr": [0, 1, 2], "1": [2]}
    assert "Infinity" not in text and "NaN" not in text


def test_strict_even_when_default_returns_a_non_finite_float():
    with pytest.raises(ValueError):
        dumps_json({"x": object()}, default=lambda _: math.inf)


def test_nothing_else_calls_json_dump():
    """Every writer goes through core.io.dumps_json (json.loads is fine anywhere)."""
    offenders = []
    for path in [
        *ROOT.joinpath("mavferry").rglob("*.py"),
        *ROOT.joinpath("sitl_stub").rglob("*.py"),
    ]:
        if path == ROOT / "mavferry" / "core" / "io.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.Attribute)
                and node.attr in ("dump", "dumps")
                and isinstance(node.value, ast.Name)
                and node.value.id == "json"
            ):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert offenders == []
