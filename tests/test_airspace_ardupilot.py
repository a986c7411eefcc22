"""Airspace on ArduCopter SITL (issue 24): the bent route flown with the fence enabled.

FENCE_ENABLE 1 with FENCE_TYPE 5 (maximum altitude + inclusion/exclusion polygons and
circles; the home-centred "tin can" circle of type bit 2 is left out: our operating area is
its own inclusion circle) and FENCE_ACTION 1 (RTL on a breach). The fence validate uploads
must come back from ArduPilot's fence store equal, the flight must end without a breach
(FENCE_STATUS) and without an RTL before the last lap, and validate must PASS within 2 %.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import test_ardupilot as ap

from mavferry.core.scenario import load_scenario
from mavferry.link.driver import VehicleLink
from mavferry.mission.compiler import compile_mission
from mavferry.mission.fence import fence_diffs, scenario_fence
from mavferry.mission.formats import write_mission
from mavferry.planners.baselines import best_cycle
from mavferry.timing.flight import scenario_flight

pytestmark = ap.pytestmark

FENCE_PARAMS = "FENCE_ENABLE 1\nFENCE_TYPE 5\nFENCE_ACTION 1\nFENCE_ALT_MAX 120\n"


@pytest.fixture
def fenced_copter(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    parm = tmp_path / "fenced.parm"
    parm.write_text(ap.DEFAULTS.read_text() + "\n" + FENCE_PARAMS)
    monkeypatch.setattr(ap, "DEFAULTS", parm)
    sitl = ap.ArduCopter(tmp_path / "sitl")
    try:
        yield sitl.start()
    finally:
        sitl.stop()


@pytest.mark.timeout(900)  # ~30 min of flight: 4 min of wall time at speedup 40 on a loaded machine
def test_airspace1_flies_with_the_fence_loaded(fenced_copter, tmp_path):
    src = ap.ROOT / "missions" / "airspace1.toml"
    sc_path = tmp_path / "airspace1-10ms.toml"  # a default quad caps at 10.05 m/s
    sc_path.write_text(src.read_text().replace("speed_m_s = 15.0", "speed_m_s = 10.0"))
    scenario = load_scenario(sc_path)
    flight = scenario_flight(scenario, "multicopter")
    cm = compile_mission(scenario, best_cycle(scenario), laps=3, flight=flight)
    wp = write_mission(cm, tmp_path / "airspace1.waypoints")
    p = ap.mavferry(
        "validate", str(sc_path), str(wp), "--connect", fenced_copter.url, "--timeout-s", "20",
        "--json", timeout=600,
    )  # fmt: skip
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    res = json.loads(p.stdout)
    print(json.dumps({k: res[k] for k in ("verdict", "gap", "flown_ad_s", "planned_ad_s",
                                          "laps_flown", "wall_s", "notes")}))  # fmt: skip
    assert res["verdict"] == "PASS" and abs(res["gap"]) < 0.02, res
    assert res["laps_flown"] == 3  # no RTL cut the flight short
    assert any("fence of 7 items uploaded and verified" in n for n in res["notes"]), res
    with VehicleLink.connect(fenced_copter.url, timeout=20) as link:
        got = link.download_fence()
        params = link.read_params(("FENCE_ENABLE", "FENCE_TYPE"))
    assert fence_diffs(scenario_fence(scenario), got) == []
    assert params == {"FENCE_ENABLE": 1.0, "FENCE_TYPE": 5.0}
