"""The flight model: an event-exact, constant-velocity copter on WGS84 geodesics.

Time only moves through :meth:`Vehicle.advance_to`. Inside one call the model
jumps from step end to step end, so every arrival and every
MISSION_ITEM_REACHED is stamped with its exact simulated time, whatever the
size of the call's time step (that is what makes ``--speedup 0`` exact).

Behaviour, ArduCopter-like where a ground station can see it:

* Legs fly the geodesic from where the vehicle is at constant ground speed
  while the altitude moves at the climb rate; a waypoint is reached when the
  horizontal distance left is within ``WPNAV_RADIUS`` (like ArduCopter, item
  param2 is ignored) and the altitude is reached. The vehicle keeps closing on
  the exact point while it holds for param1 seconds, truncated to whole seconds
  as ArduCopter stores it.
* MISSION_ITEM_REACHED is sent when an item *completes* (after its hold), as
  ArduCopter does; DO_JUMP sends none; when several items complete at the same
  instant only the last one is reported (ArduCopter's deferred message, which
  is why a NAV_TAKEOFF followed by DO_CHANGE_SPEED shows only the latter).
* DO_JUMP: param1 target seq, param2 repeat count (-1 forever): it jumps while
  it has jumped fewer than param2 times, so the section is flown param2 + 1
  times. Counters reset when a mission is started.
* RTL flies home at the current altitude and descends; RTL and LAND complete
  (and report) at touchdown, then the vehicle disarms.
* Home is overwritten with the vehicle's position at arming.

``kinematics="multicopter"`` (``sitl-stub --kinematics multicopter``) flies each
leg with :mod:`mavferry.core.vehicle` through :meth:`mavferry.timing.flight.FlightModel.leg`,
the rule the planner's timeline uses: the speed is capped by the profile
(ANGLE_MAX), a waypoint without a hold followed by a NAV_WAYPOINT (looked up
through DO items and DO_JUMPs, as ArduPilot's next-command look-ahead) is
flown through and reported reached at the 45 %/55 % split of its corner cost;
otherwise the vehicle stops there (F), holds, and restarts (S0 + yaw). The
speed along the leg ramps so that the leg takes exactly the model's time. The
take-off takes the profile's take-off time; descents stay at the climb rate.
"""

from __future__ import annotations

import dataclasses
import math

from mavferry.core.geo import inverse
from mavferry.core.vehicle import Kinematics, VehicleProfile
from mavferry.core.wind import CALM, Wind
from mavferry.mission.items import WireItem, mavlink
from mavferry.timing.legs import FlightState
from mavferry.timing.wind import air_speed_m_s, hover_power_w, wind_factor
from sitl_stub.battery import MAX_PIECE_S, Battery, gauss_points
from sitl_stub.motion import Motion, Step, VehicleEvent
from sitl_stub.multicopter import multicopter_leg

#: ArduCopter custom mode numbers by name.
MODES: dict[str, int] = {
    "STABILIZE": mavlink.COPTER_MODE_STABILIZE,
    "ALT_HOLD": mavlink.COPTER_MODE_ALT_HOLD,
    "AUTO": mavlink.COPTER_MODE_AUTO,
    "GUIDED": mavlink.COPTER_MODE_GUIDED,
    "LOITER": mavlink.COPTER_MODE_LOITER,
    "RTL": mavlink.COPTER_MODE_RTL,
    "LAND": mavlink.COPTER_MODE_LAND,
    "BRAKE": mavlink.COPTER_MODE_BRAKE,
    "POSHOLD": mavlink.COPTER_MODE_POSHOLD,
}
MODE_NAMES = {v: k for k, v in MODES.items()}
_NOT_ARMABLE = {mavlink.COPTER_MODE_AUTO, mavlink.COPTER_MODE_RTL, mavlink.COPTER_MODE_LAND}
_RELATIVE_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}
_MAX_INSTANT_ITEMS = 256  # items started at one instant before we call it a DO_JUMP loop


