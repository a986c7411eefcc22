"""The MAVLink endpoint: an ArduCopter-like face on the vehicle model and mission server.

:class:`Autopilot` is transport-free: :meth:`Autopilot.handle` takes one decoded
message, :meth:`Autopilot.step` moves the clocks; both push replies through the
``send`` callable. :func:`sitl_stub.serve.serve` is the socket loop around it.

What it speaks (sysid/compid from the constructor, 1/1 by default):

* HEARTBEAT at 1 Hz *wall* time: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA,
  ArduCopter custom modes, armed and custom-mode flags, STANDBY/ACTIVE.
* Telemetry in *simulated* time (``time_boot_ms``): GLOBAL_POSITION_INT,
  SYSTEM_TIME, MISSION_CURRENT, SYS_STATUS at 1 Hz simulated by default
  (SET_MESSAGE_INTERVAL changes it), never more than 20 Hz wall per stream.
  Every MISSION_ITEM_REACHED is sent right after a SYSTEM_TIME stamped with the
  exact simulated time of the event, so ground stations can time the flight
  from MAVLink alone.
* SYS_STATUS and BATTERY_STATUS from the battery model (:mod:`sitl_stub.battery`:
  BATT_CAPACITY, BATT_LOW_MAH, BATT_FS_LOW_ACT, MAV_CMD_BATTERY_RESET).
* COMMAND_LONG / COMMAND_INT with COMMAND_ACK addressed to the requester, SET_MODE,
  PARAM_* for a few parameters, AUTOPILOT_VERSION, HOME_POSITION, the mission
  protocol (:mod:`sitl_stub.mission_server`); MAVFTP is refused with a NAK,
  REQUEST_DATA_STREAM and other chatter ignored.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any, TypeAlias

from mavferry.mission.items import WireItem, mavlink
from sitl_stub.clock import SimClock
from sitl_stub.mission_server import MissionServer
from sitl_stub.vehicle import MODE_NAMES, Vehicle, VehicleEvent

#: A pymavlink message (its fields are dynamic attributes, so typed as Any).
Msg: TypeAlias = Any
M = mavlink
_R32 = mavlink.MAV_PARAM_TYPE_REAL32
_MIN_WALL_INTERVAL_S = 0.05
_DEFAULT_INTERVALS_S = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
#: ArduCopter 4.5.0 official, as AUTOPILOT_VERSION encodes it.
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255


def as_int(x: float, default: int = -1) -> int:
    """A float command parameter as an int; NaN, inf and huge values give ``default``."""
    return int(x) if math.isfinite(x) and abs(x) < 2**31 else default


class Autopilot:
    """The stub's MAVLink behaviour (module docstring); ``send`` transmits one message."""

    def __init__(
        self,
        vehicle: Vehicle,
        clock: SimClock,
        send: Callable[[Msg], None],
        *,
        sysid: int = 1,
        compid: int = 1,
        wall_s: float = 0.0,
    ) -> None:
        self.vehicle = vehicle
        self.clock = clock
        self.send = send
        self.sysid = sysid
        self.compid = compid
        self.server = MissionServer(vehicle.home_item, self._commit)
        self.params: dict[str, tuple[float, int]] = {
            "WPNAV_SPEED": (vehicle.cruise_m_s * 100.0, _R32),
            "WPNAV_SPEED_UP": (vehicle.climb_m_s * 100.0, _R32),
            "WPNAV_SPEED_DN": (vehicle.climb_m_s * 100.0, _R32),
            "WPNAV_RADIUS": (vehicle.radius_m * 100.0, _R32),
            "WPNAV_ACCEL": (vehicle.profile.accel_m_s2 * 100.0, _R32),
            "WPNAV_JERK": (vehicle.profile.jerk_m_s3, _R32),
            "ANGLE_MAX": (vehicle.profile.angle_max_deg * 100.0, _R32),
            "RTL_ALT": (1500.0, _R32),
            "SYSID_THISMAV": (float(sysid), mavlink.MAV_PARAM_TYPE_INT8),
            "SIM_SPEEDUP": (clock.speedup, _R32),
            "BATT_MONITOR": (4.0, mavlink.MAV_PARAM_TYPE_INT8),
            "BATT_CAPACITY": (vehicle.battery.capacity_mah, mavlink.MAV_PARAM_TYPE_INT32),
            "BATT_LOW_MAH": (vehicle.battery.low_mah, mavlink.MAV_PARAM_TYPE_INT32),
            "BATT_FS_LOW_ACT": (float(vehicle.battery.fs_low_act), mavlink.MAV_PARAM_TYPE_INT8),
        }
        self.intervals: dict[int, float] = dict(_DEFAULT_INTERVALS_S)
        self._sent_sim: dict[int, float] = {}
        self._sent_wall: dict[int, float] = {}
        self._next_heartbeat = wall_s
        self.last_gcs_wall = wall_s
        self._heard = False
        self._boot_unix = time.time()

    # ---- clocks ---------------------------------------------------------------------------
    def step(self, wall_s: float) -> None:
        """Advance simulated time, report what happened, send due telemetry and heartbeat."""
        t = self.clock.tick(wall_s, self.vehicle.busy)
        self._report(self.vehicle.take_events())
        self._report(self.vehicle.advance_to(t))
        for out in self.server.tick(wall_s):
            self.send(out)
        for msgid, interval in self.intervals.items():
            if interval <= 0:
                continue
            last_sim = self._sent_sim.get(msgid, -math.inf)
            last_wall = self._sent_wall.get(msgid, -math.inf)
            if t - last_sim >= interval and wall_s - last_wall >= _MIN_WALL_INTERVAL_S:
                self._sent_sim[msgid], self._sent_wall[msgid] = t, wall_s
                self._send_stream(msgid)
        if wall_s >= self._next_heartbeat:
            self._next_heartbeat = wall_s + 1.0
            self.send(self.heartbeat())

    @property
    def time_boot_ms(self) -> int:
        """Simulated milliseconds since boot (wraps like the uint32 field)."""
        return int(self.vehicle.t * 1000.0) % 2**32

    # ---- outgoing messages --------------------------------------------------------------
    def heartbeat(self) -> Msg:
        """HEARTBEAT as ArduCopter sends it."""
        v = self.vehicle
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if v.mode in (M.COPTER_MODE_AUTO, M.COPTER_MODE_GUIDED):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if v.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_ACTIVE if v.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, v.mode, status, 3
        )

    def _text(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> Msg:
        return M.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50])

    def _system_time(self, t_s: float) -> Msg:
        return M.MAVLink_system_time_message(
            int((self._boot_unix + t_s) * 1e6), int(t_s * 1000.0) % 2**32
        )

    def _mission_current(self) -> Msg:
        v = self.vehicle
        total = max(0, len(v.mission) - 1)
        state = (
            M.MISSION_STATE_NO_MISSION
            if total == 0
            else M.MISSION_STATE_ACTIVE
            if v.running
            else M.MISSION_STATE_NOT_STARTED
        )
        return M.MAVLink_mission_current_message(v.current, total, state, 0)

    def _position(self) -> Msg:
        v = self.vehicle
        lat, lon, alt = v.position()
        vn, ve, vd = v.velocity()
        return M.MAVLink_global_position_int_message(
            self.time_boot_ms, round(lat * 1e7), round(lon * 1e7),
            round((v.home_amsl + alt) * 1000.0), round(alt * 1000.0),
            round(vn * 100), round(ve * 100), round(vd * 100), round(v.heading_deg() * 100) % 36000,
        )  # fmt: skip

    def _home_position(self) -> Msg:
        lat, lon, alt = self.vehicle.home
        return M.MAVLink_home_position_message(
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self.vehicle.t * 1e6),
        )  # fmt: skip

    def _battery_status(self) -> Msg:
        """BATTERY_STATUS as ArduPilot fills it: consumed mAh, energy in hJ, remaining %."""
        b = self.vehicle.battery
        cells = [min(65534, round(b.voltage_v * 1000))] + [65535] * 9
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, cells,
            round(b.current_a * 100), round(b.consumed_mah), round(b.consumed_j / 100.0),
            b.remaining_pct,
        )  # fmt: skip

    def _autopilot_version(self) -> Msg:
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
        )

    def _send_stream(self, msgid: int) -> bool:
        """Send one message by id (streams and REQUEST_MESSAGE); False if unknown."""
        if msgid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            self.send(self._position())
        elif msgid == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            self.send(self._system_time(self.vehicle.t))
        elif msgid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            self.send(self._mission_current())
        elif msgid == M.MAVLINK_MSG_ID_SYS_STATUS:
            sensors, b = 0, self.vehicle.battery
            mv, ca = round(b.voltage_v * 1000), round(b.current_a * 100)
            self.send(
                M.MAVLink_sys_status_message(
                    sensors, sensors, sensors, 0, mv, ca, b.remaining_pct, 0, 0, 0, 0, 0, 0
                )
            )
        elif msgid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            self.send(self._battery_status())
        elif msgid == M.MAVLINK_MSG_ID_WIND:  # ArduPilot's: from-direction in (-180, 180]
            w = self.vehicle.wind
            direction = (w.from_deg + 180.0) % 360.0 - 180.0 if not w.calm else -180.0
            self.send(M.MAVLink_wind_message(direction, w.speed_m_s, 0.0))
        elif msgid == M.MAVLINK_MSG_ID_HEARTBEAT:
            self.send(self.heartbeat())
        elif msgid == M.MAVLINK_MSG_ID_HOME_POSITION:
            self.send(self._home_position())
        elif msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.send(self._autopilot_version())
        else:
            return False
        return True

    def _report(self, events: list[VehicleEvent]) -> None:
        for e in events:
            if e.kind == "reached":
                self.send(self._system_time(e.t_s))
                self.send(M.MAVLink_mission_item_reached_message(e.seq))
            elif e.kind == "current":
                self.send(self._mission_current())
            elif e.kind == "text":
                self.send(self._text(e.text, e.severity))
            else:  # armed, disarmed, mode: tell at once
                self.send(self.heartbeat())

    # ---- incoming messages --------------------------------------------------------------
    def _for_us(self, m: Msg) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, self.compid)

    def handle(self, m: Msg, wall_s: float) -> None:
        """React to one decoded message (garbage and foreign traffic are ignored)."""
        t = m.get_type()
        if t == "BAD_DATA" or m.get_srcSystem() == self.sysid:
            return
        if not self._heard or wall_s - self.last_gcs_wall > 2.0:
            self._heard = True  # a (new) ground station: let it see us at once
            self.send(self.heartbeat())
        self.last_gcs_wall = wall_s
        if not self._for_us(m):
            return
        src = (m.get_srcSystem(), m.get_srcComponent())
        if t.startswith("MISSION_") and t != "MISSION_SET_CURRENT":
            for out in self.server.handle(m, wall_s):
                self.send(out)
        elif t == "MISSION_SET_CURRENT":
            if self.vehicle.set_current(m.seq):
                self._report(self.vehicle.take_events())
        elif t == "COMMAND_LONG":
            p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
            self._command(m.command, p, src)
        elif t == "COMMAND_INT":
            p = (m.param1, m.param2, m.param3, m.param4, m.x / 1e7, m.y / 1e7, m.z)
            self._command(m.command, p, src)
        elif t == "SET_MODE":
            err = self.vehicle.set_mode(m.custom_mode)
            self._ack(M.MAVLINK_MSG_ID_SET_MODE, err, src)
        elif t.startswith("PARAM_"):
            self._param(m, src)
        elif t == "FILE_TRANSFER_PROTOCOL":
            self._ftp_nak(m, src)

    def _ack(self, command: int, error: str | None, src: tuple[int, int], result: int = -1) -> None:
        if result < 0:
            result = M.MAV_RESULT_ACCEPTED if error is None else M.MAV_RESULT_FAILED
        if error is not None:
            self.send(self._text(error, M.MAV_SEVERITY_WARNING))
        self.send(M.MAVLink_command_ack_message(command, result, 0, 0, src[0], src[1]))
        self._report(self.vehicle.take_events())

    def _command(self, cmd: int, p: tuple[float, ...], src: tuple[int, int]) -> None:
        v = self.vehicle
        err: str | None = None
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = as_int(p[1], 0) == 21196
            err = v.arm() if as_int(p[0], 0) == 1 else v.disarm(force)
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            if not as_int(p[0], 0) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                err = "Only custom modes are supported"
            else:
                err = v.set_mode(as_int(p[1]))
        elif cmd == M.MAV_CMD_MISSION_START:
            err = v.start_mission(max(1, as_int(p[0], 1)))
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            err = v.takeoff(p[6])
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            err = v.set_mode(M.COPTER_MODE_RTL)
        elif cmd == M.MAV_CMD_NAV_LAND:
            err = v.set_mode(M.COPTER_MODE_LAND)
        elif cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            v.change_speed(p[1])
        elif cmd == M.MAV_CMD_BATTERY_RESET:  # SITL's stand-in for a battery swap
            err = "Battery reset refused while armed" if v.armed else None
            if err is None:
                v.battery.reset(p[1] if math.isfinite(p[1]) and p[1] > 0 else 100.0)
        elif cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            err = None if v.set_current(as_int(p[0])) else "Invalid mission item"
        elif cmd in (M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            self._ack(cmd, None, src)
            self._send_stream(
                M.MAVLINK_MSG_ID_HOME_POSITION
                if cmd == M.MAV_CMD_GET_HOME_POSITION
                else M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            )
            return
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msgid = as_int(p[0])
            known = msgid in _DEFAULT_INTERVALS_S or msgid in (
                M.MAVLINK_MSG_ID_HEARTBEAT,
                M.MAVLINK_MSG_ID_HOME_POSITION,
                M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                M.MAVLINK_MSG_ID_WIND,
            )
            self._ack(cmd, None, src, M.MAV_RESULT_ACCEPTED if known else M.MAV_RESULT_UNSUPPORTED)
            if known:
                self._send_stream(msgid)
            return
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid, us = as_int(p[0]), p[1]
            if msgid not in _DEFAULT_INTERVALS_S or not math.isfinite(us):
                self._ack(cmd, None, src, M.MAV_RESULT_UNSUPPORTED)
                return
            self.intervals[msgid] = (
                -1.0 if us < 0 else _DEFAULT_INTERVALS_S[msgid] if us == 0 else us / 1e6
            )
        else:
            self._ack(cmd, None, src, M.MAV_RESULT_UNSUPPORTED)
            return
        self._ack(cmd, err, src)

    def _param_value(self, name: str) -> Msg:
        names = list(self.params)
        value, ptype = self.params[name]
        return M.MAVLink_param_value_message(
            name.encode(), value, ptype, len(names), names.index(name)
        )

    def _param(self, m: Msg, src: tuple[int, int]) -> None:
        t = m.get_type()
        names = list(self.params)
        if t == "PARAM_REQUEST_LIST":
            for name in names:
                self.send(self._param_value(name))
        elif t == "PARAM_REQUEST_READ":
            name = m.param_id if m.param_index < 0 else ""
            if 0 <= m.param_index < len(names):
                name = names[m.param_index]
            if name in self.params:
                self.send(self._param_value(name))
        elif t == "PARAM_SET" and m.param_id in self.params:
            _, ptype = self.params[m.param_id]
            self.params[m.param_id] = (m.param_value, ptype)
            self._apply_param(m.param_id, m.param_value)
            self.send(self._param_value(m.param_id))

    def _apply_param(self, name: str, value: float) -> None:
        v = self.vehicle
        if name.startswith("BATT_") and math.isfinite(value) and value >= 0:
            b = v.battery
            if name == "BATT_CAPACITY":
                b.capacity_mah = value
            elif name == "BATT_LOW_MAH":
                b.low_mah = value
            elif name == "BATT_FS_LOW_ACT":
                b.fs_low_act = int(value)
            return
        if not (math.isfinite(value) and value > 0):
            return
        if name == "WPNAV_SPEED":
            v.cruise_m_s = value / 100.0
            v.change_speed(value / 100.0)
        elif name == "WPNAV_SPEED_UP":
            v.climb_m_s = value / 100.0
        elif name == "WPNAV_RADIUS":
            v.set_radius(value / 100.0)
        elif name == "WPNAV_ACCEL":
            v.set_profile(accel_m_s2=value / 100.0)
        elif name == "WPNAV_JERK":
            v.set_profile(jerk_m_s3=value)
        elif name == "ANGLE_MAX" and value < 9000.0:
            v.set_profile(angle_max_deg=value / 100.0)
            v.profile = dataclasses.replace(v.profile, speed_cap_m_s=None)

    def _ftp_nak(self, m: Msg, src: tuple[int, int]) -> None:
        """Refuse MAVFTP (so clients fall back to the plain protocols at once)."""
        req = list(m.payload) + [0] * 12
        seq = (req[0] | (req[1] << 8)) + 1
        payload = [seq & 0xFF, (seq >> 8) & 0xFF, req[2], 129, 1, req[3], 0, 0, 0, 0, 0, 0]
        payload += [10 if req[3] == 4 else 7] + [0] * (251 - 13)  # FileNotFound / UnknownCommand
        self.send(M.MAVLink_file_transfer_protocol_message(0, src[0], src[1], payload))

    def _commit(self, items: list[WireItem]) -> None:
        """A finished upload (or a clear) becomes the vehicle's mission."""
        self.vehicle.mission = items
        if not items:
            self.vehicle.current = 0
            self.vehicle.running = False


__all__ = ["CAPABILITIES", "MODE_NAMES", "Autopilot", "as_int"]
