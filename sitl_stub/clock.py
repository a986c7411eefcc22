"""The simulated clock: simulated seconds since boot, driven by the wall clock.

``speedup > 0`` runs simulated time at ``speedup`` simulated seconds per wall
second. ``speedup == 0`` means "as fast as possible": while the vehicle has
something to do, every tick advances simulated time by a fixed ``chunk_s``
(the main loop still polls the link between chunks, so the stub keeps
answering); while it is idle (disarmed, holding) time runs at real time, so
timeouts and pre-arm delays keep their meaning.
"""

from __future__ import annotations


class SimClock:
    """Simulated time in seconds since boot.

    ``tick(wall_s, busy)`` moves the clock and returns the new simulated time;
    it never runs backwards, whatever the wall clock does.
    """

    def __init__(self, speedup: float, wall_s: float, *, chunk_s: float = 1.0) -> None:
        if speedup < 0:
            raise ValueError("speedup must be >= 0")
        self.speedup = speedup
        self.chunk_s = chunk_s
        self._sim_s = 0.0
        self._last_wall_s = wall_s

    @property
    def now(self) -> float:
        """Simulated seconds since boot, as of the last tick."""
        return self._sim_s

    @property
    def as_fast_as_possible(self) -> bool:
        """True for ``speedup == 0``."""
        return self.speedup == 0

    def tick(self, wall_s: float, busy: bool) -> float:
        """Advance to wall time ``wall_s``; ``busy`` says the vehicle is doing something."""
        elapsed = max(0.0, wall_s - self._last_wall_s)
        self._last_wall_s = wall_s
        if self.speedup > 0:
            self._sim_s += elapsed * self.speedup
        elif busy:
            self._sim_s += self.chunk_s
        else:
            self._sim_s += elapsed
        return self._sim_s
