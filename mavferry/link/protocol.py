"""The ground side of the MAVLink mission and command protocols, as socket-free state machines.

Every machine has the same shape: :meth:`~Transaction.start` returns the first
messages to send, :meth:`~Transaction.on_message` takes one decoded message
*from the target vehicle* (the driver filters by sysid/compid), and
:meth:`~Transaction.on_tick` handles timeouts; each returns the messages to
send, already addressed to the target. A machine ends with ``done`` set and
either ``error`` None (success) or one line saying why it failed. Time is
whatever clock the caller feeds in (seconds), so tests script loss,
duplication and reordering without sockets or sleeping.

Timeouts and retries follow the MAVLink mission protocol: 1.5 s for a
protocol reply, 250 ms per item during a download, 5 retries of the same
message before giving up (:class:`Timing`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, TypeAlias

from mavferry.mission.items import WireItem, mavlink

#: A pymavlink message (its fields are dynamic attributes, so typed as Any).
Msg: TypeAlias = Any
MISSION = mavlink.MAV_MISSION_TYPE_MISSION


@dataclass(frozen=True)
class Timing:
    """The spec's timeouts (s) and retry count."""

    protocol_timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5


def result_name(enum: str, value: int) -> str:
    """``MAV_MISSION_NO_SPACE`` for (MAV_MISSION_RESULT, 4); the number if unknown."""
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum}({value})"


def result_text(enum: str, value: int) -> str:
    """The result's name and its dialect description: ``MAV_MISSION_NO_SPACE (Mission ...)``."""
    entry = mavlink.enums.get(enum, {}).get(value)
    if entry is None:
        return f"{enum}({value})"
    desc = " ".join(entry.description.split()).rstrip(".")
    return f"{entry.name} ({desc})" if desc else entry.name


def wire_from_msg(m: Msg) -> WireItem:
    """A MISSION_ITEM_INT (or legacy MISSION_ITEM with float lat/lon) as a :class:`WireItem`."""
    if m.get_type() == "MISSION_ITEM":
        x = round(m.x * 1e7) if math.isfinite(m.x) else 0
        y = round(m.y * 1e7) if math.isfinite(m.y) else 0
    else:
        x, y = m.x, m.y
    return WireItem(
        m.seq, m.frame, m.command, m.current, m.autocontinue,
        m.param1, m.param2, m.param3, m.param4, x, y, m.z,
        getattr(m, "mission_type", MISSION),
    )  # fmt: skip


@dataclass
class Transaction:
    """Common state of the machines: target, timing, retry bookkeeping, outcome."""

    target: tuple[int, int] = (1, 1)
    timing: Timing = field(default_factory=Timing)
    done: bool = False
    error: str | None = None
    deadline: float = math.inf
    retries_used: int = 0  # total retransmissions (a figure for the benches)
    _tries: int = 0

    def start(self, now: float) -> list[Msg]:
        """The first message(s) to send."""
        raise NotImplementedError

    def on_message(self, m: Msg, now: float) -> list[Msg]:
        """React to one message from the target."""
        raise NotImplementedError

    def on_tick(self, now: float) -> list[Msg]:
        """Retransmit on timeout, or fail when the retries are spent."""
        if self.done or now < self.deadline:
            return []
        if self._tries >= self.timing.retries:
            return self._fail(f"no answer from the vehicle {self._waiting_for()} after "
                              f"{self.timing.retries} retries")  # fmt: skip
        self._tries += 1
        self.retries_used += 1
        return self._retransmit(now)

    def _retransmit(self, now: float) -> list[Msg]:
        raise NotImplementedError

    def _waiting_for(self) -> str:
        return ""

    def _wait(self, now: float, timeout: float, *, progress: bool = True) -> None:
        self.deadline = now + timeout
        if progress:
            self._tries = 0

    def _fail(self, why: str) -> list[Msg]:
        self.done, self.error, self.deadline = True, why, math.inf
        return []

    def _succeed(self) -> None:
        self.done, self.deadline = True, math.inf


@dataclass
class UploadClient(Transaction):
    """MISSION_COUNT → answer each MISSION_REQUEST(_INT) with its MISSION_ITEM_INT → MISSION_ACK."""

    items: list[WireItem] = field(default_factory=list)
    mission_type: int = MISSION
    _highest: int = -1
    _last_sent: int = -1

    def start(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s)
        return [self._count()]

    def _count(self) -> Msg:
        return mavlink.MAVLink_mission_count_message(
            *self.target, len(self.items), self.mission_type
        )

    def _item(self, seq: int) -> Msg:
        w = self.items[seq]
        self._last_sent = seq
        return mavlink.MAVLink_mission_item_int_message(
            *self.target, w.seq, w.frame, w.command, w.current, w.autocontinue,
            w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z, self.mission_type,
        )  # fmt: skip

    def on_message(self, m: Msg, now: float) -> list[Msg]:
        if self.done or getattr(m, "mission_type", MISSION) != self.mission_type:
            return []
        t = m.get_type()
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= m.seq < len(self.items):
                return self._fail(
                    f"vehicle requested item {m.seq} of a {len(self.items)}-item mission"
                )
            self._wait(now, self.timing.protocol_timeout_s, progress=m.seq > self._highest)
            self._highest = max(self._highest, m.seq)
            return [self._item(m.seq)]
        if t == "MISSION_ACK":
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                return self._fail(
                    "vehicle refused the mission: " + result_text("MAV_MISSION_RESULT", m.type)
                )
            if self._highest == len(self.items) - 1:
                self._succeed()
            elif self._highest >= 0:
                return self._fail(
                    f"vehicle accepted the mission after only {self._highest + 1} "
                    f"of {len(self.items)} items"
                )
            # an ACCEPTED before any request is stale (an earlier operation): ignore it
        return []

    def _retransmit(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s, progress=False)
        return [self._count() if self._last_sent < 0 else self._item(self._last_sent)]

    def _waiting_for(self) -> str:
        return "to MISSION_COUNT" if self._highest < 0 else f"after item {self._last_sent}"


