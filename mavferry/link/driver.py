"""The ground-side MAVLink link: a thin pymavlink driver around :mod:`mavferry.link.protocol`.

:class:`VehicleLink` is what the CLI (and ``validate``) use to talk to an
autopilot, the stub or a real ArduPilot::

    with VehicleLink.connect("udpout:127.0.0.1:14550", timeout=10) as link:
        link.upload(mission)            # MISSION_COUNT … MISSION_ACK
        link.verify(mission)            # download and compare, MavferryError if different
        link.request_telemetry(10.0)    # GLOBAL_POSITION_INT, SYSTEM_TIME, MISSION_CURRENT
        link.arm_and_start()            # GUIDED, arm (retried), AUTO, MISSION_START
        for event in link.events(idle_timeout_s=5):
            if isinstance(event, ItemReached):
                print(event.seq, event.time_s)

Vehicle time: every event carries ``time_s``, the vehicle's own clock
(``time_boot_ms`` of the latest GLOBAL_POSITION_INT / SYSTEM_TIME / any
message with that field, in seconds). MISSION_ITEM_REACHED has no time field,
so an :class:`ItemReached` takes the time of the last stamped message before
it; the stub sends a SYSTEM_TIME stamped with the exact event time right
before each MISSION_ITEM_REACHED, and a real autopilot is as exact as the
SYSTEM_TIME rate asked for with :meth:`VehicleLink.request_telemetry`.

Every wait is bounded: no heartbeat, no answer, or a refusal raises
:class:`~mavferry.core.errors.MavferryError` with ``exit_code=1`` and one line that
names the vehicle's reason. Messages from the vehicle that arrive while an
operation runs are kept, so :meth:`VehicleLink.events` misses nothing.
"""

from __future__ import annotations

import contextlib
import random
import time
from collections import deque
from collections.abc import Iterator
from types import TracebackType
from typing import Any

from mavferry.core.errors import MavferryError
from mavferry.link.protocol import (
    ClearClient,
    CommandClient,
    DownloadClient,
    Msg,
    Timing,
    Transaction,
    UploadClient,
    result_name,
)
from mavferry.link.telemetry import (
    COPTER_MODES,
    ItemReached,
    MissionCurrent,
    Position,
    StatusText,
    TelemetryEvent,
    VehicleStatus,
    mode_name,
)
from mavferry.link.urls import check_connect_url
from mavferry.mission.items import Mission, WireItem, from_wire, mavlink, same_item, to_wire


def compare_missions(expected: Mission, got: Mission) -> list[str]:
    """Differences between a mission and what the vehicle holds (seq 0 = vehicle home: skipped)."""
    if len(expected) != len(got):
        return [f"vehicle holds {len(got)} items, expected {len(expected)}"]
    out = []
    for seq, (a, b) in enumerate(zip(expected.items, got.items, strict=True)):
        if seq > 0 and not same_item(a, b):
            out.append(f"item {seq}: sent {a.name} {a}, vehicle holds {b.name} {b}")
    return out


def open_connection(url: str, source_system: int, source_component: int, timeout: float) -> Any:
    """A pymavlink connection used as the transport only: it parses and packs MAVLink 2 with
    our own :mod:`pymavlink.dialects.v20.ardupilotmega` instance, whatever mavutil's
    process-global dialect is (we never set ``MAVLINK20``, so other pymavlink users in this
    process keep the defaults they expect)."""
    from pymavlink import mavutil

    check_connect_url(url)
    try:
        # no ``dialect=`` argument: it would call mavutil.set_dialect() for the whole process
        conn = mavutil.mavlink_connection(
            url,
            source_system=source_system,
            source_component=source_component,
            retries=max(0, int(timeout) - 1),
        )
    except ValueError as exc:  # a malformed address ("udpout:host:notaport") is bad input
        raise MavferryError(f"--connect {url!r} is not a usable connection string: {exc}") from None
    except Exception as exc:
        raise MavferryError(f"cannot open {url}: {exc}", exit_code=1) from None
    conn.mav = mavlink.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = True
    return conn


