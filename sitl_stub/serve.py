"""The stub's socket loop: poll the link, feed the autopilot, move the clocks, watch the watchdogs."""

from __future__ import annotations

import os
import select
import sys
import time
from collections.abc import Callable
from typing import Any

from sitl_stub.autopilot import Autopilot
from sitl_stub.datagrams import reader_for


def serve(
    conn: Any,
    autopilot: Autopilot,
    *,
    idle_exit_s: float = 0.0,
    parent_pid: int = 0,
    log: Callable[[str], None] = lambda s: print(s, file=sys.stderr),
) -> str:
    """Run the endpoint on a pymavlink connection until a watchdog fires; return why.

    ``idle_exit_s`` > 0: exit after that many wall seconds without any message
    from a ground station. ``parent_pid`` > 0: exit when that process is gone.
    Nothing a peer sends can end the loop: every error parsing or handling a message is
    logged (the first 20) and survived. An exception of the flight model
    (``autopilot.step``) is a bug of the stub and propagates: the flight is void.
    """
    fd = getattr(conn, "fd", None)
    link = reader_for(conn)  # UDP: each datagram parsed on its own (sitl_stub.datagrams)
    errors = 0
    next_parent_check = 0.0
    while True:
        wall = time.monotonic()
        for _ in range(500):  # drain what is queued, but keep flying
            try:
                m = link.recv_msg()
            except Exception as exc:  # garbage the parser did not like
                errors += 1
                if errors <= 20:
                    log(f"sitl-stub: dropped bad input: {exc!r}")
                continue
            if m is None:
                break
            try:
                autopilot.handle(m, wall)
            except Exception as exc:  # never die on a hostile message
                errors += 1
                if errors <= 20:
                    log(f"sitl-stub: ignored {m.get_type()}: {exc!r}")
        # not guarded: an exception of the flight model is a stub bug, and it ends the flight
        # (``__main__`` prints its traceback, exits 1 and LocalStub shows it to the user)
        autopilot.step(time.monotonic())
        wall = time.monotonic()
        if idle_exit_s > 0 and wall - autopilot.last_gcs_wall > idle_exit_s:
            return f"no ground station for {idle_exit_s:g} s"
        if parent_pid > 0 and wall >= next_parent_check:
            next_parent_check = wall + 0.5
            try:
                os.kill(parent_pid, 0)
            except ProcessLookupError:
                return f"parent process {parent_pid} is gone"
            except PermissionError:
                pass
        busy = autopilot.clock.as_fast_as_possible and autopilot.vehicle.busy
        wait = 0.0 if busy else 0.01
        if fd is not None:
            try:
                select.select([fd], [], [], wait)
            except (OSError, ValueError):
                time.sleep(wait)
        elif wait:
            time.sleep(wait)


__all__ = ["serve"]
