"""The ``mavferry`` command line. Each command group lives in its own module."""

from __future__ import annotations

import sys

try:  # recent Typer carries its own click
    from typer._click.exceptions import ClickException
except ImportError:  # pragma: no cover (Typer on the click package)
    from click.exceptions import ClickException  # type: ignore[assignment]

from typer import Abort

from mavferry.cli import (  # noqa: F401  (register commands)
    bench,
    bench_adaptive,
    bench_airspace,
    bench_energy,
    bench_fleet,
    bench_learners,
    bench_link,
    bench_sb3,
    bench_scale,
    check,
    fly,
    link,
    mission,
    plan,
    run,
    scenarios,
    simulate,
    sweep,
    train,
    validate,
)
from mavferry.cli.common import app, err_console, say
from mavferry.core.errors import MavferryError


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: run the app; every error is one line on stderr.

    A :class:`MavferryError` exits with its code (2 bad input, 1 failed operation); a usage
    error Typer finds (an unknown flag, a value out of range or not among the choices, a
    missing argument) is printed in the same style, naming the command, and exits 2.
    """
    try:
        code = app(args=argv, prog_name="mavferry", standalone_mode=False)
    except MavferryError as exc:
        say(err_console, f"mavferry: error: {exc}")
        sys.exit(exc.exit_code)
    except ClickException as exc:
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError":  # a bare group: its help, as Typer does
            err_console.print(exc.format_message(), markup=False, highlight=False)
            sys.exit(2)
        path = ctx.command_path if ctx is not None else "mavferry"
        sub = path.removeprefix("mavferry").strip()
        where = f"{sub}: " if sub else ""
        hint = f"{exc.format_message().rstrip('.')} (see `{path} --help`)"
        say(err_console, f"mavferry: error: {where}{hint}")
        sys.exit(exc.exit_code)
    except (KeyboardInterrupt, Abort):
        _interrupted()
    if code == 130:  # Typer turns a KeyboardInterrupt into Exit(130), silently
        _interrupted()
    sys.exit(code if isinstance(code, int) else 0)


def _interrupted() -> None:
    err_console.print("mavferry: interrupted", markup=False)
    sys.exit(130)
