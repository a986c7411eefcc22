"""Verification after an autopilot's storage rules, on downloads recorded from ArduCopter SITL
(``tests/data/ardupilot/``): every compiled network1-4 mission passes under the ArduCopter
rules and fails the exact comparison; any change that alters the flight still fails and
names the item and the field."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from mavferry.link.normalise import (
    autopilot_kind,
    compare_missions,
    is_multirotor,
    normalise_item,
    version_text,
)
from mavferry.mission.items import Mission, WireItem, from_wire, mavlink

DATA = Path(__file__).parent / "data" / "ardupilot"
RECORDED = json.loads((DATA / "downloads.json").read_text())["missions"]
IDENTITY = json.loads((DATA / "identity.json").read_text())
COPTER = "ardupilot-copter"
NETWORKS = [f"network{n}" for n in range(1, 5)]


def recorded(name: str) -> tuple[Mission, Mission]:
    rec = RECORDED[name]
    sent = from_wire(WireItem(**w) for w in rec["sent"])
    got = from_wire(WireItem(**w) for w in rec["got"])
    return sent, got


def with_item(m: Mission, seq: int, **change: object) -> Mission:
    items = list(m.items)
    items[seq] = dataclasses.replace(items[seq], **change)  # type: ignore[arg-type]
    return Mission(tuple(items))


def test_recorded_identity_is_ardupilot_copter():
    hb, av = IDENTITY["heartbeat"], IDENTITY["autopilot_version"]
    assert autopilot_kind(hb["autopilot"], hb["type"]) == COPTER
    assert is_multirotor(hb["type"])
    assert version_text(av["flight_sw_version"]) == "4.7.0-dev"
    # another autopilot, or ArduPilot on a plane, has no recorded rules
    assert autopilot_kind(mavlink.MAV_AUTOPILOT_PX4, hb["type"]) == "exact"
    assert autopilot_kind(hb["autopilot"], mavlink.MAV_TYPE_FIXED_WING) == "exact"


@pytest.mark.parametrize("name", NETWORKS)
def test_recorded_download_verifies_under_copter_rules_only(name):
    sent, got = recorded(name)
    assert compare_missions(sent, got, COPTER) == []
    exact = compare_missions(sent, got)
    assert any("MAV_CMD_DO_CHANGE_SPEED): frame sent MAV_FRAME_MISSION" in d for d in exact)
    assert any("param2 (acceptance radius m) sent 2, vehicle holds 0" in d for d in exact)


@pytest.mark.parametrize("name", NETWORKS)
def test_normalisation_is_idempotent_and_matches_what_the_vehicle_stored(name):
    sent, got = recorded(name)
    for a, b in zip(sent.items[1:], got.items[1:], strict=True):
        once = normalise_item(a, COPTER)
        assert normalise_item(once, COPTER) == once
        assert compare_missions(Mission((a, once)), Mission((a, b)), COPTER) == []


def _seq_of(m: Mission, command: int) -> int:
    return next(k for k, it in enumerate(m.items) if k > 0 and it.command == command)


@pytest.mark.parametrize(
    ("what", "change", "expect"),
    [
        ("hold", {"param1": 3.0}, "param1 (hold s) sent 0, vehicle holds 3"),
        ("latitude", {"lat_deg": 41.3000003}, "latitude sent"),
        ("longitude", {"lon_deg": -7.7499998}, "longitude sent"),
        ("altitude", {"alt_m": 40.05}, "altitude m sent 40.0000000, vehicle holds 40.0500000"),
        ("frame", {"frame": mavlink.MAV_FRAME_GLOBAL}, "frame sent MAV_FRAME_GLOBAL_RELATIVE_ALT"),
        ("command", {"command": mavlink.MAV_CMD_NAV_LOITER_TIME}, "sent MAV_CMD_NAV_WAYPOINT, "),
    ],
)
def test_a_flight_relevant_waypoint_change_fails_naming_item_and_field(what, change, expect):
    sent, got = recorded("network1")
    seq = _seq_of(got, mavlink.MAV_CMD_NAV_WAYPOINT)
    diffs = compare_missions(sent, with_item(got, seq, **change), COPTER)
    assert len(diffs) == 1 and diffs[0].startswith(f"item {seq}") and expect in diffs[0], diffs


def test_jump_speed_and_count_changes_fail():
    sent, got = recorded("network1")
    jump = _seq_of(got, mavlink.MAV_CMD_DO_JUMP)
    speed = _seq_of(got, mavlink.MAV_CMD_DO_CHANGE_SPEED)
    d = compare_missions(sent, with_item(got, jump, param1=4.0), COPTER)
    assert d == [f"item {jump} (MAV_CMD_DO_JUMP): param1 (jump target) sent 3, vehicle holds 4"]
    d = compare_missions(sent, with_item(got, jump, param2=1.0), COPTER)
    assert d and "param2 (repeat count) sent 2, vehicle holds 1" in d[0]
    d = compare_missions(sent, with_item(got, speed, param2=12.0), COPTER)
    assert d and "param2 (speed m/s) sent 10, vehicle holds 12" in d[0]
    shorter = Mission(got.items[:-1])
    assert compare_missions(sent, shorter, COPTER) == [
        f"vehicle holds {len(got) - 2} items after home, expected {len(got) - 1}"
    ]


def test_swapped_order_fails():
    sent, got = recorded("network1")
    items = list(got.items)
    items[4], items[5] = items[5], items[4]
    diffs = compare_missions(sent, Mission(tuple(items)), COPTER)
    assert any(d.startswith("item 4 ") for d in diffs) and any(
        d.startswith("item 5 ") for d in diffs
    )


def test_recorded_variety_mission_shows_each_storage_rule():
    """Holds truncated to whole seconds, altitude to centimetres, yaw/radii dropped, DO items
    without frame or position: all allowed; the one frame rule never recorded (NAV_LAND in
    MAV_FRAME_MISSION came back MAV_FRAME_GLOBAL) is still a difference."""
    sent, got = recorded("variety")
    assert compare_missions(sent, got, COPTER) == [
        "item 14 (MAV_CMD_NAV_LAND): frame sent MAV_FRAME_MISSION, vehicle holds MAV_FRAME_GLOBAL"
    ]
    hold = sent.items[3]
    assert hold.param1 == 5.5 and got.items[3].param1 == 5.0
    assert normalise_item(hold, COPTER).param1 == 5.0
    assert math.isnan(hold.param4) and normalise_item(hold, COPTER).param4 == 0.0
    assert got.items[1].alt_m == pytest.approx(40.12, abs=1e-5)  # sent 40.123456
    assert len(compare_missions(sent, got)) > 20  # the exact comparison rejects it throughout


def test_exact_comparison_of_an_unknown_autopilot_tolerates_only_the_wire():
    sent, _ = recorded("network1")
    echo = from_wire(WireItem(**w) for w in RECORDED["network1"]["sent"])
    assert compare_missions(sent, echo) == []
    seq = _seq_of(sent, mavlink.MAV_CMD_NAV_WAYPOINT)
    assert compare_missions(sent, with_item(echo, seq, param2=0.0)) != []
