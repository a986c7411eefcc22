"""``--loss-pct``: a seeded lossy link inside the stub, each way, so that tests, benches and
users reproduce a lossy radio without a proxy.

Every datagram the stub receives and every message it sends is dropped with probability
``pct / 100``, from two independent :class:`random.Random` streams seeded with ``seed``
(receive) and ``seed + 1`` (send), so a run is repeatable for a given message order.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any


class Loss:
    """Drop decisions for one direction."""

    def __init__(self, pct: float, seed: int) -> None:
        if not 0.0 <= pct <= 100.0:
            raise ValueError(f"loss {pct!r} % is not within 0..100")
        self.p = pct / 100.0
        self.rng = random.Random(seed)
        self.dropped = 0
        self.passed = 0

    def keep(self) -> bool:
        """True when this message gets through."""
        if self.p > 0.0 and self.rng.random() < self.p:
            self.dropped += 1
            return False
        self.passed += 1
        return True


def lossy(conn: Any, pct: float, seed: int) -> tuple[Loss, Loss]:
    """Make ``conn`` (a pymavlink connection with our ``conn.mav``) drop ``pct`` % each way.

    Receive: its ``recv()`` loses what it read (on UDP one datagram, i.e. one message, which
    is what both pymavlink's parser and the stub's per-datagram reader, ``sitl_stub.datagrams``,
    read through); send: its ``mav.send`` sends nothing."""
    rx, tx = Loss(pct, seed), Loss(pct, seed + 1)
    recv: Callable[..., Any] = conn.recv
    send: Callable[..., Any] = conn.mav.send

    def recv_lossy(*args: Any, **kwargs: Any) -> Any:
        data = recv(*args, **kwargs)
        if data and not rx.keep():
            return b""
        return data

    def send_lossy(m: Any, *args: Any, **kwargs: Any) -> None:
        if tx.keep():
            send(m, *args, **kwargs)

    conn.recv = recv_lossy
    conn.mav.send = send_lossy
    return rx, tx


__all__ = ["Loss", "lossy"]
