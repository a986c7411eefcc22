"""The ``mavferry`` command line. Each command group lives in its own module."""

from __future__ import annotations

import sys

from mavferry.cli import (  # noqa: F401  (register commands)
    bench,
    bench_learners,
    bench_link,
    link,
    mission,
    plan,
    run,
    sweep,
    train,
    validate,
)
from mavferry.cli.common import app, err_console
from mavferry.core.errors import MavferryError


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: run the app, turn MavferryError into one line + exit code.

    Usage errors are Typer's own (a message and exit status 2).
    """
    try:
        app(args=argv, prog_name="mavferry")
    except MavferryError as exc:
        err_console.print(f"mavferry: error: {exc}", markup=False, highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        err_console.print("mavferry: interrupted", markup=False)
        sys.exit(130)
