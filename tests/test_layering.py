"""The rooms of the code keep to themselves: torch only in the DQN, pyproj only in geo,
pymavlink's transport (mavutil) only in the link and the stub, mavferry never imports
sitl_stub, and the stub uses only the planner's geometry, timing and mission model."""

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


def mavutil_users(path: Path) -> bool:
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.ImportFrom)
            and node.module == "pymavlink"
            and any(alias.name == "mavutil" for alias in node.names)
        ):
            return True
        if isinstance(node, ast.Import) and any(a.name == "pymavlink.mavutil" for a in node.names):
            return True
    return False


def test_mavutil_only_in_the_link_and_the_stub():
    users = {
        p.relative_to(ROOT).as_posix()
        for pkg in ("mavferry", "sitl_stub")
        for p in (ROOT / pkg).rglob("*.py")
        if mavutil_users(p)
    }
    assert users <= {"mavferry/mission/link.py", "sitl_stub/__main__.py"}, users


def test_stub_imports_only_geometry_timing_and_the_mission_model():
    allowed = ("mavferry.geo", "mavferry.kinematics", "mavferry.legs", "mavferry.mission.items",
               "mavferry.mission.protocol")  # fmt: skip
    for path in (ROOT / "sitl_stub").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.ImportFrom)
                and node.module
                and node.module.startswith("mavferry")
            ):
                assert node.module in allowed, (path.name, node.module)
        assert "torch" not in imports_of(path) and "pyproj" not in imports_of(path), path.name


def test_cli_and_pipeline_do_not_import_torch():
    code = (
        "import sys, mavferry, mavferry.cli, mavferry.agents.td0, mavferry.validate, mavferry.cli.run; "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
