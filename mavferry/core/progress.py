"""Progress on stderr: a tqdm bar on a terminal, one line per stage otherwise.

A log file, CI or ``nohup`` used to get every frame of every bar (``td0 network1: 12%|█▏
…`` hundreds of times); off a terminal a stage now says once, when it ends, what it did
(``td0 network1: 100/100 ep in 2.3 s (eps=0.019, ret=-4.306e+05)``). This module is the
only one that imports tqdm.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


def on_terminal(stream: TextIO | None = None) -> bool:
    """Whether ``stream`` (default stderr) is a terminal, where a bar redraws in place."""
    s = sys.stderr if stream is None else stream
    try:
        return bool(s.isatty())
    except (AttributeError, ValueError):  # a closed or unusual stream
        return False


class StageLine:
    """The bar's interface (``total``, ``n``, ``update``, ``set_postfix``,
    ``set_postfix_str``, ``refresh``, ``close``) writing one line when the stage ends."""

    def __init__(self, *, desc: str, unit: str, total: float | None, initial: int,
                 file: TextIO) -> None:  # fmt: skip
        self.desc, self.unit, self.total, self.n, self.file = desc, unit, total, initial, file
        self.postfix = ""
        self.t0 = self.t_last = time.monotonic()
        self.closed = False

    def update(self, k: float = 1) -> None:
        self.n += int(k)
        self.t_last = time.monotonic()  # the stage ends at its last step, not at close

    def set_postfix(self, refresh: bool = False, **kw: Any) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in kw.items())

    def set_postfix_str(self, s: str, refresh: bool = False) -> None:
        self.postfix = s

    def refresh(self) -> None:
        """Nothing to redraw off a terminal."""

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.n == 0:
            return
        of = f"/{self.total:g}" if self.total else ""
        extra = f" ({self.postfix})" if self.postfix else ""
        self.file.write(
            f"{self.desc}: {self.n}{of} {self.unit} in {self.t_last - self.t0:.1f} s{extra}\n"
        )
        self.file.flush()


def progress_bar(*, desc: str, unit: str, total: float | None = None, initial: int = 0,
                 enabled: bool = True, leave: bool = True, **tqdm_kw: Any) -> Any:  # fmt: skip
    """A tqdm bar on stderr when it is a terminal, else a :class:`StageLine`; with
    ``enabled`` false, a bar that prints nothing."""
    if enabled and not on_terminal():
        return StageLine(desc=desc, unit=unit, total=total, initial=initial, file=sys.stderr)
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit=unit, file=sys.stderr,
                disable=not enabled, leave=leave, **tqdm_kw)  # fmt: skip


def progress_write(msg: str) -> None:
    """A line on stderr that does not break a bar being drawn (``tqdm.write``)."""
    if on_terminal():
        from tqdm import tqdm

        tqdm.write(msg, file=sys.stderr)
    else:
        print(msg, file=sys.stderr, flush=True)