def _finite(x: float, default: float = 0.0) -> float:
    return x if math.isfinite(x) else default


class Vehicle:
    """A copter's state and its mission executor (see the module docstring)."""

    def __init__(
        self,
        home_lat: float,
        home_lon: float,
        home_alt_amsl: float,
        *,
        speed_m_s: float,
        climb_m_s: float,
        radius_m: float = 2.0,
        prearm_s: float = 0.0,
        kinematics: Kinematics = "constant",
        profile: VehicleProfile | None = None,
        wind: Wind = CALM,
    ) -> None:
        self.t = 0.0
        self.wind = wind
        """The steady wind it flies in (``--wind``, issue 23): legs by the planner's wind law,
        the battery at air speed (mavferry.timing.wind)."""
        self.home = (home_lat, home_lon, home_alt_amsl)
        self.home_amsl = home_alt_amsl
        self.cruise_m_s = speed_m_s
        self.speed_m_s = speed_m_s
        self.climb_m_s = climb_m_s
        self.radius_m = radius_m
        self.prearm_s = prearm_s
        self.armed = False
        self.mode = mavlink.COPTER_MODE_STABILIZE
        self.mission: list[WireItem] = []
        self.current = 0
        self.running = False  # executing the mission (AUTO and started)
        self.jumps: dict[int, int] = {}
        self._motion = Motion(0.0, home_lat, home_lon, 0.0, 0.0, 0.0, 0.0, 0.0, climb_m_s)
        self._steps: list[Step] = []
        self._step_end = math.inf
        self._task: str = ""  # "item", "rtl", "land", "takeoff" or "" (hold)
        self._events: list[VehicleEvent] = []
        self.kinematics: Kinematics = kinematics
        self.profile = profile or VehicleProfile(radius_m=radius_m, climb_m_s=climb_m_s)
        self._flight = FlightState()
        self._leg_end: FlightState | None = None
        self.battery = Battery(self.profile)
        self._drained_to = 0.0
        self._step_power_w: float | None = None  # None: level flight, P(v(t))

    # ---- state a ground station sees -------------------------------------------------
    def position(self) -> tuple[float, float, float]:
        """(lat, lon, altitude above home in m) now."""
        return self._motion.at(self.t)

    def velocity(self) -> tuple[float, float, float]:
        """(north, east, down) in m/s now."""
        m = self._motion
        v = m.speed_at(self.t)
        north, east = v * math.cos(math.radians(m.az_deg)), v * math.sin(math.radians(m.az_deg))
        dz = m.alt1 - m.alt0
        climbing = m.climb * (self.t - m.t0) < abs(dz)
        return north, east, -math.copysign(m.climb, dz) if climbing else 0.0

    def heading_deg(self) -> float:
        """Heading of the current leg, 0..360."""
        return self._motion.az_deg % 360.0

    @property
    def flying(self) -> bool:
        """Airborne or with a task under way."""
        return self.position()[2] > 0.01 or bool(self._steps)

    @property
    def busy(self) -> bool:
        """True when simulated time has anything to do (for ``--speedup 0``)."""
        return self.armed and bool(self._steps)

    def home_item(self) -> WireItem:
        """Seq 0 as ArduPilot reports it: the home position, frame GLOBAL, alt AMSL."""
        lat, lon, alt = self.home
        return WireItem(
            0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
            0.0, 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), alt,
        )  # fmt: skip

    # ---- commands ----------------------------------------------------------------------
    def arm(self) -> str | None:
        """Arm; return why not (a PreArm/Arm text) or None when armed."""
        if self.armed:
            return None
        if self.t < self.prearm_s:
            return "PreArm: EKF attitude is bad (waiting for pre-arm checks)"
        if self.mode in _NOT_ARMABLE:
            return "Arm: Mode not armable"
        if self.battery.failsafe or self.battery.crashed:
            return "PreArm: Battery 1 low: swap it (MAV_CMD_BATTERY_RESET)"
        lat, lon, alt = self.position()
        self.home = (lat, lon, self.home_amsl + alt)
        self.armed = True
        self.jumps = {}
        self._emit("armed")
        return None

    def disarm(self, force: bool = False) -> str | None:
        """Disarm; refused in flight unless ``force``."""
        if self.armed and self.flying and not force:
            return "Disarm: vehicle is flying"
        if self.armed:
            self.armed = False
            self.running = False
            self._set_steps([], "")
            self._emit("disarmed")
        return None

    def set_mode(self, mode: int) -> str | None:
        """Switch flight mode; return why not, or None."""
        if mode not in MODE_NAMES:
            return f"unknown mode {mode}"
        self.mode = mode
        self.running = False
        self._emit("mode")
        if mode == mavlink.COPTER_MODE_AUTO:
            if self.armed and self.flying and len(self.mission) > 1:  # resume, counters kept
                self.running = True
                self._start_item(max(1, self.current))
        elif mode == mavlink.COPTER_MODE_RTL:
            self._rtl("rtl")
        elif mode == mavlink.COPTER_MODE_LAND:
            self._set_steps([Step("land")], "land")
        else:
            self._set_steps([], "")  # hold position
        return None

    def start_mission(self, first: int = 1) -> str | None:
        """MAV_CMD_MISSION_START: needs AUTO and armed."""
        if self.mode != mavlink.COPTER_MODE_AUTO or not self.armed:
            return "Mission start needs AUTO mode and an armed vehicle"
        if len(self.mission) < 2:
            return "Mission is empty"
        self.jumps = {}
        self.running = True
        self._start_item(max(1, first))
        return None

    def takeoff(self, alt_m: float) -> str | None:
        """NAV_TAKEOFF as a command: GUIDED, armed, to ``alt_m`` above home."""
        if not self.armed or self.mode != mavlink.COPTER_MODE_GUIDED:
            return "Takeoff needs GUIDED mode and an armed vehicle"
        lat, lon, _ = self.position()
        self._set_steps([Step("takeoff", lat, lon, max(0.0, _finite(alt_m)))], "takeoff")
        return None

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT; restarts that item when the mission is running."""
        if not 0 <= seq < len(self.mission):
            return False
        if self.running:
            self._start_item(max(1, seq))
        else:
            self.current = seq
            self._emit("current", seq=seq)
        return True

    def change_speed(self, speed_m_s: float) -> None:
        """DO_CHANGE_SPEED (ignores non-positive and non-finite speeds)."""
        if math.isfinite(speed_m_s) and speed_m_s > 0:
            self.speed_m_s = speed_m_s
            if self._steps and self._steps[0].kind == "goto":
                if self._motion.moving(self.t):  # flying: no head cost left to pay
                    self._flight = FlightState(False, self._motion.az_deg, None)
                self._begin_step()  # re-plan the leg from here at the new speed

    def set_radius(self, radius_m: float) -> None:
        """WPNAV_RADIUS (m): the acceptance radius and the multicopter corner cut."""
        self.radius_m = radius_m
        self.profile = dataclasses.replace(self.profile, radius_m=radius_m)

    def set_profile(self, **changes: float) -> None:
        """Change multicopter profile fields (WPNAV_ACCEL, WPNAV_JERK, ANGLE_MAX)."""
        self.profile = dataclasses.replace(self.profile, **changes)

    # ---- time ---------------------------------------------------------------------------
    def advance_to(self, t_end: float) -> list[VehicleEvent]:
        """Run the model to ``t_end`` and return the events that happened, in order."""
        while True:
            fired = self._drain_to(min(self._step_end, t_end))
            if fired is not None:  # the battery failsafe or an empty pack, mid-step
                self.t = max(self.t, fired[0])
                self._battery_event(fired[1])
            elif self._steps and self._step_end <= t_end:
                self.t = max(self.t, self._step_end)
                self._finish_step()
            else:
                break
        self.t = max(self.t, t_end)
        events, self._events = self._events, []
        return events

    def take_events(self) -> list[VehicleEvent]:
        """Events raised by commands since the last call."""
        events, self._events = self._events, []
        return events

    # ---- battery (sitl_stub.battery) -------------------------------------------------
    def _drain_to(self, t1: float) -> tuple[float, str] | None:
        """Draw the battery from where it was drained to ``t1``, piece by piece; the time and
        kind of a battery event when one fires on the way."""
        b = self.battery
        while self._drained_to < t1 - 1e-9:
            a = self._drained_to
            z = min(t1, a + MAX_PIECE_S)
            self._draw(a, z)
            self._drained_to = z
            event = b.check() if self.armed else None
            if event is not None:
                return z, event
        return None

    def _draw(self, a: float, z: float) -> None:
        b, dt = self.battery, z - a
        if not self.armed:
            b.draw(0.0, dt)
        elif self._steps and self._step_power_w is not None:
            b.draw(self._step_power_w, dt)
        elif self._steps:  # level flight: the instantaneous speed of the leg's profile
            m = self._motion
            t0, t1, t2 = gauss_points(a, z)
            speeds = (m.speed_at(t0), m.speed_at(t1), m.speed_at(t2))
            if not self.wind.calm:
                air = [air_speed_m_s(v, self.wind, m.az_deg) for v in speeds]
                speeds = (air[0], air[1], air[2])
            b.draw_speeds(speeds, dt)
        else:  # holding position: hover in the air, idle on the ground
            airborne = self._motion.at(a)[2] > 0.01
            b.draw(hover_power_w(b.profile, self.wind) if airborne else 0.0, dt)

    def _step_power(self, step: Step, alt_m: float) -> float | None:
        """Power of a step that is not level flight, spread over its duration (W)."""
        p = self.battery.profile
        duration = self._step_end - self.t
        if step.kind == "hold":
            return hover_power_w(p, self.wind) if alt_m > 0.01 else 0.0
        if step.kind == "takeoff" or (step.kind == "land" and alt_m > 0):
            if duration <= 0 or not math.isfinite(duration):
                return 0.0
            if step.kind == "takeoff":
                energy = p.takeoff_energy_j(max(0.0, step.alt - alt_m))
            elif self._task == "rtl" or self._rtl_item():
                energy = p.rtl_end_energy_j(alt_m)
            else:
                energy = p.land_energy_j(alt_m)
            return energy * wind_factor(p, self.wind) / duration
        return None if step.kind == "goto" else 0.0

    def _rtl_item(self) -> bool:
        item = self.mission[self.current] if self.current < len(self.mission) else None
        return (
            self._task == "item"
            and item is not None
            and item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
        )

    def _battery_event(self, kind: str) -> None:
        if kind == "crash":
            self.text("Crash: Disarming (battery empty)", mavlink.MAV_SEVERITY_CRITICAL)
            lat, lon, _ = self.position()
            self.running = False
            self.disarm(force=True)
            self._motion = Motion(self.t, lat, lon, 0.0, self._motion.az_deg, 0.0, 0.0, 0.0, 1.0)
            return
        b = self.battery
        self.text(
            f"Battery 1 is low {b.voltage_v:.2f}V used {b.consumed_mah:.0f} mAh",
            mavlink.MAV_SEVERITY_CRITICAL,
        )
        self.text("Battery Failsafe", mavlink.MAV_SEVERITY_CRITICAL)
        if self.flying and b.fs_low_act in (1, 2):
            self.set_mode(
                mavlink.COPTER_MODE_RTL if b.fs_low_act == 2 else mavlink.COPTER_MODE_LAND
            )

    # ---- internals ----------------------------------------------------------------------
    def _emit(self, kind: str, **kw: int | str) -> None:
        if kind == "reached":  # ArduPilot's deferred message keeps only the latest
            self._events = [e for e in self._events if e.kind != "reached" or e.t_s != self.t]
        self._events.append(VehicleEvent(self.t, kind, **kw))  # type: ignore[arg-type]

    def text(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT."""
        self._emit("text", text=text, severity=severity)

    def _set_steps(self, steps: list[Step], task: str) -> None:
        lat, lon, alt = self.position()
        self._motion = Motion(self.t, lat, lon, alt, self._motion.az_deg, 0.0, alt, 0.0, 1.0)
        self._steps, self._task = steps, task
        if task != "item":  # a mode change or a command: the vehicle starts from a stop
            self._flight = FlightState()
        if steps:
            self._begin_step()
        else:
            self._step_end = math.inf

    def _begin_step(self) -> None:
        step = self._steps[0]
        lat, lon, alt = self.position()
        if step.kind in ("goto", "takeoff") and self.kinematics == "multicopter":
            self._motion, total, self._leg_end = multicopter_leg(
                self.t, self.profile, self._flight, step, (lat, lon, alt),
                prev_az_deg=self._motion.az_deg, speed_m_s=self.speed_m_s,
                climb_m_s=self.climb_m_s, wind=self.wind,
            )  # fmt: skip
            self._step_end = self.t + total
        elif step.kind in ("goto", "takeoff"):
            az, _, dist = inverse(lat, lon, step.lat, step.lon)
            if dist < 1e-6:
                az = self._motion.az_deg
            self._motion = Motion(
                self.t, lat, lon, alt, az, dist, step.alt, self.speed_m_s, self.climb_m_s
            )
            self._step_end = self.t + self._motion.duration(step.radius)
        elif step.kind == "hold":
            self._step_end = self.t + max(0.0, step.hold_s)
        else:  # land: descend where we are
            self._motion = Motion(
                self.t, lat, lon, alt, self._motion.az_deg, 0.0, 0.0, 0.0, self.climb_m_s
            )
            self._step_end = self.t + self._motion.duration()
        self._step_power_w = self._step_power(step, alt)

    def _finish_step(self) -> None:
        if self._leg_end is not None and self._steps[0].kind in ("goto", "takeoff"):
            self._flight, self._leg_end = self._leg_end, None
        self._steps.pop(0)
        if self._steps:
            self._begin_step()
            return
        self._step_end = math.inf
        task, self._task = self._task, ""
        if task in ("rtl", "land") or (task == "item" and self._landed_item()):
            self.text("Land complete")
            if self.running:
                self._complete_item()
            self.running = False
            self.disarm(force=True)
        elif task == "item" and self.running:
            self._complete_item()

    def _landed_item(self) -> bool:
        item = self.mission[self.current] if self.current < len(self.mission) else None
        return item is not None and item.command in (
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
            mavlink.MAV_CMD_NAV_LAND,
        )

    def _complete_item(self) -> None:
        seq = self.current
        self.text(f"Reached command #{seq}")
        self._emit("reached", seq=seq)
        self._start_item(seq + 1)

    def _rtl(self, task: str) -> None:
        self._flight = FlightState(True, self._flight.arrival_az_deg)  # RTL starts from a stop
        lat, lon, _ = self.home
        alt = self.position()[2]
        self._set_steps([Step("goto", lat, lon, alt, radius=self.radius_m), Step("land")], task)

    def _target_alt(self, item: WireItem) -> float:
        z = _finite(item.z, self.position()[2])
        return z if item.frame in _RELATIVE_FRAMES else z - self.home_amsl

    def _start_item(self, seq: int) -> None:
        """Start item ``seq``, running DO items (and skips) at once, until a NAV item flies."""
        for _ in range(_MAX_INSTANT_ITEMS):
            if seq >= len(self.mission):
                self.running = False
                self.text("Mission complete")
                self._set_steps([], "")
                if not self.flying:
                    self.disarm()
                return
            item = self.mission[seq]
            self.current = seq
            self._emit("current", seq=seq)
            cmd = item.command
            if cmd in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME):
                lat, lon, _ = self.position()
                if item.x != 0 or item.y != 0:
                    lat, lon = item.x / 1e7, item.y / 1e7
                # ArduCopter ignores param2 (it uses WPNAV_RADIUS) and keeps the hold in
                # whole seconds (a uint16): a fractional hold is truncated.
                r = self.radius_m if cmd == mavlink.MAV_CMD_NAV_WAYPOINT else 0.0
                hold = float(math.floor(min(65535.0, max(0.0, _finite(item.param1)))))
                nxt = self._next_nav(seq) if cmd == mavlink.MAV_CMD_NAV_WAYPOINT else None
                through = hold == 0 and nxt is not None
                nwp = (nxt.x / 1e7, nxt.y / 1e7) if through and nxt is not None else None
                steps = [Step("goto", lat, lon, self._target_alt(item), r, hold, nwp)]
                if hold > 0:
                    steps.append(Step("hold", hold_s=hold))
                self._set_steps(steps, "item")
                return
            if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
                lat, lon, alt = self.position()
                target = max(alt, self._target_alt(item))
                if target - alt > 1e-9:
                    self._set_steps([Step("takeoff", lat, lon, target)], "item")
                    return
                self._emit("reached", seq=seq)
                seq += 1
            elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._rtl("item")
                return
            elif cmd == mavlink.MAV_CMD_NAV_LAND:
                steps = [Step("land")]
                self._flight = FlightState(True, self._flight.arrival_az_deg)
                if item.x != 0 or item.y != 0:
                    alt = self.position()[2]
                    steps.insert(0, Step("goto", item.x / 1e7, item.y / 1e7, alt, self.radius_m))
                self._set_steps(steps, "item")
                return
            elif cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
                self.change_speed(_finite(item.param2, -1.0))
                self._emit("reached", seq=seq)
                seq += 1
            elif cmd == mavlink.MAV_CMD_DO_JUMP:
                seq = self._jump(seq, item)
            else:
                self.text(
                    f"Skipping unsupported command {cmd} at #{seq}", mavlink.MAV_SEVERITY_WARNING
                )
                seq += 1
        self.running = False
        self._set_steps([], "")
        self.text("Mission stopped: DO_JUMP loop without a NAV command", mavlink.MAV_SEVERITY_ERROR)

    def _next_nav(self, seq: int) -> WireItem | None:
        """The NAV_WAYPOINT (with a position) flown after ``seq``, looking through DO items
        and DO_JUMPs without counting the jumps; None when the next NAV is anything else."""
        saved = dict(self.jumps)
        try:
            k = seq + 1
            for _ in range(_MAX_INSTANT_ITEMS):
                if k >= len(self.mission):
                    return None
                item = self.mission[k]
                if item.command == mavlink.MAV_CMD_DO_JUMP:
                    k = self._jump(k, item, quiet=True)
                elif item.command < mavlink.MAV_CMD_NAV_LAST:
                    ok = item.command == mavlink.MAV_CMD_NAV_WAYPOINT and (item.x or item.y)
                    return item if ok else None
                else:
                    k += 1
            return None
        finally:
            self.jumps = saved

    def _jump(self, seq: int, item: WireItem, *, quiet: bool = False) -> int:
        """The next seq after DO_JUMP ``item`` at ``seq`` (ArduPilot repeat semantics)."""
        target = int(_finite(item.param1, -1.0)) if abs(_finite(item.param1)) < 1e9 else -1
        repeat = int(_finite(item.param2)) if abs(_finite(item.param2)) < 1e9 else 0
        if not 1 <= target < len(self.mission) or target == seq:
            if not quiet:
                self.text(f"Bad DO_JUMP target {target} at #{seq}", mavlink.MAV_SEVERITY_WARNING)
            return seq + 1
        done = self.jumps.get(seq, 0)
        if repeat < 0 or done < repeat:
            if repeat >= 0:
                self.jumps[seq] = done + 1
            return target
        return seq + 1


__all__ = ["MODES", "MODE_NAMES", "Motion", "Step", "Vehicle", "VehicleEvent"]
