"""What an autopilot does to a mission when it stores it, and verification that allows for it.

A download does not give back byte for byte what was uploaded: ArduPilot stores
each item in its own compact form (``AP_Mission``), so a non-positional command
comes back in frame 0 with no position, a copter drops the waypoint's
acceptance radius, a hold is stored in whole seconds and an altitude in
centimetres. :func:`autopilot_kind` names the storage rules from the vehicle's
HEARTBEAT (``autopilot`` and ``type``); :func:`compare_missions` normalises both
the sent and the downloaded item with them and compares what is left, field by
field, so that a difference that changes the flight (command, order, position
beyond 1e-7°, altitude and its frame, hold, speed, jump target and repeat count,
item count) still fails and names the item and the field. An autopilot we have
no recorded rules for (``kind`` ``"exact"``) is compared exactly, up to the
wire's own quantisation (degE7, float32).

The ArduCopter rules are the ones recorded from the ArduCopter SITL of
``../shared/ardupilot`` (``tests/data/ardupilot/downloads.json``); nothing here
is guessed: a command without a recorded rule is compared exactly.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from mavferry.mission.items import (
    Mission,
    MissionItem,
    as_float32,
    mavlink,
    plain_frame,
    same_value,
)

#: HEARTBEAT ``type`` values of multirotors (ArduCopter's frames; the stub is a quadrotor).
MULTIROTOR_TYPES = frozenset(
    {
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_TYPE_HEXAROTOR,
        mavlink.MAV_TYPE_OCTOROTOR,
        mavlink.MAV_TYPE_TRICOPTER,
        mavlink.MAV_TYPE_COAXIAL,
        mavlink.MAV_TYPE_DODECAROTOR,
        mavlink.MAV_TYPE_DECAROTOR,
        mavlink.MAV_TYPE_HELICOPTER,
    }
)


def autopilot_kind(autopilot: int, vehicle_type: int) -> str:
    """``"ardupilot-copter"`` for ArduPilot on a multirotor, else ``"exact"`` (no known rules)."""
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and vehicle_type in MULTIROTOR_TYPES:
        return "ardupilot-copter"
    return "exact"


def is_multirotor(vehicle_type: int) -> bool:
    """True for the HEARTBEAT types a multicopter timeline applies to."""
    return vehicle_type in MULTIROTOR_TYPES


def version_text(flight_sw_version: int) -> str:
    """AUTOPILOT_VERSION.flight_sw_version (major<<24 | minor<<16 | patch<<8 | type) as text."""
    major, minor, patch, kind = (flight_sw_version >> s & 0xFF for s in (24, 16, 8, 0))
    suffix = {0: "-dev", 64: "-alpha", 128: "-beta", 192: "-rc", 255: ""}.get(kind, f"-{kind}")
    return f"{major}.{minor}.{patch}{suffix}"


#: What each param means for the flight (named in a difference).
PARAM_NAMES: dict[int, tuple[str, str, str, str]] = {
    mavlink.MAV_CMD_NAV_WAYPOINT: ("hold s", "acceptance radius m", "pass radius m", "yaw deg"),
    mavlink.MAV_CMD_NAV_LOITER_TIME: ("hold s", "heading required", "radius m", "xtrack"),
    mavlink.MAV_CMD_NAV_TAKEOFF: ("pitch deg", "param2", "param3", "yaw deg"),
    mavlink.MAV_CMD_NAV_LAND: ("abort alt m", "land mode", "param3", "yaw deg"),
    mavlink.MAV_CMD_DO_CHANGE_SPEED: ("speed type", "speed m/s", "throttle %", "param4"),
    mavlink.MAV_CMD_DO_JUMP: ("jump target", "repeat count", "param3", "param4"),
}

#: ArduCopter: commands stored without a frame or a position (they come back frame 0,
#: lat/lon/alt 0), and the params it does not store (they come back 0 or, for
#: NAV_LAND's yaw, 1), as recorded from ArduCopter SITL.
_COPTER_NO_POSITION = frozenset(
    {mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_DO_JUMP}
)
_COPTER_IGNORED_PARAMS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_CMD_NAV_WAYPOINT: (2, 3, 4),
    mavlink.MAV_CMD_NAV_LOITER_TIME: (2, 3, 4),
    mavlink.MAV_CMD_NAV_TAKEOFF: (4,),
    mavlink.MAV_CMD_NAV_LAND: (4,),
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: (1, 2, 3, 4),
    mavlink.MAV_CMD_DO_CHANGE_SPEED: (4,),
    mavlink.MAV_CMD_DO_JUMP: (3, 4),
}
#: Commands whose param1 is a hold ArduCopter stores as a uint16 of whole seconds.
_COPTER_WHOLE_SECONDS = frozenset({mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME})


def _f32(x: float) -> float:
    """``x`` as the float32 MAVLink carries (kept as it is where no float32 holds it)."""
    f = as_float32(x) if math.isfinite(x) else None
    return x if f is None else f


def normalise_item(item: MissionItem, kind: str) -> MissionItem:
    """``item`` as autopilot ``kind`` stores it (``"exact"``: float32 params only)."""
    p = [_f32(item.param1), _f32(item.param2), _f32(item.param3), _f32(item.param4)]
    out = dataclasses.replace(item, param1=p[0], param2=p[1], param3=p[2], param4=p[3])
    if kind != "ardupilot-copter":
        return out
    for k in _COPTER_IGNORED_PARAMS.get(item.command, ()):
        p[k - 1] = 0.0
    if item.command in _COPTER_WHOLE_SECONDS and math.isfinite(p[0]):
        p[0] = float(min(65535, max(0, math.trunc(p[0]))))
    out = dataclasses.replace(out, param1=p[0], param2=p[1], param3=p[2], param4=p[3])
    if item.command in _COPTER_NO_POSITION:
        return dataclasses.replace(
            out, frame=mavlink.MAV_FRAME_GLOBAL, lat_deg=0.0, lon_deg=0.0, alt_m=0.0
        )
    if math.isfinite(item.alt_m) and abs(item.alt_m) < 2e7:  # int32 centimetres
        out = dataclasses.replace(out, alt_m=round(item.alt_m * 100.0) / 100.0)
    return out


@dataclass(frozen=True)
class Tolerance:
    """How close a downloaded value must be after normalisation."""

    deg: float = 1e-7  # one degE7 step
    alt_m: float = 1e-3
    rel: float = 1e-6  # params, relative (float32)


#: ArduCopter stores altitude in whole centimetres (and truncates as often as it rounds).
COPTER_TOLERANCE = Tolerance(alt_m=0.0101)


def item_differences(
    seq: int, sent: MissionItem, got: MissionItem, kind: str = "exact"
) -> list[str]:
    """Named differences of item ``seq`` after ``kind``'s normalisation (empty: the same)."""
    a, b = normalise_item(sent, kind), normalise_item(got, kind)
    tol = COPTER_TOLERANCE if kind == "ardupilot-copter" else Tolerance()
    head = f"item {seq} ({a.name})"
    if a.command != b.command:
        return [f"item {seq}: sent {a.name}, vehicle holds {b.name}"]
    out = []

    def close(x: float, y: float, t: float) -> bool:
        return x == y or same_value(x, y, t)

    fa, fb = plain_frame(a.frame), plain_frame(b.frame)
    if fa != fb:
        out.append(f"{head}: frame sent {_frame(fa)}, vehicle holds {_frame(fb)}")
    if a.autocontinue != b.autocontinue:
        out.append(f"{head}: autocontinue sent {a.autocontinue}, vehicle holds {b.autocontinue}")
    names = PARAM_NAMES.get(a.command, ("param1", "param2", "param3", "param4"))
    for k, (x, y) in enumerate(
        ((a.param1, b.param1), (a.param2, b.param2), (a.param3, b.param3), (a.param4, b.param4))
    ):
        if not close(x, y, tol.rel * max(1.0, abs(x))):
            out.append(f"{head}: param{k + 1} ({names[k]}) sent {x:g}, vehicle holds {y:g}")
    for label, x, y, t in (
        ("latitude", a.lat_deg, b.lat_deg, tol.deg),  # int32 degE7 on the wire: no float32
        ("longitude", a.lon_deg, b.lon_deg, tol.deg),
    ):
        if not (x == y or abs(x - y) <= t + 1e-12):
            out.append(f"{head}: {label} sent {x:.7f}, vehicle holds {y:.7f}")
    if not close(a.alt_m, b.alt_m, tol.alt_m + 1e-12):
        out.append(f"{head}: altitude m sent {a.alt_m:.7f}, vehicle holds {b.alt_m:.7f}")
    return out


def _frame(frame: int) -> str:
    entry = mavlink.enums["MAV_FRAME"].get(frame)
    return entry.name if entry is not None else f"MAV_FRAME({frame})"


def compare_missions(expected: Mission, got: Mission, kind: str = "exact") -> list[str]:
    """Differences between a mission and what the vehicle holds, after ``kind``'s storage
    rules (seq 0 is the vehicle's home: skipped)."""
    if len(expected) != len(got):
        return [f"vehicle holds {len(got) - 1} items after home, expected {len(expected) - 1}"]
    out: list[str] = []
    for seq, (a, b) in enumerate(zip(expected.items, got.items, strict=True)):
        if seq > 0:
            out += item_differences(seq, a, b, kind)
    return out
