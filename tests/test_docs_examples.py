"""Docs as tests (issue 27 item 7): every console example in README.md and docs/*.md runs,
and what it shows is what the command prints, so a doc cannot drift from the code.

The example format (CONTRIBUTING.md, "Console examples in the docs"): a fenced block whose
info string starts with ``console``; ``$ `` starts a command (a line ending in ``\\`` goes
on), the lines after it until the next ``$ `` are lines its output (stdout and stderr, as a
terminal shows them) must contain, in that order, others allowed between them. In an
expected line ``…`` stands for any text and runs of blanks match any blanks; a line ``...``
only says that lines were left out (never a ``warning:`` line: an example shows every
warning its command prints). ``$ echo $?`` checks the exit status of the command
before it (otherwise every command must exit 0). The commands of one block run in turn in
one fresh folder holding ``missions/`` (the bundled scenarios), through bash.

After ``console`` in the info string: nothing (runs in the default test run: keep those
fast), ``slow`` (runs under ``pytest -m docs_slow``), or ``norun: why`` (too long or needs
what a test cannot have, e.g. a Ray cluster; still parsed). Besides, every ``mavferry``
command line in any code block of the docs names a command that exists and only its
options (:func:`test_every_documented_flag_exists`), so a usage synopsis cannot drift either.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\S*)(.*)$")


@dataclass
class Step:
    command: str
    expected: list[str] = field(default_factory=list)
    line: int = 0


@dataclass
class Block:
    doc: Path
    line: int
    tag: str
    """"" (default run), "slow" or "norun"."""
    steps: list[Step]

    @property
    def id(self) -> str:
        return f"{self.doc.relative_to(ROOT)}:{self.line}"


def code_blocks(doc: Path) -> list[tuple[int, str, str, list[str]]]:
    """Every fenced block of ``doc``: (line of the fence, language, rest of the info
    string, the lines inside)."""
    out: list[tuple[int, str, str, list[str]]] = []
    lines = doc.read_text().splitlines()
    k = 0
    while k < len(lines):
        m = FENCE.match(lines[k])
        if m is None:
            k += 1
            continue
        start, lang, info = k + 1, m.group(1), m.group(2).strip()
        body: list[str] = []
        k += 1
        while k < len(lines) and not lines[k].startswith("```"):
            body.append(lines[k])
            k += 1
        out.append((start, lang, info, body))
        k += 1
    return out


def console_blocks() -> list[Block]:
    blocks = []
    for doc in DOCS:
        for line, lang, info, body in code_blocks(doc):
            if lang != "console":
                continue
            tag = info.split(":")[0].strip()
            assert tag in ("", "slow", "norun"), f"{doc}:{line}: console {info!r}"
            steps: list[Step] = []
            pending = ""
            for n, text in enumerate(body, start=line + 1):
                if pending:
                    pending += " " + text.strip()
                elif text.startswith("$ "):
                    pending = text[2:].strip()
                    start = n
                elif steps:
                    if text.strip() and text.strip() != "...":
                        steps[-1].expected.append(text)
                    continue
                else:
                    continue
                if pending.endswith("\\"):
                    pending = pending[:-1].rstrip()
                else:
                    steps.append(Step(pending, line=start))
                    pending = ""
            blocks.append(Block(doc, line, tag, steps))
    return blocks


BLOCKS = console_blocks()


def _pattern(expected: str) -> re.Pattern[str]:
    """An expected line as a pattern for a whole output line (both with blanks collapsed)."""
    return re.compile(".*".join(re.escape(p) for p in " ".join(expected.split()).split("…")))


def missing_lines(expected: list[str], output: str) -> list[str]:
    """The expected lines not found in ``output`` in order (each as a whole line, with
    ``…`` and blanks as in the module's docstring)."""
    lines = [" ".join(x.split()) for x in output.splitlines()]
    at, missing = 0, []
    for want in expected:
        pat = _pattern(want)
        for k in range(at, len(lines)):
            if pat.fullmatch(lines[k]):
                at = k + 1
                break
        else:
            missing.append(want)
    return missing


def hidden_warnings(expected: list[str], output: str) -> list[str]:
    """The ``warning:`` lines of ``output`` that the example does not show: an example may
    leave lines out, never a warning (the README's once hid two)."""
    shown = [_pattern(e) for e in expected]
    return [
        line
        for line in (" ".join(x.split()) for x in output.splitlines())
        if line.startswith("warning:") and not any(p.fullmatch(line) for p in shown)
    ]


def run_block(block: Block, tmp_path: Path) -> None:
    (tmp_path / "missions").symlink_to(ROOT / "missions")
    env = os.environ | {
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
        "COLUMNS": "160",
        "PYTHONIOENCODING": "utf-8",
    }
    rc = 0
    for step in block.steps:
        where = f"{block.doc.relative_to(ROOT)}:{step.line}: $ {step.command}"
        if step.command == "echo $?":
            assert step.expected == [str(rc)], f"{where}: the command before exited {rc}"
            continue
        proc = subprocess.run(
            ["bash", "-c", step.command], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, timeout=600,
        )  # fmt: skip
        output = proc.stdout
        rc = proc.returncode
        nxt = block.steps[block.steps.index(step) + 1 :]
        if not (nxt and nxt[0].command == "echo $?"):
            assert rc == 0, f"{where}: exit {rc}\n{output[-3000:]}"
        missing = missing_lines(step.expected, output)
        assert not missing, (
            f"{where}: not in the output: {missing}\n--- output ---\n{output[-6000:]}"
        )


@pytest.mark.parametrize("block", [b for b in BLOCKS if b.tag == ""], ids=lambda b: b.id)
def test_console_example(block, tmp_path):
    run_block(block, tmp_path)


@pytest.mark.docs_slow
@pytest.mark.parametrize("block", [b for b in BLOCKS if b.tag == "slow"], ids=lambda b: b.id)
def test_slow_console_example(block, tmp_path, request):
    if "docs_slow" not in (request.config.getoption("-m") or ""):
        pytest.skip("a slow docs example: pytest -m docs_slow tests/test_docs_examples.py")
    run_block(block, tmp_path)


def test_examples_exist_and_parse():
    """The format holds: the README's main job is an example of the default run, every
    console block has commands, and a few run by default."""
    assert all(b.steps for b in BLOCKS if b.tag != "norun"), [b.id for b in BLOCKS if not b.steps]
    by_id = {b.id: b for b in BLOCKS}
    readme = [b for b in by_id.values() if b.doc.name == "README.md"]
    assert any(s.command == "mavferry run" for b in readme for s in b.steps)
    assert len([b for b in BLOCKS if b.tag == ""]) >= 3


def test_matching_rules():
    out = "network1: td0 route\n│ td0     │   A,B │  96.20 │\nreport: x.md  (5.4 s)\n"
    assert missing_lines(["│ td0 │ A,B │ 96.20 │", "report: x.md (…)"], out) == []
    assert missing_lines(["report: x.md (…)", "│ td0 │ A,B │ 96.20 │"], out) != []  # order
    assert missing_lines(["│ td0 │ A,B │ 96.21 │"], out) == ["│ td0 │ A,B │ 96.21 │"]
    assert missing_lines(["td0"], out) == ["td0"]  # a whole line, not a piece of one
    warned = "warning: the speed is capped\nverdict: PASS\n"
    assert hidden_warnings(["verdict: PASS"], warned) == ["warning: the speed is capped"]
    assert hidden_warnings(["warning: the speed …", "verdict: PASS"], warned) == []


def _commands_in_docs() -> list[tuple[str, list[str]]]:
    """Every ``mavferry ...`` command line in any code block of the docs (continuations
    joined), as (where, its words)."""
    found = []
    for doc in DOCS:
        for line, _lang, _info, body in code_blocks(doc):
            text = "\n".join(body).replace("\\\n", " ")
            for n, raw in enumerate(text.splitlines(), start=line + 1):
                cmd = raw.strip().removeprefix("$ ").split("#")[0].strip()
                if not cmd.startswith("mavferry ") or "|" in cmd.replace("\\|", ""):
                    continue
                try:
                    words = shlex.split(cmd.replace("|", " "))
                except ValueError:
                    continue
                found.append((f"{doc.relative_to(ROOT)}:{n}", words[1:]))
    return found


def test_every_documented_flag_exists():
    """A synopsis such as ``mavferry simulate ... --hours H`` cannot outlive ``--hours``."""
    from typer.main import get_command

    import mavferry.cli  # noqa: F401  (registers the commands)
    from mavferry.cli.common import app

    root = get_command(app)
    bad = []
    commands = _commands_in_docs()
    assert len(commands) > 30
    for where, words in commands:
        cmd, k = root, 0
        while k < len(words) and hasattr(cmd, "commands") and words[k] in cmd.commands:
            cmd, k = cmd.commands[words[k]], k + 1
        if hasattr(cmd, "commands"):
            if k < len(words) and not words[k].startswith("-"):
                bad.append(f"{where}: no command {' '.join(words[: k + 1])!r}")
            continue
        known = {o for p in cmd.params if not getattr(p, "hidden", False)
                 for o in (*p.opts, *p.secondary_opts)}  # fmt: skip
        for w in words[k:]:
            for flag in w.strip("[]").split("=")[0].split("/"):
                if flag.startswith("--") and flag not in known | {"--help"}:
                    bad.append(f"{where}: {' '.join(words[:k])} has no {flag}")
    assert bad == []
