"""A mission's structure is checked before anything interprets it (issue 25 items 3, 4, 10).

- a repeat-forever DO_JUMP (repeat -1) made ``validate`` spin: the pre-flight energy
  estimate interpreted a million items before the DO_JUMP check ran. The check now runs
  first: the estimate is replaced by one that fails the test if it is reached;
- two ``.plan`` items with one ``doJumpId`` uploaded a mission that jumped elsewhere;
- NAV_WAYPOINTs in an absolute or terrain frame, or at -40 m or 1,000,000 m, were planned
  as if above home; ``autocontinue = 5`` loaded.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mavferry.cli import main
from mavferry.mission.checks import check_flyable
from mavferry.mission.formats import MissionFileError, read_mission
from mavferry.mission.items import mavlink
from mavferry.pipeline import validate as pipeline_validate


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return int(exc.value.code or 0), capsys.readouterr().err


@pytest.fixture(scope="module")
def compiled(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """network1's A,B,C,D compiled to .waypoints and .plan (text)."""
    out = tmp_path_factory.mktemp("compiled")
    texts = {}
    for ext in ("waypoints", "plan"):
        path = out / f"n1.{ext}"
        with pytest.raises(SystemExit) as exc:
            main(["compile", "network1", "--route", "A,B,C,D", "-o", str(path)])
        assert exc.value.code in (0, None)
        texts[ext] = path.read_text()
    return texts


def waypoints_with(text: str, edit) -> str:
    """``edit(cells)`` applied to every item row (cells of one tab-separated line)."""
    lines = text.splitlines()
    rows = [lines[0]]
    for line in lines[1:]:
        cells = line.split("\t")
        edit(cells)
        rows.append("\t".join(cells))
    return "\n".join(rows) + "\n"


def plan_with(text: str, edit) -> str:
    data = json.loads(text)
    edit(data["mission"]["items"])
    return json.dumps(data)


def forever_waypoints(cells: list[str]) -> None:
    if cells[3] == str(mavlink.MAV_CMD_DO_JUMP):
        cells[5] = "-1"


def forever_plan(items: list[dict]) -> None:
    for it in items:
        if it["command"] == mavlink.MAV_CMD_DO_JUMP:
            it["params"][1] = -1


@pytest.fixture
def no_energy_estimate(monkeypatch):
    """The interpretation the structure check must come before."""

    def refuse(*args, **kwargs):
        raise AssertionError("the energy estimate interpreted the mission before its checks")

    monkeypatch.setattr(pipeline_validate, "items_energy_wh", refuse)  # the pack check's


@pytest.mark.parametrize("ext", ["waypoints", "plan"])
def test_repeat_forever_is_refused_before_the_energy_estimate(
    tmp_path, capsys, compiled, no_energy_estimate, ext
):
    text = compiled[ext]
    edited = waypoints_with(text, forever_waypoints) if ext == "waypoints" else None
    edited = edited or plan_with(text, forever_plan)
    path = tmp_path / f"forever.{ext}"
    path.write_text(edited)
    code, err = run(["validate", "network1", str(path)], capsys)
    assert code == 2, err
    assert "repeats forever (repeat -1): give --fly-laps K" in err and err.count("\n") == 1


def test_nested_jumps_of_a_billion_items_are_refused_unexpanded(
    tmp_path, capsys, compiled, no_energy_estimate
):
    header, *rows = compiled["waypoints"].splitlines()
    cells = [row.split("\t") for row in rows]
    jump = next(k for k, c in enumerate(cells) if c[3] == str(mavlink.MAV_CMD_DO_JUMP))
    cells[jump][5] = "32767"
    outer = list(cells[jump])
    outer[4] = "1"  # back to the first item after home, around the inner jump
    cells.insert(jump + 1, outer)
    path = tmp_path / "nested.waypoints"
    body = ["\t".join([str(seq), *c[1:]]) for seq, c in enumerate(cells)]
    path.write_text("\n".join([header, *body]) + "\n")
    code, err = run(["validate", "network1", str(path)], capsys)
    assert code == 2, err
    assert "executes more than" in err and "--fly-laps" in err


def test_duplicate_dojumpids_are_refused(tmp_path, capsys, compiled):
    def share(items: list[dict]) -> None:
        items[3]["doJumpId"] = items[2]["doJumpId"]  # items 3 and 4 both 3, as in the issue

    path = tmp_path / "dup.plan"
    path.write_text(plan_with(compiled["plan"], share))
    with pytest.raises(MissionFileError, match=r"mission.items\[3\].doJumpId = 3 duplicates"):
        read_mission(path)
    code, err = run(
        ["upload", str(path), "--connect", "udpout:127.0.0.1:9", "--timeout-s", "1"], capsys
    )
    assert code == 2 and "duplicates mission.items[2].doJumpId" in err and err.count("\n") == 1


def test_a_jump_to_a_dojumpid_no_item_has_is_refused(tmp_path, compiled):
    def dangle(items: list[dict]) -> None:
        for it in items:
            if it["command"] == mavlink.MAV_CMD_DO_JUMP:
                it["params"][0] = 99

    path = tmp_path / "dangling.plan"
    path.write_text(plan_with(compiled["plan"], dangle))
    with pytest.raises(MissionFileError, match="DO_JUMP to a doJumpId that no item has"):
        read_mission(path)


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        (2, str(mavlink.MAV_FRAME_GLOBAL), "frame = MAV_FRAME_GLOBAL: validate plans altitudes"),
        (2, str(mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT), "frame = MAV_FRAME_GLOBAL_TERRAIN_ALT"),
        (10, "-40.0", "altitude = -40 m is outside (0, 10000]"),
        (10, "1000000.0", "altitude = 1e+06 m is outside (0, 10000]"),
    ],
)
def test_waypoints_validate_cannot_plan_are_refused(
    tmp_path, capsys, compiled, no_energy_estimate, column, value, message
):
    def edit(cells: list[str]) -> None:
        if cells[3] == str(mavlink.MAV_CMD_NAV_WAYPOINT) and cells[0] == "3":
            cells[column] = value

    path = tmp_path / "frame.waypoints"
    path.write_text(waypoints_with(compiled["waypoints"], edit))
    code, err = run(["validate", "network1", str(path)], capsys)
    assert code == 2, err
    assert f"{path}: item 3 (MAV_CMD_NAV_WAYPOINT) {message}" in err


def test_autocontinue_other_than_0_or_1_is_refused(tmp_path, compiled):
    def edit(cells: list[str]) -> None:
        if cells[0] == "2":
            cells[11] = "5"

    path = tmp_path / "auto.waypoints"
    path.write_text(waypoints_with(compiled["waypoints"], edit))
    with pytest.raises(
        MissionFileError, match=r"auto.waypoints:4: autocontinue = 5 must be 0 or 1"
    ):
        read_mission(path)


def test_the_compiled_missions_still_pass(tmp_path, compiled):
    for ext, text in compiled.items():
        path = Path(tmp_path / f"ok.{ext}")
        path.write_text(text)
        check_flyable(read_mission(path), where=str(path))


def test_a_fleet_mission_that_repeats_forever_is_refused_before_planning(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["compile", "network1", "--uavs", "2", "-o", str(tmp_path / "n.waypoints")])
    one = tmp_path / "n-1.waypoints"
    one.write_text(waypoints_with(one.read_text(), forever_waypoints))
    capsys.readouterr()
    code, err = run(["validate", "network1", str(tmp_path / "plan.json"), "--uavs", "2"], capsys)
    assert code == 2, err
    assert f"{one}: item" in err and "repeats forever (repeat -1)" in err
