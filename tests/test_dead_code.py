"""No dead private code: every private function, class or attribute mavferry or the stub
defines (``def _x``, ``class _X``, ``self._x = ...``) is read somewhere in its module."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODULES = sorted(
    [*ROOT.joinpath("mavferry").rglob("*.py"), *ROOT.joinpath("sitl_stub").rglob("*.py")]
)


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def unused_private_names(source: str) -> list[str]:
    tree = ast.parse(source)
    defined: dict[str, int] = {}
    used: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            if _private(node.name):
                defined.setdefault(node.name, node.lineno)
        elif isinstance(node, ast.Attribute):
            if isinstance(node.ctx, ast.Store) and _private(node.attr):
                defined.setdefault(node.attr, node.lineno)
            elif not isinstance(node.ctx, ast.Store):
                used.add(node.attr)
        elif isinstance(node, ast.Name) and not isinstance(node.ctx, ast.Store):
            used.add(node.id)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            used.add(node.value)  # getattr(self, "_x"), __all__
    return [f"{name} (line {line})" for name, line in defined.items() if name not in used]


def test_the_check_finds_dead_code():
    planted = "def _f(x):\n    return x\n\nclass A:\n    def __init__(self):\n        self._x = 1\n"
    assert unused_private_names(planted) == ["_f (line 1)", "_x (line 6)"]


def test_no_unused_private_names():
    dead = {
        str(p.relative_to(ROOT)): names
        for p in MODULES
        if (names := unused_private_names(p.read_text()))
    }
    assert dead == {}
