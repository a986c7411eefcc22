"""Routes: cyclic node sequences, their validation, rotation and cycle finding.

A route is flown forever in its order and wraps around: ``A,B,C,D,C,B`` means
A→B→C→D→C→B→A→… Repeats are allowed (a node may be visited several times per
lap) but never twice in a row, and every node must appear at least once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

from mavferry.core.errors import MavferryError
from mavferry.core.scenario import Scenario


class RouteError(MavferryError):
    """A route that names unknown nodes, misses a node or repeats one consecutively."""


@dataclass(frozen=True)
class Route:
    """A cyclic sequence of node ids, e.g. ``Route(("A", "B", "C", "D", "C", "B"))``."""

    nodes: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.nodes) < 2:
            raise RouteError(f"route {','.join(self.nodes)!r} needs at least 2 visits")
        for k, node in enumerate(self.nodes):
            nxt = self.nodes[(k + 1) % len(self.nodes)]
            if node == nxt:
                pos = f"positions {k} and {(k + 1) % len(self.nodes)}"
                raise RouteError(f"route {self}: node {node!r} is visited twice in a row ({pos})")

    def __str__(self) -> str:
        return ",".join(self.nodes)

    def __len__(self) -> int:
        return len(self.nodes)

    @classmethod
    def parse(cls, text: str) -> Route:
        """Parse ``"A,B,C"`` (spaces around ids are ignored)."""
        ids = tuple(part.strip() for part in text.split(","))
        if any(not part for part in ids):
            raise RouteError(f"route {text!r} has an empty node id")
        return cls(ids)

    @classmethod
    def from_indices(cls, scenario: Scenario, indices: Iterable[int]) -> Route:
        """The route visiting ``scenario.nodes[i]`` for each index in order."""
        return cls(tuple(scenario.nodes[int(i)].id for i in indices))

    def indices(self, scenario: Scenario) -> list[int]:
        """Node indices in scenario order (RouteError for an unknown id)."""
        ids = scenario.ids
        out = []
        for node in self.nodes:
            if node not in ids:
                raise RouteError(
                    f"route {self}: unknown node {node!r} (scenario {scenario.name!r} has "
                    f"{', '.join(ids)})"
                )
            out.append(ids.index(node))
        return out

    def validate(self, scenario: Scenario) -> list[int]:
        """Check the route against a scenario; return its node indices."""
        idx = self.indices(scenario)
        missing = [node.id for node in scenario.nodes if node.id not in self.nodes]
        if missing:
            raise RouteError(f"route {self}: never visits {', '.join(missing)}")
        return idx

    def canonical(self) -> Route:
        """The rotation that is lexicographically smallest (direction is kept: AD depends on it)."""
        m = len(self.nodes)
        best = min(range(m), key=lambda k: self.nodes[k:] + self.nodes[:k])
        return Route(self.nodes[best:] + self.nodes[:best])

    def rotated(self, start: int) -> Route:
        """The same cycle starting at position ``start``."""
        k = start % len(self.nodes)
        return Route(self.nodes[k:] + self.nodes[:k])

    def reversed(self) -> Route:
        """The same cycle flown the other way."""
        return Route(tuple(reversed(self.nodes)))

    def length_m(self, scenario: Scenario) -> float:
        """Length of one lap in metres."""
        idx = self.indices(scenario)
        d = scenario.distance_m
        return float(sum(d[idx[k], idx[(k + 1) % len(idx)]] for k in range(len(idx))))

    def lap_time_s(self, scenario: Scenario) -> float:
        """Duration of one lap in seconds (flight at cruise speed plus hovers)."""
        idx = self.indices(scenario)
        t = scenario.leg_time_s
        return float(sum(t[idx[k], idx[(k + 1) % len(idx)]] for k in range(len(idx))))


def find_period(seq: Sequence[int], *, min_repeats: int = 3) -> list[int] | None:
    """The shortest cycle that repeats at the end of ``seq``.

    Returns the last ``p`` elements for the smallest period ``p`` such that the
    tail of ``seq`` of length ``p * min_repeats`` is ``p``-periodic, and the
    cycle has no consecutive repeat when wrapped; None when no such period exists.
    """
    n = len(seq)
    for p in range(2, n // min_repeats + 1):
        tail = seq[n - p * min_repeats :]
        if all(tail[k] == tail[k + p] for k in range(len(tail) - p)):
            cycle = list(seq[n - p :])
            if all(cycle[k] != cycle[(k + 1) % p] for k in range(p)):
                return cycle
    return None


#: Up to this many nodes :func:`best_window` scores every window of ``seq``; above, only the
#: windows from :data:`BEST_WINDOW_STARTS` evenly spaced starts (issue 28: every window of a
#: 200-node rollout is O(len · 4N) AD evaluations, past 4 min in a 200-node extraction).
BEST_WINDOW_ALL_MAX_NODES = 60
BEST_WINDOW_STARTS = 64


def best_window(
    seq: Sequence[int],
    n_nodes: int,
    score: Callable[[list[int]], float],
    *,
    max_len: int | None = None,
) -> list[int] | None:
    """Best-scoring (lowest) cycle cut out of ``seq``: windows that visit every node.

    A window ``seq[a:b]`` is a candidate when it covers all ``n_nodes`` and its
    wrap-around (last → first) is not a repeat. Used when a policy never settles.
    Above :data:`BEST_WINDOW_ALL_MAX_NODES` nodes the starts ``a`` are
    :data:`BEST_WINDOW_STARTS` evenly spaced ones, and from each only the shortest covering
    window and those that end where the sequence comes back to ``seq[a]`` (a lap the
    policy flew, closed as it flies it) are scored.
    """
    best: tuple[float, list[int]] | None = None
    max_len = max_len or 4 * n_nodes
    seen: set[tuple[int, ...]] = set()
    for a, b in _windows(seq, n_nodes, max_len):
        win = list(seq[a:b])
        if win[0] == win[-1] or len(set(win)) < n_nodes:
            continue
        if any(win[k] == win[k + 1] for k in range(len(win) - 1)):
            continue
        key = tuple(win)
        if key in seen:
            continue
        seen.add(key)
        s = score(win)
        if best is None or s < best[0]:
            best = (s, win)
    return None if best is None else best[1]


def _windows(seq: Sequence[int], n_nodes: int, max_len: int) -> Iterator[tuple[int, int]]:
    """The (a, b) windows :func:`best_window` considers, in its order."""
    if n_nodes <= BEST_WINDOW_ALL_MAX_NODES:
        for a in range(len(seq)):
            for b in range(a + n_nodes, min(len(seq), a + max_len) + 1):
                yield a, b
        return
    if not seq:
        return
    starts = sorted({round(k * (len(seq) - 1) / max(BEST_WINDOW_STARTS - 1, 1))
                     for k in range(BEST_WINDOW_STARTS)})  # fmt: skip
    for a in starts:
        covered: set[int] = set()
        shortest = None
        for b in range(a, min(len(seq), a + max_len)):
            covered.add(seq[b])
            if shortest is None and len(covered) >= n_nodes:
                shortest = b + 1
                yield a, shortest
            if (
                shortest is not None
                and b + 1 < len(seq)
                and seq[b + 1] == seq[a]
                and b + 1 > shortest
            ):
                yield a, b + 1
