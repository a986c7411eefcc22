"""report.md opens with what an operator flies (issue 27 item 3): the AD with the swaps as
the headline, what to load in which order, what happens between sorties, the cruise speed,
the energy per sortie, every warning of the run, and the words spelt out."""

from __future__ import annotations

import json

import pytest

from mavferry.core.io import dumps_json
from mavferry.core.scenario import resolve_scenario
from mavferry.pipeline.report import (
    operator_plan,
    render_markdown,
    report_warnings,
    sortie_groups,
)


@pytest.fixture(scope="module")
def sortie_run(tmp_path_factory):
    """network1 on the SITL quad's pack (--battery default): 3 laps as 3 one-lap sorties."""
    from mavferry.pipeline.run import RunOptions, run

    out = tmp_path_factory.mktemp("op") / "run"
    rep = run(resolve_scenario("network1"), out, RunOptions(episodes=20, laps=3, battery="default"))
    return out, rep


@pytest.mark.sitl
def test_operator_section_says_what_to_fly(sortie_run):
    out, rep = sortie_run
    doc = json.loads((out / "report.json").read_text())
    again = json.loads(dumps_json(rep.to_json()))
    assert doc["operator"] == again["operator"]  # --json and report.json agree
    op, so, val = doc["operator"], doc["sorties"], doc["validation"]
    assert op["ad_planned_s"] == pytest.approx(so["ad_with_swaps_s"])  # the headline has the swaps
    assert op["ad_flown_s"] == val["flown_ad_s"] and op["sorties"] == so["count"] == 3
    # the three sorties are the same mission: one file, flown three times
    files = sorted(out.glob("mission-s*.waypoints"))
    assert [f.name for f in files] == ["mission-s01.waypoints"]
    assert [f["file"] for f in so["flights"]] == [str(out / "mission-s01.waypoints")] * 3
    assert op["load"] == [{"file": "mission-s01.waypoints", "times": 3, "sorties": [1, 3]}]
    md = (out / "report.md").read_text()
    top = md.split("## Learned route")[0]
    assert f"**Average delay (AD): {so['ad_with_swaps_s']:.1f} s**" in top
    assert "fly `mission-s01.waypoints` 3 times, swap the pack (120 s on the ground planned)" in top
    assert "20 m/s commanded" in top and "35.3 Wh planned of the 50.4 Wh usable" in top
    # every warning the run printed is in the report, above the engineer's sections
    assert "exceeds the vehicle's cap 10.05 m/s" in top
    assert doc["energy"]["line"] in top and "power model EXTRAPOLATED" in top
    assert doc["warnings"] and doc["warnings"][0].startswith("warning: the commanded speed 20")
    # no list of three names for one file, and no "reserve left" beside the "reserve"
    assert "`mission-s02.waypoints`" not in md.split("## Energy and sorties")[0]
    assert "`mission-s01.waypoints` (flown 3 times, with its `.plan`)" in md
    assert "reserve left" not in md
    words = md.split("## Words used in this report")[1]
    for term in ("**AD** (average delay)", "**analytic**", "**lower bound (direct flight)**",
                 "**route from cycle**", "**peak RSS**", "**pack left at landing**"):  # fmt: skip
        assert term in words


def test_sortie_groups_keep_files_that_differ_apart(tmp_path):
    for k, text in enumerate(["a", "a", "b", "a"], start=1):
        (tmp_path / f"mission-s0{k}.waypoints").write_text(text)
    flights = [{"number": k, "file": f"x/mission-s0{k}.waypoints"} for k in range(1, 5)]
    groups = sortie_groups(tmp_path, flights)
    assert [(g["first"], g["last"], g["count"]) for g in groups] == [
        (1, 2, 2),
        (3, 3, 1),
        (4, 4, 1),
    ]


@pytest.mark.sitl
def test_single_mission_operator_section(sortie_run, tmp_path):
    """The same document as one mission, energy ignored: load one file, fly it once, and the
    report says that energy was not planned."""
    _, rep = sortie_run
    doc = rep.to_json()
    doc = {k: v for k, v in doc.items() if k != "operator"} | {
        "sorties": None,
        "energy": {"battery_source": "none", "energy": "ignored", "line": "battery: none"},
        "warnings": [],
        "mission": doc["mission"] | {"files": ["mission.waypoints", "mission.plan"]},
    }
    assert report_warnings(doc) == []
    md = render_markdown(doc | {"operator": operator_plan(tmp_path, doc)})
    top = md.split("## Learned route")[0]
    assert "1. `mission.waypoints` (Mission Planner, MAVProxy) or `mission.plan`" in top
    assert "energy | not planned" in top and "**Warnings**" not in top
