"""The rooms of the code keep to themselves: torch only in the DQN, pyproj only in geo,
mavferry never imports sitl_stub."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def test_outside_worlds_have_one_owner():
    for path in (ROOT / "mavferry").rglob("*.py"):
        mods = imports_of(path)
        rel = path.relative_to(ROOT).as_posix()
        if "torch" in mods:
            assert rel == "mavferry/agents/dqn.py", rel
        if "pyproj" in mods:
            assert rel == "mavferry/geo.py", rel
        assert "sitl_stub" not in mods, rel


def test_cli_and_pipeline_do_not_import_torch():
    code = (
        "import sys, mavferry, mavferry.cli, mavferry.agents.td0, mavferry.validate, mavferry.cli.run; "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
