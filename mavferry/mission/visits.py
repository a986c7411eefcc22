"""Planned visits: when each node is reached and its hold ends, lap by lap.

This is the timeline ``validate`` compares a flight against. It is derived from
the mission items by :func:`mavferry.mission.interpret.timeline` (so it follows
the DO_JUMP exactly as the vehicle will), in seconds from the start of the
take-off; a visit *completes* at the end of its hold, when messages are exchanged
(the convention of :mod:`mavferry.dtn.metrics`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from mavferry.core import geo
from mavferry.core.scenario import Scenario
from mavferry.dtn.timelines import Visit
from mavferry.mission.interpret import timeline
from mavferry.mission.items import Mission, mavlink
from mavferry.timing.flight import FlightModel

#: A waypoint this close to a node (m) is a visit of it when reading a mission file.
NODE_MATCH_M = 1.0


@dataclass(frozen=True)
class PlannedVisit:
    """One planned visit of a cycle waypoint (seconds from the start of the take-off)."""

    lap: int
    """1-based lap number."""
    seq: int
    node_id: str
    reached_s: float
    """Arrival at the waypoint."""
    done_s: float
    """End of the hold: the instant the messages are exchanged."""


def label_nodes(mission: Mission, scenario: Scenario, *, tol_m: float = NODE_MATCH_M) -> Mission:
    """The mission with ``node_id`` set on each NAV_WAYPOINT within ``tol_m`` of a node.

    Files other than GeoJSON/KML do not carry node ids; this puts them back for a
    mission read from a file. Items that already have one keep it.
    """
    out = []
    for seq, it in enumerate(mission.items):
        if seq > 0 and it.node_id is None and it.command == mavlink.MAV_CMD_NAV_WAYPOINT:
            d = [
                geo.distance_m(it.lat_deg, it.lon_deg, n.lat_deg, n.lon_deg) for n in scenario.nodes
            ]
            k = min(range(len(d)), key=d.__getitem__)
            if d[k] <= tol_m:
                it = replace(it, node_id=scenario.nodes[k].id)
        out.append(it)
    return Mission(tuple(out))


def planned_visits_for(
    mission: Mission,
    scenario: Scenario,
    *,
    tol_m: float = NODE_MATCH_M,
    flight: FlightModel | None = None,
    max_items: int = 1_000_000,
) -> list[PlannedVisit]:
    """Planned visits of any mission (one read from a file, say) flown in ``scenario``.

    Waypoints within ``tol_m`` of a node count as visits of it (:func:`label_nodes`);
    a lap starts at each pass over the first such waypoint flown. Speed starts at
    the scenario's and follows DO_CHANGE_SPEED. Times follow ``flight`` (default:
    constant). For a compiled mission of the same flight model this equals :func:`planned_visits`. At most
    ``max_items`` executed items are planned (a repeat-forever DO_JUMP is cut there).
    """
    labelled = label_nodes(mission, scenario, tol_m=tol_m)
    out: list[PlannedVisit] = []
    first: int | None = None
    lap = 0
    tl = timeline(
        labelled,
        speed_m_s=scenario.uav.speed_m_s,
        flight=flight,
        max_items=max_items,
    )
    for ev in tl.events:
        node = labelled.items[ev.seq].node_id
        if node is None or ev.command != mavlink.MAV_CMD_NAV_WAYPOINT:
            continue
        if first is None:
            first = ev.seq
        if ev.seq == first:
            lap += 1
        out.append(PlannedVisit(lap, ev.seq, node, ev.reached_s, ev.done_s))
    return out


def as_timeline(visits: list[PlannedVisit], scenario: Scenario) -> list[Visit]:
    """The visits as :class:`mavferry.dtn.timelines.Visit` (node index, hold-end time) for replay."""
    return [Visit(scenario.index(v.node_id), v.done_s) for v in visits]


__all__ = [
    "NODE_MATCH_M",
    "PlannedVisit",
    "as_timeline",
    "label_nodes",
    "planned_visits_for",
]
