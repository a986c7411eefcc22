"""A compiled mission (issue 4's compiler) flown in sitl-stub matches the compiler's timeline."""

from __future__ import annotations

import pytest

from mavferry.core.route import Route
from mavferry.link.driver import ItemReached, VehicleLink, VehicleStatus
from mavferry.mission.compiler import compile_mission
from mavferry.mission.interpret import timeline

pytestmark = pytest.mark.sitl


def test_compiled_network1_flies_on_the_planned_timeline(network1, start_stub):
    compiled = compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=3)
    mission = compiled.mission
    cycle = range(compiled.first_wp_seq, compiled.last_wp_seq + 1)
    plan = timeline(mission, speed_m_s=network1.uav.speed_m_s)
    planned = [e.done_s for e in plan.events if e.seq in cycle]
    stub = start_stub(speedup=0, home=(network1.home_lat_deg, network1.home_lon_deg, 0.0))
    flown: list[float] = []
    with VehicleLink.connect(stub.url, timeout=5) as link:
        link.upload(mission)
        link.verify(mission)
        link.arm_and_start()
        for ev in link.events(idle_timeout_s=5):
            if isinstance(ev, ItemReached) and ev.seq in cycle:
                flown.append(ev.time_s)
            if isinstance(ev, VehicleStatus) and not ev.armed and flown:
                break
    assert len(flown) == len(planned) == 3 * len(cycle)
    # A waypoint counts as reached within WPNAV_RADIUS (2 m), so a leg can be up to
    # 2 * 2 m / speed shorter than planned (at a reversal such as D -> C).
    slack = 2 * 2.0 / network1.uav.speed_m_s + 1e-3
    for k in range(1, len(flown)):
        assert flown[k] - flown[k - 1] == pytest.approx(planned[k] - planned[k - 1], abs=slack)
    assert flown[-1] - flown[0] == pytest.approx(planned[-1] - planned[0], rel=5e-3)