@dataclass
class DownloadClient(Transaction):
    """MISSION_REQUEST_LIST → MISSION_COUNT → request each item in turn → MISSION_ACK."""

    mission_type: int = MISSION
    count: int = -1
    received: list[WireItem] = field(default_factory=list)

    def start(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s)
        return [self._request_list()]

    def _request_list(self) -> Msg:
        return mavlink.MAVLink_mission_request_list_message(*self.target, self.mission_type)

    def _request(self) -> Msg:
        return mavlink.MAVLink_mission_request_int_message(
            *self.target, len(self.received), self.mission_type
        )

    def _ack(self) -> Msg:
        return mavlink.MAVLink_mission_ack_message(
            *self.target, mavlink.MAV_MISSION_ACCEPTED, self.mission_type
        )

    def on_message(self, m: Msg, now: float) -> list[Msg]:
        if self.done or getattr(m, "mission_type", MISSION) != self.mission_type:
            return []
        t = m.get_type()
        if t == "MISSION_COUNT" and self.count < 0:
            self.count = m.count
            if m.count == 0:
                self._succeed()
                return [self._ack()]
            self._wait(now, self.timing.item_timeout_s)
            return [self._request()]
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM") and m.seq == len(self.received) < self.count:
            self.received.append(wire_from_msg(m))
            if len(self.received) == self.count:
                self._succeed()
                return [self._ack()]
            self._wait(now, self.timing.item_timeout_s)
            return [self._request()]
        if t == "MISSION_ACK" and m.type != mavlink.MAV_MISSION_ACCEPTED and self.count >= 0:
            return self._fail(
                "vehicle aborted the download: " + result_text("MAV_MISSION_RESULT", m.type)
            )
        return []  # duplicates and stale messages

    def _retransmit(self, now: float) -> list[Msg]:
        if self.count < 0:
            self._wait(now, self.timing.protocol_timeout_s, progress=False)
            return [self._request_list()]
        self._wait(now, self.timing.item_timeout_s, progress=False)
        return [self._request()]

    def _waiting_for(self) -> str:
        return "to MISSION_REQUEST_LIST" if self.count < 0 else f"for item {len(self.received)}"


@dataclass
class ClearClient(Transaction):
    """MISSION_CLEAR_ALL → MISSION_ACK."""

    mission_type: int = MISSION

    def start(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s)
        return [self._clear()]

    def _clear(self) -> Msg:
        return mavlink.MAVLink_mission_clear_all_message(*self.target, self.mission_type)

    def on_message(self, m: Msg, now: float) -> list[Msg]:
        if self.done or m.get_type() != "MISSION_ACK":
            return []
        if getattr(m, "mission_type", MISSION) != self.mission_type:
            return []
        if m.type != mavlink.MAV_MISSION_ACCEPTED:
            return self._fail(
                "vehicle refused to clear: " + result_text("MAV_MISSION_RESULT", m.type)
            )
        self._succeed()
        return []

    def _retransmit(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s, progress=False)
        return [self._clear()]

    def _waiting_for(self) -> str:
        return "to MISSION_CLEAR_ALL"


@dataclass
class CommandClient(Transaction):
    """COMMAND_LONG → COMMAND_ACK; retransmits with ``confirmation`` counting up.

    ``result`` is the MAV_RESULT of the final ACK (-1 if none came).
    """

    command: int = 0
    params: tuple[float, ...] = (0.0,) * 7
    result: int = -1

    def start(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s)
        return [self._msg()]

    def _msg(self) -> Msg:
        p = (tuple(self.params) + (0.0,) * 7)[:7]
        return mavlink.MAVLink_command_long_message(*self.target, self.command, self._tries, *p)

    def on_message(self, m: Msg, now: float) -> list[Msg]:
        if self.done or m.get_type() != "COMMAND_ACK" or m.command != self.command:
            return []
        if m.result == mavlink.MAV_RESULT_IN_PROGRESS:
            self._wait(now, self.timing.protocol_timeout_s)
            return []
        self.result = m.result
        if m.result == mavlink.MAV_RESULT_ACCEPTED:
            self._succeed()
            return []
        return self._fail(
            f"vehicle refused {result_name('MAV_CMD', self.command)}: "
            + result_name("MAV_RESULT", m.result)
        )

    def _retransmit(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s, progress=False)
        return [self._msg()]

    def _waiting_for(self) -> str:
        return f"to {result_name('MAV_CMD', self.command)}"


__all__ = [
    "ClearClient",
    "CommandClient",
    "DownloadClient",
    "Timing",
    "Transaction",
    "UploadClient",
    "result_name",
    "result_text",
    "wire_from_msg",
]
