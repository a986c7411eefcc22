"""The ground-side MAVLink link: a thin pymavlink driver around :mod:`mavferry.link.protocol`.

:class:`VehicleLink` is what the CLI (and ``validate``) use to talk to an
autopilot, the stub or a real ArduPilot::

    with VehicleLink.connect("udpout:127.0.0.1:14550", timeout=10) as link:
        link.upload(mission)            # MISSION_COUNT … MISSION_ACK
        link.verify(mission)            # download, compare after its storage rules (link.normalise)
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
import math
import random
import socket
import time
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

from mavferry.core.errors import MavferryError
from mavferry.link.normalise import autopilot_kind, compare_missions, version_text
from mavferry.link.protocol import (
    Backoff,
    ClearClient,
    CommandClient,
    DownloadClient,
    Msg,
    ParamReadClient,
    Timing,
    Transaction,
    UploadClient,
    transient_reason,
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
from mavferry.link.urls import check_connect_url, check_listen_port_free
from mavferry.mission import fence
from mavferry.mission.items import Mission, MissionItem, WireItem, from_wire, mavlink, to_wire


def open_connection(url: str, source_system: int, source_component: int, timeout: float) -> Any:
    """A pymavlink connection used as the transport only: it parses and packs MAVLink 2 with
    our own :mod:`pymavlink.dialects.v20.ardupilotmega` instance, whatever mavutil's
    process-global dialect is (we never set ``MAVLINK20``, so other pymavlink users in this
    process keep the defaults they expect)."""
    from pymavlink import mavutil

    check_connect_url(url)
    check_listen_port_free(url)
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
    _widen_udp_receive_buffer(conn)
    if hasattr(conn, "handle_eof"):
        # pymavlink's TCP client prints "EOF on TCP socket" to stdout on every read after the
        # peer closed (a SITL that died) and carries on: a dead link would spam stdout (and a
        # --json document) until the idle timeout. A closed connection is a failed link.
        def closed() -> None:
            raise MavferryError(f"the autopilot at {url} closed the connection", exit_code=1)

        conn.handle_eof = closed
        conn.handle_disconnect = closed
    return conn


#: Receive buffer asked for on a UDP link (bytes; the kernel caps it at net.core.rmem_max).
UDP_RECEIVE_BUFFER_B = 4 * 1024 * 1024


def _widen_udp_receive_buffer(conn: Any) -> None:
    """A larger receive buffer on a UDP link's socket (best effort). The default (~208 KiB on
    Linux) overflows when a ground station reads K fast stubs in turn and one read waits (a
    garbage collection, a busy machine): the datagrams past the buffer are lost, and with
    them MISSION_ITEM_REACHED, so a fleet flight ended 'reached 68 of 96 cycle waypoints'
    although the vehicles flew every one."""
    sock = getattr(conn, "port", None)
    if isinstance(sock, socket.socket) and sock.type == socket.SOCK_DGRAM:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_B)


class LinkSilent(MavferryError):
    """Nothing came from the vehicle for the link's ``silence_s`` (exit 1)."""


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
        self.battery: tuple[float, float, int] | None = None
        """Latest BATTERY_STATUS: (energy_consumed Wh, current_consumed mAh, remaining %);
        energy is NaN where the vehicle does not report it (-1)."""
        self.wind: tuple[float, float] | None = None
        """Latest WIND (ArduPilot): (direction it blows from, deg in (-180, 180]; speed m/s)."""
        self.fence_breach_count = 0
        """FENCE_STATUS.breach_count, the highest seen (ArduPilot counts breaches since boot)."""
        self.retries_used = 0
        self.rtt_s: float | None = None  # observed round trip of mission exchanges (s)
        self.backoff = Backoff()
        self.link_up_at = time.monotonic()
        self.autopilot = mavlink.MAV_AUTOPILOT_INVALID  # HEARTBEAT autopilot of the target
        self.vehicle_type = mavlink.MAV_TYPE_GENERIC  # HEARTBEAT type of the target
        self.version: str | None = None  # AUTOPILOT_VERSION, once identify() got it
        self.attempts: list[str] = []  # why each retried operation was retried (latest op)
        self.silence_s = math.inf
        """An exchange gives up once nothing at all (heartbeats included) came from the
        vehicle for this long: :meth:`connect` sets it to its ``timeout``."""
        self.last_heard = time.monotonic()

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
        link.silence_s = timeout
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
                self.autopilot, self.vehicle_type = m.autopilot, m.type
                self.link_up_at = time.monotonic()
                self._observe(m)
                return
        raise MavferryError(
            f"no heartbeat from an autopilot at {self.url} within {timeout:g} s", exit_code=1
        )

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.conn.close()

    def __enter__(self) -> VehicleLink:
        return self

    def __exit__(self, *_: object) -> None:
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
        if self._from_target(m):
            self.last_heard = time.monotonic()
        return m

    def _check_heard(self, doing: str) -> None:
        """:class:`LinkSilent` once nothing came from the vehicle for :attr:`silence_s`: a
        vehicle that stopped (killed, rebooting, out of range) is not retried for minutes."""
        quiet = time.monotonic() - self.last_heard
        if quiet > self.silence_s:
            raise LinkSilent(
                f"the vehicle at {self.url} went silent during {doing}: nothing heard "
                f"(heartbeats included) for {quiet:.1f} s (--timeout-s {self.silence_s:g})",
                exit_code=1,
            )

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
        elif t == "FENCE_STATUS":  # ArduPilot streams it while a fence is enabled
            self.fence_breach_count = max(self.fence_breach_count, int(m.breach_count))
        elif t == "AUTOPILOT_VERSION":
            self.version = version_text(m.flight_sw_version)
        elif t == "BATTERY_STATUS":
            wh = m.energy_consumed / 36.0 if m.energy_consumed >= 0 else math.nan
            self.battery = (wh, float(m.current_consumed), int(m.battery_remaining))
        elif t == "WIND":
            self.wind = (float(m.direction), float(m.speed))
        elif t == "STATUSTEXT":
            self.last_text = m.text if isinstance(m.text, str) else str(m.text)
            ev = StatusText(self.time_s, m.severity, self.last_text)
        if ev is not None:
            self._queue.append(ev)

    def run(self, machine: Transaction) -> Transaction:
        """Drive a protocol machine to its end; MavferryError (exit 1) if it fails."""
        machine.target = self.target
        machine.timing = self.timing
        if machine.rtt_s is None:
            machine.rtt_s = self.rtt_s  # what earlier exchanges on this link measured
        for out in machine.start(time.monotonic()):
            self._send(out)
        doing = f"the {type(machine).__name__.removesuffix('Client').lower()} exchange"
        while not machine.done:
            self._check_heard(doing)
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
        self.rtt_s = machine.rtt_s
        if machine.error is not None:
            raise MavferryError(machine.error, exit_code=1)
        return machine

    # ---- identity ---------------------------------------------------------------------------
    @property
    def kind(self) -> str:
        """The storage rules verification allows for (:func:`~mavferry.link.normalise.autopilot_kind`)."""
        return autopilot_kind(self.autopilot, self.vehicle_type)

    def describe(self) -> str:
        """``ArduPilot 4.7.0-dev quadrotor (sysid 1)``-style one-liner of the target."""
        ap = mavlink.enums["MAV_AUTOPILOT"].get(self.autopilot)
        ty = mavlink.enums["MAV_TYPE"].get(self.vehicle_type)
        ap_name = (ap.name.removeprefix("MAV_AUTOPILOT_") if ap else str(self.autopilot)).lower()
        ap_name = {"ardupilotmega": "ArduPilot"}.get(ap_name, ap_name)
        ty_name = (ty.name.removeprefix("MAV_TYPE_") if ty else str(self.vehicle_type)).lower()
        version = f" {self.version}" if self.version else ""
        return f"{ap_name}{version} {ty_name} (sysid {self.target[0]})"

    def identify(self, timeout: float = 2.0) -> str | None:
        """Ask for AUTOPILOT_VERSION (REQUEST_MESSAGE, twice at most, the ACK not waited for);
        its flight software version, or None if none came within ``timeout``."""
        msg = mavlink.MAVLink_command_long_message(
            *self.target, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        deadline = time.monotonic() + timeout
        resend = time.monotonic() + timeout / 2
        self._send(msg)
        while self.version is None and time.monotonic() < deadline:
            if time.monotonic() >= resend:
                resend = deadline
                self._send(msg)
            m = self._recv(0.05)
            if m is not None and self._from_target(m):
                self._observe(m)
        return self.version

    # ---- missions ---------------------------------------------------------------------------
    def _retrying(self, make: Callable[[], Transaction]) -> Transaction:
        """Run the machine ``make()`` builds; after a transient failure (timeout, DENIED,
        NO_SPACE at boot) wait the next back-off delay and start a fresh one. The final
        error names the reason and the attempts."""
        self.attempts = []
        delays = list(self.backoff.delays_s)
        t0 = time.monotonic()
        while True:
            machine = make()
            try:
                return self.run(machine)
            except LinkSilent:
                raise
            except MavferryError as exc:
                why = transient_reason(machine, time.monotonic() - self.link_up_at, self.backoff)
                if why is None or not delays:
                    if self.attempts:
                        n = len(self.attempts) + 1
                        raise MavferryError(
                            f"{exc} ({n} attempts over {time.monotonic() - t0:.1f} s; "
                            f"retried for: {', '.join(dict.fromkeys(self.attempts))})",
                            exit_code=1,
                        ) from None
                    raise
                self.attempts.append(why)
                self.pump(delays.pop(0))
                self._check_heard("a retry's back-off")

    def upload(self, mission: Mission) -> None:
        """Upload ``mission`` (seq 0 = home), retried with back-off on a transient refusal."""
        items = to_wire(mission)
        self._retrying(lambda: UploadClient(items=items))

    def download_wire(self) -> list[WireItem]:
        """The vehicle's mission, exactly as MISSION_ITEM_INT carried it."""
        machine = self._retrying(DownloadClient)
        assert isinstance(machine, DownloadClient)
        return machine.received

    def download(self) -> Mission:
        """The vehicle's mission (seq 0 is the vehicle's home)."""
        items = self.download_wire()
        if not items:
            raise MavferryError(
                "the vehicle holds no mission (MISSION_COUNT 0, not even home: ArduPilot "
                "after MISSION_CLEAR_ALL)",
                exit_code=1,
            )
        return from_wire(items)

    def verify(self, mission: Mission) -> Mission:
        """Download and compare with ``mission`` after the storage rules of this autopilot
        (:attr:`kind`); MavferryError naming the first differences, item and field."""
        got = self.download()
        diffs = compare_missions(mission, got, self.kind)
        if diffs:
            more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
            raise MavferryError(
                f"verify failed ({self.kind} comparison): " + "; ".join(diffs[:3]) + more,
                exit_code=1,
            )
        return got

    # ---- the fence (issue 24): mission_type FENCE over the same protocol ---------------------
    def upload_fence(self, items: tuple[MissionItem, ...]) -> None:
        """Upload fence items (:mod:`mavferry.mission.fence`) with mission_type FENCE."""
        wire = fence.to_wire(items)
        self._retrying(lambda: UploadClient(items=wire, mission_type=fence.FENCE))

    def download_fence(self) -> tuple[MissionItem, ...]:
        """The vehicle's fence items (mission_type FENCE)."""
        machine = self._retrying(lambda: DownloadClient(mission_type=fence.FENCE))
        assert isinstance(machine, DownloadClient)
        return fence.from_wire(machine.received)

    def verify_fence(self, items: tuple[MissionItem, ...]) -> tuple[MissionItem, ...]:
        """Download the fence and compare it with ``items``; MavferryError naming the first
        differences."""
        got = self.download_fence()
        diffs = fence.fence_diffs(items, got)
        if diffs:
            raise MavferryError("fence verify failed: " + "; ".join(diffs[:3]), exit_code=1)
        return got

    def clear(self) -> None:
        """MISSION_CLEAR_ALL (retried like an upload)."""
        self._retrying(ClearClient)

    def read_params(self, names: tuple[str, ...]) -> dict[str, float]:
        """PARAM_REQUEST_READ each of ``names``; their values (MavferryError naming the
        parameters that never came)."""
        machine = self.run(ParamReadClient(names=tuple(names)))
        assert isinstance(machine, ParamReadClient)
        return dict(machine.values)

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

    def arm_and_start(self, timeout: float = 60.0, *, attempts: int = 3) -> None:
        """GUIDED, arm (retried until ``timeout``), AUTO, MAV_CMD_MISSION_START, back to back.

        ArduCopter arms only in GUIDED (not AUTO) and disarms itself 10 s of *its* time
        after arming on the ground (0.25 s of wall time at SITL's ``--speedup 40``), so
        AUTO and MISSION_START follow the arming at once; if either is refused (the
        vehicle disarmed in between) the whole sequence starts again, ``attempts`` times
        in all, and the last refusal is the error.
        """
        deadline = time.monotonic() + timeout
        for attempt in range(1, attempts + 1):
            self.set_mode("GUIDED")
            self.arm(max(1.0, deadline - time.monotonic()))
            try:
                self.set_mode("AUTO")
                self.command(mavlink.MAV_CMD_MISSION_START, 0, 0)
                return
            except MavferryError as exc:
                if attempt == attempts:
                    raise MavferryError(
                        f"could not start the mission after arming, {attempts} attempts: {exc}",
                        exit_code=1,
                    ) from None
            self.pump(0.2)

    def request_telemetry(self, rate_hz: float = 4.0, *, time_rate_hz: float | None = None) -> None:
        """Ask for GLOBAL_POSITION_INT and MISSION_CURRENT at ``rate_hz`` and SYSTEM_TIME at
        ``time_rate_hz`` (default the same): SYSTEM_TIME's rate is the resolution of
        :class:`ItemReached` times on an autopilot that does not stamp its events."""
        for msgid, hz in (
            (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, rate_hz),
            (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, time_rate_hz or rate_hz),
            (mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, rate_hz),
        ):
            self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz)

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
