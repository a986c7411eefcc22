"""The one exception type the CLI turns into a clean one-line error (exit 2)."""

from __future__ import annotations


class MavferryError(Exception):
    """Bad user input: a file, a field or a flag. ``str(err)`` is the whole message.

    The CLI prints it on one line to stderr and exits with ``exit_code``
    (2 for bad input, 1 for a failed operation such as an unreachable autopilot).
    """

    exit_code: int = 2

    def __init__(self, message: str, *, exit_code: int | None = None) -> None:
        super().__init__(message)
        if exit_code is not None:
            self.exit_code = exit_code
