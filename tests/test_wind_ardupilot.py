"""Wind on the real ArduCopter SITL (issue 23): one short flight in ``SIM_WIND_*``.

The SITL flies a steady 6 m/s wind from the east (``SIM_WIND_DIR`` is where it comes
from), full strength at the mission's 40 m (``SIM_WIND_T 0``, ``SIM_WIND_T_ALT 40``: the
square-root profile below, so the copter lands in still air and disarms). Two nodes 400 m
apart east–west, 3 laps at 10 m/s: the upwind leg flies at ~4 m/s over the ground, the
downwind one at 10. ``validate --connect --wind 6@90`` must PASS, and the flown AD is far
from the still-air plan's. The calibration flights behind the law are docs/wind.md's.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_ardupilot import BINARY, ArduCopter, mavferry

pytestmark = [
    pytest.mark.ardupilot,
    pytest.mark.skipif(
        not BINARY.is_file(),
        reason=f"ArduCopter SITL not found at {BINARY} (../shared/ardupilot/arducopter)",
    ),
]

PAIR = """name = "pair"
[uav]
speed_m_s = 10.0
altitude_m = 40.0
[home]
lat = 41.300000
lon = -7.750000
[[nodes]]
id = "A"
lat = 41.300000
lon = -7.750000
[[nodes]]
id = "B"
lat = 41.300000
lon = -7.745212
[traffic]
default_rate = 0.05
"""


@pytest.fixture
def windy_copter(tmp_path: Path) -> Iterator[ArduCopter]:
    parm = tmp_path / "wind.parm"
    parm.write_text(
        "SIM_WIND_SPD 6\nSIM_WIND_DIR 90\nSIM_WIND_TURB 0\nSIM_WIND_T 0\nSIM_WIND_T_ALT 40\n"
        "LOG_BACKEND_TYPE 0\n"
    )
    sitl = ArduCopter(tmp_path / "sitl", defaults_extra=str(parm))
    try:
        yield sitl.start()
    finally:
        sitl.stop()


def test_validate_in_wind_passes_and_the_still_air_plan_fails(windy_copter, tmp_path):
    sc = tmp_path / "pair.toml"
    sc.write_text(PAIR)
    wp = tmp_path / "pair.waypoints"
    c = mavferry("compile", str(sc), "--route", "A,B", "--laps", "3", "-o", str(wp),
                 "--kinematics", "multicopter", "--wind", "6@90", "--json")  # fmt: skip
    assert c.returncode == 0, c.stderr
    assert json.loads(c.stdout)["wind"]["from_deg"] == 90.0
    # ArduCopter's WIND says 0 m/s here (no airspeed sensor, no drag fusion), or comes late
    # after the boot: refused in one line either way, nothing uploaded
    v = mavferry("validate", str(sc), str(wp), "--connect", windy_copter.url, "--wind",
                 "vehicle", "--timeout-s", "20")  # fmt: skip
    assert v.returncode == 2 and len(v.stderr.strip().splitlines()) == 1, v.stderr
    assert "wind estimate is 0 m/s" in v.stderr or "sent no WIND message" in v.stderr
    p = mavferry("validate", str(sc), str(wp), "--connect", windy_copter.url, "--wind", "6@90",
                 "--kinematics", "multicopter", "--timeout-s", "20", "--json", timeout=400)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(p.stdout)
    assert res["verdict"] == "PASS" and abs(res["gap"]) < 0.02, res
    assert res["wind"]["speed_m_s"] == 6.0 and res["autopilot"].startswith("ArduPilot")
    legs = {(g["from"], g["to"]): g for g in res["legs"]}
    up, down = legs[("A", "B")], legs[("B", "A")]
    assert up["planned_s"] > 1.8 * down["planned_s"]  # directed: into the wind is dear
    for g in res["legs"]:
        assert abs(g["flown_s"] / g["planned_s"] - 1) < 0.03, g
    e = mavferry("evaluate", str(sc), "--route", "A,B", "--kinematics", "multicopter", "--json",
                 "--sim-laps", "10")  # fmt: skip
    still_ad = json.loads(e.stdout)["routes"][0]["ad_s"]
    assert res["flown_ad_s"] > 1.2 * still_ad  # a still-air plan would FAIL by far
