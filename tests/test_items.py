"""The mission model's wire conversion (MISSION_ITEM_INT fields)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from mavferry.core.route import Route
from mavferry.mission.compiler import compile_mission
from mavferry.mission.items import (
    from_wire,
    is_known_command,
    lat_lon_to_int,
    mavlink,
    same_item,
    to_wire,
)

M = mavlink


def test_compiled_mission_on_the_wire(network1):
    c = compile_mission(network1, Route.parse("A,B,C,D,C,B"), laps=3)
    wire = to_wire(c.mission)
    assert [w.seq for w in wire] == list(range(len(c.mission)))
    assert [w.current for w in wire] == [1] + [0] * (len(wire) - 1)
    assert wire[3].frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert wire[0].frame == M.MAV_FRAME_GLOBAL_INT
    assert wire[9].frame == M.MAV_FRAME_MISSION  # no position: sent as is
    assert (wire[4].x, wire[4].y) == (413009000, -77452240)
    assert (wire[9].param1, wire[9].param2) == (3.0, 2.0)
    back = from_wire(reversed(wire))  # any order: sorted by seq
    assert all(same_item(a, b) for a, b in zip(back.items, c.mission.items, strict=True))


@given(st.floats(-90, 90, allow_nan=False))
def test_lat_rounds_to_nearest_1e7(lat):
    n = lat_lon_to_int(lat)
    assert abs(n / 1e7 - lat) <= 0.5e-7 + 1e-12


def test_known_commands():
    assert is_known_command(M.MAV_CMD_DO_JUMP) and not is_known_command(4242)
    assert not is_known_command(M.MAV_CMD_ENUM_END)
