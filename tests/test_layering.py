"""The rooms of the code keep to themselves: the packages import only downwards in the order
core → timing → dtn → planners → learners → mission → link → pipeline/sweep → cli, no module
imports another that imports it back (typing-only imports included), torch only in the DQN,
pyproj only in geo, pymavlink's transport (mavutil) only in the link driver and the stub,
mavferry never imports sitl_stub, and the stub uses only the planner's geometry, timing,
mission model and protocol state machines."""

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


#: Package → layer. A module may import its own package and lower layers only.
LAYERS = {
    "core": 1,
    "timing": 2,
    "dtn": 3,
    "planners": 4,
    "learners": 5,
    "mission": 6,
    "link": 7,
    "pipeline": 8,
    "sweep": 8,
    "cli": 9,
}
#: Top-level modules of the package (the Gymnasium registration and ``python -m mavferry``).
TOP = {"mavferry", "mavferry.__main__"}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def module_graph() -> dict[str, set[str]]:
    """mavferry module → the mavferry modules it imports (anywhere in the file)."""
    paths = {module_name(p): p for p in (ROOT / "mavferry").rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module.startswith("mavferry"):
                    for alias in node.names:
                        sub = f"{node.module}.{alias.name}"
                        deps.add(sub if sub in paths else node.module)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.startswith("mavferry"))
        graph[name] = {d for d in deps if d in paths and d != name}
    return graph


def package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in LAYERS) else ""


def test_every_module_is_in_a_layer():
    loose = [m for m in module_graph() if m not in TOP and package(m) not in LAYERS]
    assert not loose, f"modules outside the layered packages: {loose}"


def test_packages_import_only_downwards():
    bad = [
        f"{m} -> {d}"
        for m, deps in module_graph().items()
        for d in deps
        if m not in TOP
        and package(m) != package(d)
        and (
            d == "mavferry.__main__"
            or (d != "mavferry" and LAYERS[package(d)] >= LAYERS[package(m)])
        )
    ]
    assert not bad, bad
    # the package root (version, Gymnasium registration) is importable from anywhere: it
    # imports nothing of ours
    assert not module_graph()["mavferry"]


def test_no_import_cycle():
    graph = module_graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(d) :], d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_graph_check_finds_a_cycle(tmp_path, monkeypatch):
    """The cycle and layer checks above are live: a planted upward import fails them."""
    pkg = tmp_path / "mavferry"
    for sub in ("core", "dtn"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "core" / "a.py").write_text("from mavferry.dtn import b\n")
    (pkg / "dtn" / "b.py").write_text("from mavferry.core import a\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    import pytest

    with pytest.raises(AssertionError, match="import cycle"):
        test_no_import_cycle()
    with pytest.raises(AssertionError, match=r"mavferry\.core\.a -> mavferry\.dtn\.b"):
        test_packages_import_only_downwards()


def test_outside_worlds_have_one_owner():
    for path in (ROOT / "mavferry").rglob("*.py"):
        mods = imports_of(path)
        rel = path.relative_to(ROOT).as_posix()
        if "torch" in mods:
            assert rel == "mavferry/learners/dqn.py", rel
        if "pyproj" in mods:
            assert rel == "mavferry/core/geo.py", rel
        if any(m == "shapely" or m.startswith("shapely.") for m in mods):
            assert rel == "mavferry/core/airspace.py", rel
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
    assert users <= {"mavferry/link/driver.py", "sitl_stub/__main__.py"}, users


def test_stub_imports_only_geometry_timing_and_the_mission_model():
    allowed = (
        "mavferry.core.geo",
        "mavferry.core.vehicle",
        "mavferry.timing.legs",
        "mavferry.timing.flight",
        "mavferry.mission.items",
        "mavferry.link.protocol",
        "mavferry.link.urls",  # the listen port checked free
        "mavferry.core.errors",
        "mavferry.core.wind",
        "mavferry.timing.wind",
        "mavferry.core.io",
    )  # fmt: skip  (io: --json's dumps_json)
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
        "import sys, mavferry, mavferry.cli, mavferry.learners.td0, mavferry.pipeline.validate, mavferry.cli.run; "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
