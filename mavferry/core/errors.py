"""The one exception type the CLI turns into a clean one-line error (exit 2)."""

from __future__ import annotations

import os
import stat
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


def read_user_text(
    path: str | Path,
    what: str,
    error: type[MavferryError] = MavferryError,
    *,
    max_bytes: int = 64 << 20,
) -> str:
    """The UTF-8 text of a file the user named; ``error`` with one clean line otherwise.

    ``what`` names the kind of file in the messages ("scenario", "mission", ...):
    ``x.toml: no such scenario file``, ``x: is a directory, not a scenario file``,
    ``x: cannot read: Permission denied``, ``x: not UTF-8 text (byte 12)``. Only a
    regular file is read (a FIFO or ``/dev/zero`` is refused before any read, so it
    can neither block nor fill memory), and at most ``max_bytes`` of it; a leading byte-order mark is dropped.
    """
    try:
        # O_NONBLOCK: opening a FIFO with no writer must not wait for one
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise error(f"{path}: no such {what} file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a directory, not a {what} file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise error(f"{path}: is a directory, not a {what} file")
        if not stat.S_ISREG(st.st_mode):
            raise error(
                f"{path}: is not a regular file (a device, FIFO or socket), not a {what} file"
            )
        if st.st_size > max_bytes:
            raise error(
                f"{path}: is {st.st_size:,} bytes; a {what} file may have at most {max_bytes:,}"
            )
        with os.fdopen(fd, "rb", closefd=False) as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(raw) > max_bytes:  # grew while we read it
        raise error(f"{path}: is more than {max_bytes:,} bytes, the most a {what} file may have")
    try:  # a leading byte-order mark (Windows editors write one) is not part of the text
        return raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start})") from None
