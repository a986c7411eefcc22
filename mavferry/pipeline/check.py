"""``mavferry check``: what validate checks before it flies, without flying (issue 24).

A mission file is checked against a scenario the way ``validate`` checks it before the
upload (:mod:`mavferry.mission.checks`): every waypoint is a node (or, around no-fly zones,
a turn point), speeds and holds are in range, the first lap visits every node, and no leg
the mission flies crosses a zone within its margin or leaves the operating area (one line
per crossing). Nothing is sent anywhere; it takes milliseconds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from mavferry.core.scenario import Scenario
from mavferry.mission.checks import MAX_PLANNED_ITEMS, check_airspace, check_flyable, check_lap
from mavferry.mission.fence import scenario_fence
from mavferry.mission.items import Mission, mavlink
from mavferry.mission.visits import planned_visits_for
from mavferry.pipeline.validate import NODE_RADIUS_M, check_mission


@dataclass(frozen=True)
class CheckResult:
    """What a checked mission flies (it passed every check, or :func:`check_file` raised)."""

    mission: str
    scenario: str
    items: int
    route: tuple[str, ...]
    laps: int
    turn_points: int
    """NAV_WAYPOINTs that are no node (turn points around the zones)."""
    zones: int
    fence_items: int
    """Items of the fence that goes with the mission (:mod:`mavferry.mission.fence`)."""

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` document."""
        return {**asdict(self), "route": list(self.route), "verdict": "OK"}


def check_file(
    scenario: Scenario, mission: Mission, *, where: str, radius_m: float = NODE_RADIUS_M
) -> CheckResult:
    """Check ``mission`` (read from ``where``) against ``scenario``; MavferryError (exit 2)
    with one line per problem found by the first check that fails."""
    labelled = check_mission(mission, scenario, where=where, radius_m=radius_m)
    check_flyable(labelled, where=where)
    check_airspace(labelled, scenario, where=where)
    planned = planned_visits_for(labelled, scenario, tol_m=radius_m, max_items=MAX_PLANNED_ITEMS)
    route = check_lap(planned, scenario, where=where)
    turns = sum(
        1
        for seq, it in enumerate(labelled.items)
        if seq > 0 and it.command == mavlink.MAV_CMD_NAV_WAYPOINT and it.node_id is None
    )
    return CheckResult(
        mission=where,
        scenario=scenario.name,
        items=len(mission),
        route=route.nodes,
        laps=max(v.lap for v in planned),
        turn_points=turns,
        zones=len(scenario.airspace.zones),
        fence_items=len(scenario_fence(scenario)),
    )


__all__ = ["CheckResult", "check_file"]
