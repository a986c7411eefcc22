"""Shared CLI plumbing: the Typer apps, clean errors, JSON and table output.

Every command module registers itself on :data:`app` (or :data:`bench_app` for
``mavferry bench ...``) and is imported by :mod:`mavferry.cli`. Commands raise
:class:`~mavferry.core.errors.MavferryError` for bad input; :func:`mavferry.cli.main`
prints it as one line on stderr and exits with its code (2 for bad input).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import Any

import typer
from rich.console import Console
from rich.status import Status
from rich.table import Table
from rich.text import Text

from mavferry.core.io import dumps_json

app = typer.Typer(
    name="mavferry",
    help="Mission planner for UAV message ferries: learn a route, compile a MAVLink "
    "mission, prove its delay in SITL.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts are literal: "[vehicle]" is a TOML table, not markup
)
bench_app = typer.Typer(
    help="Benchmarks that print what they measure (figures in docs/ come from these).",
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(bench_app, name="bench")

#: Human output goes to stderr when --json owns stdout.
#: Tables are not wrapped at 80 columns when output goes to a file or a pipe.
#: Every string printed is literal (``markup=False, emoji=False``): mavferry prints user text
#: (node ids, scenario and file names, log lines naming ``[vehicle]`` keys), and rich markup
#: in it would crash (``[/]`` → MarkupError) or hide things (``[white on white]B[/]``). This
#: is the one place that says so: tables' titles and cells, ``print`` and :func:`status`
#: all render through these two consoles; styling is passed as ``style=``, never as markup.
console = Console(width=None if sys.stdout.isatty() else 160, markup=False, emoji=False)
err_console = Console(
    stderr=True, width=None if sys.stderr.isatty() else 160, markup=False, emoji=False
)


def out_console(as_json: bool) -> Console:
    """The console for tables and progress: stderr under ``--json``, else stdout."""
    return err_console if as_json else console


def status(text: str, con: Console | None = None) -> Status:
    """A spinner on ``con`` (stderr by default) showing ``text`` literally (rich's spinner
    would parse a string as markup whatever the console says)."""
    return (con or err_console).status(Text(text))


def emit_json(obj: dict[str, Any]) -> None:
    """Print one JSON object on stdout."""
    sys.stdout.write(dumps_json(obj, indent=2) + "\n")
    sys.stdout.flush()


def emitted(res: Any, as_json: bool) -> bool:
    """Under ``--json``, print ``res.to_json()`` as the command's one JSON object; whether it did."""
    if as_json:
        emit_json(res.to_json())
    return as_json


def say(con: Console, *lines: str | None) -> None:
    """Print each line that is not None as it is (no highlighting, never cut: notes name
    ``[vehicle]`` keys and file names)."""
    for line in lines:
        if line is not None:
            con.print(line, highlight=False, soft_wrap=True)


def note(line: str) -> None:
    """A note or warning of a job, on stderr, literally (the ``note`` callback of jobs)."""
    say(err_console, line)


def table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> Table:
    """A rich table with right-aligned numeric columns."""
    t = Table(title=title, title_justify="left", min_width=min(len(title), 160))
    for k, col in enumerate(columns):
        t.add_column(col, justify="left" if k == 0 else "right")
    for row in rows:
        t.add_row(*[fmt(v) for v in row])
    return t


def fmt(value: Any) -> str:
    """Format a cell: floats to 2 decimals, None as '-'."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return "inf" if math.isinf(value) else f"{value:.2f}"
    return str(value)
