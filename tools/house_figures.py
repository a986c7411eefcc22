"""The house figures of docs/architecture.md: ``python tools/house_figures.py [TREE] [-v]``.

``ast`` over ``TREE/mavferry/**/*.py`` (lines include docstrings and comments, as
``wc -l``): functions over 80 lines, functions over 8 parameters (``self``/``cls`` not
counted, ``*args``/``**kw`` counted), signatures with a ``kinematics`` / ``profile``
parameter, calls passing both ``kinematics=`` and ``profile=``, ``dict[str, Any]``
annotations, and the JSON built in ``cli/``: an ``emit_json``/``dumps_json`` call in
``mavferry/cli/`` (``emit_json`` itself aside) whose argument is anything but
``X.to_json()`` (a dict literal, a merge, a variable). ``-v`` lists each function and call counted.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path


def main(argv: list[str]) -> None:
    """Print the figures of one tree."""
    tree_root = Path(next((a for a in argv if not a.startswith("-")), "."))
    root = tree_root / "mavferry"
    lines = dicts = kin = prof = pairs = 0
    long_f: list[tuple[int, str, bool]] = []
    many_p: list[tuple[int, str, bool]] = []
    cli_json: list[str] = []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        lines += text.count("\n")
        dicts += text.count("dict[str, Any]")
        rel = str(path.relative_to(tree_root))
        in_cli = rel.startswith("mavferry/cli/")
        emitter = rel == "mavferry/cli/common.py"  # emit_json itself
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert node.end_lineno is not None
                n = node.end_lineno - node.lineno + 1
                where = f"{rel}:{node.lineno} {node.name}"
                if n > 80:
                    long_f.append((n, where, in_cli))
                a = node.args
                names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
                names = [x for x in names if x not in ("self", "cls")]
                names += [x.arg for x in (a.vararg, a.kwarg) if x is not None]
                if len(names) > 8:
                    many_p.append((len(names), where, in_cli))
                kin += "kinematics" in names
                prof += "profile" in names
            elif isinstance(node, ast.Call):
                keys = {k.arg for k in node.keywords}
                pairs += {"kinematics", "profile"} <= keys
                f = node.func
                name = f.id if isinstance(f, ast.Name) else getattr(f, "attr", "")
                if in_cli and not emitter and name in ("emit_json", "dumps_json") and node.args:
                    arg = node.args[0]
                    typed = (
                        isinstance(arg, ast.Call)
                        and isinstance(arg.func, ast.Attribute)
                        and arg.func.attr == "to_json"
                    )
                    if not typed:
                        cli_json.append(f"{rel}:{node.lineno}")
    print(f"product lines: {lines:,}")
    print(f"functions over 80 lines: {len(long_f)} (in cli/: {sum(x[2] for x in long_f)})")
    outside = sum(not x[2] for x in many_p)
    print(f"functions over 8 parameters: {len(many_p)} (outside cli/: {outside})")
    print(f"signatures with a kinematics / profile parameter: {kin} / {prof}")
    print(f"kinematics=..., profile=... calls: {pairs}")
    print(f"dict[str, Any] annotations: {dicts}")
    bench = sum("/cli/bench_" in x for x in cli_json)
    print(f"JSON built in cli/: {len(cli_json)} ({bench} in cli/bench_*.py)")
    if "-v" in argv:
        for n, where, _ in sorted(long_f, reverse=True):
            print(f"  long {n} {where}")
        for n, where, _ in sorted(many_p, reverse=True):
            print(f"  params {n} {where}")
        for where in cli_json:
            print(f"  json {where}")


if __name__ == "__main__":
    main(sys.argv[1:])
