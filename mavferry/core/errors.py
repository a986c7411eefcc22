"""The one exception type the CLI turns into a clean one-line error (exit 2)."""

from __future__ import annotations

from pathlib import Path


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


def read_user_text(path: str | Path, what: str, error: type[MavferryError] = MavferryError) -> str:
    """The UTF-8 text of a file the user named; ``error`` with one clean line otherwise.

    ``what`` names the kind of file in the messages ("scenario", "mission", ...):
    ``x.toml: no such scenario file``, ``x: is a directory, not a scenario file``,
    ``x: cannot read: Permission denied``, ``x: not UTF-8 text (byte 12)``.
    """
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: no such {what} file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a directory, not a {what} file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start})") from None
