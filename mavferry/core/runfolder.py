"""One run at a time in an output folder, and a run that is safe to interrupt (issue 25
item 6, issue 27 item 1).

``mavferry run`` writes some fifty files into its folder over minutes. Two runs into
one folder used to interleave their files (``report.json`` of one, ``metrics.json`` of
the other), and a Ctrl-C left a half-written folder that a plain rerun refused.

:func:`claim_run_folder` takes the folder *first*, atomically, and holds it for the
whole run:

- the claim is a lock file ``.mavferry-run.lock`` in the folder, made visible with
  ``link(2)`` (atomic: it fails when the file exists) only once it is ``flock``-ed, and
  held with ``flock(2)`` until the run ends. The kernel drops a ``flock`` when its process
  dies (Ctrl-C, ``kill -9``, a crash), so a lock file nobody holds is the mark of a run
  that did not finish, and one somebody holds is a run in progress: a second run is
  refused in one line ("another mavferry run is writing ...");
- a run that ends (its report written, or a refusal or failure it reported: any
  :class:`~mavferry.core.errors.MavferryError`) removes the lock file: the folder is
  complete, and a new run into it needs ``--force`` for the files it would replace;
- a run stopped otherwise (KeyboardInterrupt, a crash) leaves the lock file: the folder
  is *incomplete*, and the next run replaces its files without ``--force``
  (:attr:`RunFolder.incomplete`); symbolic links are still refused.

Files are written in place (not built aside and renamed) because an output folder may
hold the user's own files, which a whole-folder rename would drop.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import secrets
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mavferry.core.errors import MavferryError
from mavferry.core.io import check_new_file

#: The lock file a run holds in its folder (left behind by a run that did not finish).
LOCK_NAME = ".mavferry-run.lock"


@dataclass(frozen=True)
class RunFolder:
    """A folder taken for one run."""

    path: Path
    incomplete: bool
    """An earlier run into it did not finish: its files may be replaced without ``--force``."""


@contextlib.contextmanager
def claim_run_folder(path: Path, files: Iterable[str], *, force: bool) -> Iterator[RunFolder]:
    """Take ``path`` (made if missing) for one run writing ``files`` (module docstring).

    MavferryError (exit 2) when another run holds it, or when one of ``files`` exists
    in a complete folder without ``force`` (or is a symbolic link, unless ``force``).
    On leaving: the folder is marked complete unless the block was left by an exception
    other than MavferryError (and removed again when this call made it and it is empty).
    """
    made = not path.exists()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MavferryError(f"{path}: cannot make the output folder: {exc.strerror}") from None
    lock = path / LOCK_NAME
    fd, leftover = _take(lock, path)
    complete = False
    try:
        for name in files:
            target = path / name
            if leftover and not force and target.is_symlink():
                check_new_file(target, False)  # the symlink refusal, whatever the folder
            elif not leftover and not force and target.exists() and not target.is_symlink():
                raise MavferryError(
                    f"{target}: already exists (an earlier complete run in this folder, or a "
                    "file of yours): use --force to overwrite, or --out DIR for a new folder"
                )
            elif not leftover:
                check_new_file(target, force)
        yield RunFolder(path, leftover)
        complete = True
    except MavferryError:
        complete = True  # an outcome the run reported: the folder says what happened
        raise
    finally:
        if complete:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(lock)
            if made:  # a run refused before it wrote anything leaves no empty folder
                with contextlib.suppress(OSError):
                    path.rmdir()
        os.close(fd)  # drops the flock; a lock file left behind marks the folder incomplete


def _take(lock: Path, folder: Path) -> tuple[int, bool]:
    """(fd holding the flock on ``lock``, whether the lock file was a leftover)."""
    for _ in range(20):  # a lock file removed between our open and flock: look again
        tmp = lock.with_name(f"{lock.name}.{os.getpid()}.{secrets.token_hex(4)}")
        fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_RDWR | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            os.write(fd, f"pid {os.getpid()}\n".encode())
            try:
                os.link(tmp, lock)  # atomic: fails if a lock file is there
            except FileExistsError:
                os.close(fd)
            else:
                return fd, False
        finally:
            os.unlink(tmp)
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CLOEXEC | os.O_NOFOLLOW)
        except FileNotFoundError:
            continue
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise MavferryError(f"{lock}: is a symbolic link; refusing to use it") from None
            raise
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise MavferryError(
                f"{folder}: another mavferry run is writing this folder now ({holder}; "
                f"{LOCK_NAME}): wait for it, or use another --out"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock, follow_symlinks=False).st_ino
        except FileNotFoundError:
            same = False
        if same:  # a lock file nobody holds: a run that did not finish
            os.ftruncate(fd, 0)
            os.write(fd, f"pid {os.getpid()}\n".encode())
            return fd, True
        os.close(fd)
    raise MavferryError(f"{lock}: could not take the run folder (the lock file keeps changing)")


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    except OSError:
        text = ""
    return text or "pid unknown"


__all__ = ["LOCK_NAME", "RunFolder", "claim_run_folder"]