class VehicleLink:
    """One ground-station link to one autopilot (see the module docstring)."""

    def __init__(
        self,
        conn: Any,
        target: tuple[int, int],
        *,
        url: str = "",
        timing: Timing | None = None,
        drop_rate: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.conn = conn
        self.target = target
        self.url = url
        self.timing = timing or Timing()
        self.drop_rate = drop_rate
        self._rng = random.Random(seed)
        self._queue: deque[TelemetryEvent] = deque(maxlen=100_000)
        self._next_heartbeat = 0.0
        self.time_s = 0.0  # vehicle time of the latest stamped message
        self.last_text = ""
        self.status: VehicleStatus | None = None
        self.retries_used = 0

    # ---- connecting -------------------------------------------------------------------------
    @classmethod
    def connect(
        cls,
        url: str,
        timeout: float = 10.0,
        *,
        source_system: int = 255,
        source_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
        timing: Timing | None = None,
        drop_rate: float = 0.0,
        seed: int = 0,
    ) -> VehicleLink:
        """Open ``url`` (pymavlink syntax) and wait for an autopilot heartbeat from compid 1."""
        conn = open_connection(url, source_system, source_component, timeout)
        link = cls(conn, (0, 0), url=url, timing=timing, drop_rate=drop_rate, seed=seed)
        try:
            link._wait_heartbeat(timeout)
        except BaseException:
            link.close()
            raise
        return link

    def _wait_heartbeat(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self._recv(min(0.1, max(0.0, deadline - time.monotonic())))
            if (
                m is not None
                and m.get_type() == "HEARTBEAT"
                and m.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
                and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID
                and m.type != mavlink.MAV_TYPE_GCS
            ):
                self.target = (m.get_srcSystem(), m.get_srcComponent())
                self._observe(m)
                return
        raise MavferryError(
            f"no heartbeat from an autopilot at {self.url} within {timeout:g} s", exit_code=1
        )

    def close(self) -> None:
        """Close the connection."""
        with contextlib.suppress(Exception):
            self.conn.close()

    def __enter__(self) -> VehicleLink:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ---- transport ----------------------------------------------------------------------------
    def _send(self, m: Msg) -> None:
        if self.drop_rate and self._rng.random() < self.drop_rate:
            return
        try:
            self.conn.mav.send(m)
        except OSError as exc:
            raise MavferryError(f"cannot send to {self.url}: {exc}", exit_code=1) from None

    def _recv(self, timeout: float) -> Msg | None:
        """One message (None on timeout); keeps our GCS heartbeat going."""
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            self._send(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
                )
            )
        try:
            m = self.conn.recv_match(blocking=True, timeout=timeout)
        except OSError as exc:
            raise MavferryError(f"link to {self.url} failed: {exc}", exit_code=1) from None
        if m is None or m.get_type() == "BAD_DATA":
            return None
        if self.drop_rate and self._rng.random() < self.drop_rate:
            return None
        return m

    def _from_target(self, m: Msg) -> bool:
        return (m.get_srcSystem(), m.get_srcComponent()) == self.target

    def _observe(self, m: Msg) -> None:
        """Track vehicle time and queue the telemetry events of a message from the target."""
        if not self._from_target(m):
            return
        t = m.get_type()
        ms = getattr(m, "time_boot_ms", None)
        if isinstance(ms, int):
            self.time_s = ms / 1000.0
        ev: TelemetryEvent | None = None
        if t == "HEARTBEAT":
            armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            ev = VehicleStatus(self.time_s, mode_name(m.custom_mode), armed, m.system_status)
            self.status = ev
        elif t == "MISSION_ITEM_REACHED":
            ev = ItemReached(self.time_s, m.seq)
        elif t == "MISSION_CURRENT":
            ev = MissionCurrent(self.time_s, m.seq, getattr(m, "total", 0))
        elif t == "GLOBAL_POSITION_INT":
            ev = Position(self.time_s, m.lat / 1e7, m.lon / 1e7, m.relative_alt / 1000.0)
        elif t == "STATUSTEXT":
            self.last_text = m.text if isinstance(m.text, str) else str(m.text)
            ev = StatusText(self.time_s, m.severity, self.last_text)
        if ev is not None:
            self._queue.append(ev)

    def run(self, machine: Transaction) -> Transaction:
        """Drive a protocol machine to its end; MavferryError (exit 1) if it fails."""
        machine.target = self.target
        machine.timing = self.timing
        for out in machine.start(time.monotonic()):
            self._send(out)
        while not machine.done:
            wait = min(0.05, max(0.0, machine.deadline - time.monotonic()))
            m = self._recv(wait)
            now = time.monotonic()
            if m is not None and self._from_target(m):
                self._observe(m)
                for out in machine.on_message(m, now):
                    self._send(out)
            for out in machine.on_tick(now):
                self._send(out)
        self.retries_used += machine.retries_used
        if machine.error is not None:
            raise MavferryError(machine.error, exit_code=1)
        return machine

    # ---- missions ---------------------------------------------------------------------------
    def upload(self, mission: Mission) -> None:
        """Upload ``mission`` (seq 0 = home)."""
        self.run(UploadClient(items=to_wire(mission)))

    def download_wire(self) -> list[WireItem]:
        """The vehicle's mission, exactly as MISSION_ITEM_INT carried it."""
        machine = self.run(DownloadClient())
        assert isinstance(machine, DownloadClient)
        return machine.received

    def download(self) -> Mission:
        """The vehicle's mission (seq 0 is the vehicle's home)."""
        items = self.download_wire()
        if not items:
            raise MavferryError("vehicle reports an empty mission (not even home)", exit_code=1)
        return from_wire(items)

    def verify(self, mission: Mission) -> Mission:
        """Download and compare with ``mission``; MavferryError naming the first differences."""
        got = self.download()
        diffs = compare_missions(mission, got)
        if diffs:
            raise MavferryError("verify failed: " + "; ".join(diffs[:3]), exit_code=1)
        return got

    def clear(self) -> None:
        """MISSION_CLEAR_ALL."""
        self.run(ClearClient())

    # ---- commands ---------------------------------------------------------------------------
    def command(self, command: int, *params: float) -> None:
        """COMMAND_LONG until ACCEPTED; MavferryError naming the result and the vehicle's text."""
        self.last_text = ""
        try:
            self.run(CommandClient(command=command, params=tuple(params)))
        except MavferryError as exc:
            text = f" ({self.last_text})" if self.last_text else ""
            raise MavferryError(f"{exc}{text}", exit_code=1) from None

    def set_mode(self, mode: str) -> None:
        """Switch to an ArduCopter mode by name (DO_SET_MODE)."""
        self.command(
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            COPTER_MODES[mode],
        )

    def arm(self, timeout: float = 60.0) -> None:
        """Arm, retrying once a second while the vehicle refuses (pre-arm checks settling)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                return
            except MavferryError as exc:
                if time.monotonic() + 1.0 > deadline:
                    raise MavferryError(
                        f"vehicle would not arm within {timeout:g} s: {exc}", exit_code=1
                    ) from None
            self.pump(1.0)

    def arm_and_start(self, timeout: float = 60.0) -> None:
        """GUIDED, arm (retried until ``timeout``), AUTO, MAV_CMD_MISSION_START."""
        self.set_mode("GUIDED")
        self.arm(timeout)
        self.set_mode("AUTO")
        self.command(mavlink.MAV_CMD_MISSION_START, 0, 0)

    def request_telemetry(self, rate_hz: float = 4.0) -> None:
        """Ask for GLOBAL_POSITION_INT, SYSTEM_TIME and MISSION_CURRENT at ``rate_hz``."""
        for msgid in (
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
            mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
        ):
            self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / rate_hz)

    # ---- telemetry --------------------------------------------------------------------------
    def pump(self, timeout: float) -> None:
        """Read (and queue events) for ``timeout`` seconds, keeping our heartbeat going."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            m = self._recv(min(0.05, left))
            if m is not None:
                self._observe(m)

    def poll(self, timeout: float) -> list[TelemetryEvent]:
        """Read for ``timeout`` seconds; return (and take) every event queued so far."""
        self.pump(timeout)
        out = list(self._queue)
        self._queue.clear()
        return out

    def events(self, idle_timeout_s: float = 5.0) -> Iterator[TelemetryEvent]:
        """Telemetry events as they arrive; ends (MavferryError) after ``idle_timeout_s`` of silence."""
        last = time.monotonic()
        while True:
            while self._queue:
                last = time.monotonic()
                yield self._queue.popleft()
            m = self._recv(0.05)
            if m is not None and self._from_target(m):
                last = time.monotonic()
                self._observe(m)
            elif time.monotonic() - last > idle_timeout_s:
                raise MavferryError(
                    f"the vehicle at {self.url} went silent for {idle_timeout_s:g} s",
                    exit_code=1,
                )


__all__ = [
    "COPTER_MODES",
    "ItemReached",
    "MissionCurrent",
    "Position",
    "StatusText",
    "TelemetryEvent",
    "VehicleLink",
    "VehicleStatus",
    "compare_missions",
    "mode_name",
    "result_name",
]
