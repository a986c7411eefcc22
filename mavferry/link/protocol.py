"""The ground side of the MAVLink mission and command protocols, as socket-free state machines.

Every machine has the same shape: :meth:`~Transaction.start` returns the first
messages to send, :meth:`~Transaction.on_message` takes one decoded message
*from the target vehicle* (the driver filters by sysid/compid), and
:meth:`~Transaction.on_tick` handles timeouts; each returns the messages to
send, already addressed to the target. A machine ends with ``done`` set and
either ``error`` None (success) or one line saying why it failed. Time is
whatever clock the caller feeds in (seconds), so tests script loss,
duplication and reordering without sockets or sleeping.

Timeouts follow the MAVLink mission protocol: 1.5 s for a protocol reply,
250 ms per item during a download (:class:`Timing`). The retry budget is the
spec's 5 retries of the same message while nothing has been answered (no
vehicle: fail in 9 s), and grows with the loss the machine has observed once
the vehicle answers: enough retries that one message is lost that many times
in a row with probability below ``Timing.give_up_probability``, at most
``Timing.max_retries``, and never longer than ``Timing.stall_s`` without
progress. A download keeps ``Timing.window`` item requests in flight and
re-requests only the items that are missing.

A failed machine says why in ``error`` and, for the retry policy of the
driver, whether it was a refusal (``refusal``: the MAV_MISSION_RESULT of the
NACK) or a timeout (``timed_out``).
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
    """Retries of one message while the vehicle has answered nothing (the spec's 5)."""
    max_retries: int = 40
    """The most retries of one message however lossy the observed link."""
    give_up_probability: float = 1e-6
    """Budget: retry until a message lost this often in a row is this unlikely."""
    stall_s: float = 60.0
    """Fail after this long without progress, whatever the retry budget."""
    window: int = 8
    """Download item requests kept in flight."""
    rtt_factor: float = 4.0
    """Uploads and downloads wait this many observed round trips (never longer than the
    spec's timeouts, never shorter than ``min_timeout_s``) before repeating a message."""
    min_timeout_s: float = 0.05


def retry_budget(timing: Timing, sent: int, timeouts: int) -> int:
    """Retries allowed for one message, after ``timeouts`` of ``sent`` messages went unanswered.

    Nothing answered yet (``timeouts >= sent``): the spec's ``timing.retries``. Otherwise
    the observed loss ``q`` (with one pseudo-loss and one pseudo-answer, so a clean link
    still allows the spec's count) sets the retries ``n`` such that ``q ** (n + 1)`` is
    below ``timing.give_up_probability``, bounded by ``timing.retries`` and ``timing.max_retries``.
    """
    if sent <= 0 or timeouts >= sent:
        return timing.retries
    q = (timeouts + 1) / (sent + 2)
    n = math.ceil(math.log(timing.give_up_probability) / math.log(q)) - 1
    return max(timing.retries, min(timing.max_retries, n))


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
    refusal: int | None = None  # MAV_MISSION_RESULT of a NACK that ended the machine
    timed_out: bool = False
    sent: int = 0  # messages sent that expect an answer
    timeouts: int = 0  # of those, how many timed out
    rtt_s: float | None = None  # observed round trip (EWMA of unrepeated exchanges)
    _tries: int = 0
    _progress_at: float = 0.0
    _spec_s: float = 1.5  # the spec's timeout for what is waited for now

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
        self.timeouts += 1
        budget = self.budget()
        spent = self._tries >= budget and now - self._progress_at >= self._spec_s * (budget + 1)
        if spent or now - self._progress_at > self.timing.stall_s:
            self.timed_out = True
            return self._fail(f"no answer from the vehicle {self._waiting_for()} after "
                              f"{self._tries} retries")  # fmt: skip
        self._tries += 1
        self.retries_used += 1
        return self._retransmit(now)

    def budget(self) -> int:
        """Retries allowed for the message waited for now (:func:`retry_budget`)."""
        return retry_budget(self.timing, self.sent, self.timeouts)

    def _retransmit(self, now: float) -> list[Msg]:
        raise NotImplementedError

    def _waiting_for(self) -> str:
        return ""

    def _adaptive(self, spec_s: float) -> float:
        """``spec_s``, shortened to ``rtt_factor`` observed round trips."""
        if self.rtt_s is None:
            return spec_s
        return min(spec_s, max(self.timing.min_timeout_s, self.timing.rtt_factor * self.rtt_s))

    def _sample_rtt(self, dt: float) -> None:
        self.rtt_s = dt if self.rtt_s is None else 0.875 * self.rtt_s + 0.125 * dt

    def _wait(
        self, now: float, timeout: float, *, progress: bool = True, adaptive: bool = False
    ) -> None:
        """Wait ``timeout`` (the spec's; ``adaptive``: shortened by the observed round trip).

        The retry budget is spent only when both the retries and the spec's time for them
        are used up, so a short adaptive timeout repeats sooner but never gives up sooner."""
        self._spec_s = timeout
        self.deadline = now + (self._adaptive(timeout) if adaptive else timeout)
        if progress:
            self._tries = 0
            self._progress_at = now

    def _fail(self, why: str) -> list[Msg]:
        self.done, self.error, self.deadline = True, why, math.inf
        return []

    def _refused(self, why: str, result: int) -> list[Msg]:
        self.refusal = result
        return self._fail(why + result_text("MAV_MISSION_RESULT", result))

    def _succeed(self) -> None:
        self.done, self.deadline = True, math.inf


@dataclass
class UploadClient(Transaction):
    """MISSION_COUNT → answer each MISSION_REQUEST(_INT) with its MISSION_ITEM_INT → MISSION_ACK.

    A MISSION_ACK ``MAV_MISSION_INVALID_SEQUENCE`` during the upload is not an end: it is
    how ArduPilot answers a repeated item, and it goes on requesting (recorded on the
    ArduCopter SITL of ``../shared/ardupilot``); a transfer that really died times out.
    """

    items: list[WireItem] = field(default_factory=list)
    mission_type: int = MISSION
    _highest: int = -1
    _last_sent: int = -1
    _nudge_at: float = math.inf
    _sent_at: float = -1.0  # when the last item (or the count) went out, -1 after a repeat

    def start(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s, adaptive=True)
        self.sent += 1
        self._sent_at = now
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
            if m.seq <= self._highest:
                self.timeouts += 1  # a re-request: our item or the vehicle's request was lost
            elif self._sent_at >= 0 and m.seq == self._highest + 1:
                self._sample_rtt(now - self._sent_at)
            new = m.seq > self._highest
            self._wait(now, self.timing.protocol_timeout_s, progress=new, adaptive=True)
            self._highest = max(self._highest, m.seq)
            self.sent += 1
            self._sent_at = now if new else -1.0
            self._nudge_at = now + self._adaptive(self.timing.item_timeout_s)
            return [self._item(m.seq)]
        if t == "MISSION_ACK":
            if m.type == mavlink.MAV_MISSION_INVALID_SEQUENCE and self._highest >= 0:
                # ArduPilot's answer to a repeated item mid-upload; it keeps requesting
                return []
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                return self._refused("vehicle refused the mission: ", m.type)
            if self._highest == len(self.items) - 1:
                self._succeed()
            elif self._highest >= 0:
                return self._fail(
                    f"vehicle accepted the mission after only {self._highest + 1} "
                    f"of {len(self.items)} items"
                )
            # an ACCEPTED before any request is stale (an earlier operation): ignore it
        return []

    def on_tick(self, now: float) -> list[Msg]:
        """The protocol timeout as for every machine; besides, an item before the last one
        with no request for the next after ``item_timeout_s`` is sent again (lost on its
        way, most likely), without spending the retry budget: a vehicle that is only slow
        answers the repeat with nothing (the stub) or a harmless INVALID_SEQUENCE (ArduPilot)."""
        out = super().on_tick(now)
        if out or self.done or now < self._nudge_at:
            return out
        self._nudge_at = now + self._adaptive(self.timing.item_timeout_s)
        self._sent_at = -1.0
        if not 0 <= self._last_sent < len(self.items) - 1:
            return []
        self.retries_used += 1
        self.sent += 1
        self.timeouts += 1
        return [self._item(self._last_sent)]

    def _retransmit(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s, progress=False, adaptive=True)
        self.sent += 1
        self._sent_at = -1.0
        self._nudge_at = now + self._adaptive(self.timing.item_timeout_s)
        return [self._count() if self._last_sent < 0 else self._item(self._last_sent)]

    def _waiting_for(self) -> str:
        return "to MISSION_COUNT" if self._highest < 0 else f"after item {self._last_sent}"


@dataclass
class DownloadClient(Transaction):
    """MISSION_REQUEST_LIST → MISSION_COUNT → item requests, ``timing.window`` in flight →
    MISSION_ACK. A lost item is re-requested alone after ``timing.item_timeout_s``."""

    mission_type: int = MISSION
    count: int = -1
    received: list[WireItem] = field(default_factory=list)
    _got: dict[int, WireItem] = field(default_factory=dict)
    _asked: dict[int, float] = field(default_factory=dict)  # seq → when last requested
    _next: int = 0  # lowest seq never requested
    _repeated: set[int] = field(default_factory=set)  # seqs asked more than once
    _listed_at: float = -1.0

    def start(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s, adaptive=True)
        self.sent += 1
        self._listed_at = now
        return [self._request_list()]

    def _request_list(self) -> Msg:
        return mavlink.MAVLink_mission_request_list_message(*self.target, self.mission_type)

    def _request(self, seq: int, now: float) -> Msg:
        if seq in self._asked:
            self._repeated.add(seq)
        self._asked[seq] = now
        self.sent += 1
        return mavlink.MAVLink_mission_request_int_message(*self.target, seq, self.mission_type)

    def _ack(self) -> Msg:
        return mavlink.MAVLink_mission_ack_message(
            *self.target, mavlink.MAV_MISSION_ACCEPTED, self.mission_type
        )

    def _top_up(self, now: float) -> list[Msg]:
        out = []
        while self._next < self.count and len(self._asked) < max(1, self.timing.window):
            out.append(self._request(self._next, now))
            self._next += 1
        self._rearm()
        return out

    def _rearm(self) -> None:
        if self._asked:
            self.deadline = min(self._asked.values()) + self._adaptive(self.timing.item_timeout_s)

    def on_message(self, m: Msg, now: float) -> list[Msg]:
        if self.done or getattr(m, "mission_type", MISSION) != self.mission_type:
            return []
        t = m.get_type()
        if t == "MISSION_COUNT" and self.count < 0:
            if self._listed_at >= 0:
                self._sample_rtt(now - self._listed_at)
            self.count = m.count
            if m.count == 0:
                self._succeed()
                return [self._ack()]
            self._wait(now, self.timing.item_timeout_s, adaptive=True)
            return self._top_up(now)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM") and m.seq in self._asked:
            if m.seq not in self._repeated:
                self._sample_rtt(now - self._asked[m.seq])
            del self._asked[m.seq]
            self._got[m.seq] = wire_from_msg(m)
            self._tries, self._progress_at = 0, now
            if len(self._got) == self.count:
                self.received = [self._got[k] for k in range(self.count)]
                self._succeed()
                return [self._ack()]
            return self._top_up(now)
        if t == "MISSION_ACK" and m.type != mavlink.MAV_MISSION_ACCEPTED and self.count >= 0:
            return self._refused("vehicle aborted the download: ", m.type)
        return []  # duplicates and stale messages

    def _retransmit(self, now: float) -> list[Msg]:
        if self.count < 0:
            self._wait(now, self.timing.protocol_timeout_s, progress=False, adaptive=True)
            self.sent += 1
            self._listed_at = -1.0
            return [self._request_list()]
        wait = self._adaptive(self.timing.item_timeout_s)
        late = [k for k, at in self._asked.items() if at + wait <= now]
        out = [self._request(k, now) for k in sorted(late)]
        self.timeouts += max(0, len(late) - 1)  # on_tick counted one
        self._rearm()
        return out

    def _waiting_for(self) -> str:
        if self.count < 0:
            return "to MISSION_REQUEST_LIST"
        missing = sorted(self._asked)
        return f"for item {missing[0]}" if missing else ""


@dataclass
class _OneMessage(Transaction):
    """A machine that sends one message (:meth:`_msg`) and repeats it until it is answered."""

    def start(self, now: float) -> list[Msg]:
        return self._send(now, progress=True)

    def _retransmit(self, now: float) -> list[Msg]:
        return self._send(now, progress=False)

    def _send(self, now: float, *, progress: bool) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s, progress=progress)
        self.sent += 1
        return [self._msg()]

    def _msg(self) -> Msg:
        raise NotImplementedError


@dataclass
class ClearClient(_OneMessage):
    """MISSION_CLEAR_ALL → MISSION_ACK."""

    mission_type: int = MISSION

    def _msg(self) -> Msg:
        return mavlink.MAVLink_mission_clear_all_message(*self.target, self.mission_type)

    def on_message(self, m: Msg, now: float) -> list[Msg]:
        if self.done or m.get_type() != "MISSION_ACK":
            return []
        if getattr(m, "mission_type", MISSION) != self.mission_type:
            return []
        if m.type != mavlink.MAV_MISSION_ACCEPTED:
            return self._refused("vehicle refused to clear: ", m.type)
        self._succeed()
        return []

    def _waiting_for(self) -> str:
        return "to MISSION_CLEAR_ALL"


@dataclass
class CommandClient(_OneMessage):
    """COMMAND_LONG → COMMAND_ACK; retransmits with ``confirmation`` counting up.

    ``result`` is the MAV_RESULT of the final ACK (-1 if none came).
    """

    command: int = 0
    params: tuple[float, ...] = (0.0,) * 7
    result: int = -1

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

    def _waiting_for(self) -> str:
        return f"to {result_name('MAV_CMD', self.command)}"


@dataclass
class ParamReadClient(Transaction):
    """PARAM_REQUEST_READ by name for each of ``names`` → PARAM_VALUE; ``values`` by name.

    Every name is asked at once; on a timeout only the names still missing are asked
    again. Fails naming the parameters that never came."""

    names: tuple[str, ...] = ()
    values: dict[str, float] = field(default_factory=dict)

    def start(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s)
        return self._ask()

    def _ask(self) -> list[Msg]:
        out = [
            mavlink.MAVLink_param_request_read_message(*self.target, n.encode(), -1)
            for n in self.names
            if n not in self.values
        ]
        self.sent += len(out)
        return out

    def on_message(self, m: Msg, now: float) -> list[Msg]:
        if self.done or m.get_type() != "PARAM_VALUE":
            return []
        pid = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode("latin-1")
        name = pid.rstrip("\x00")
        if name in self.names and name not in self.values:
            self.values[name] = float(m.param_value)
            self._wait(now, self.timing.protocol_timeout_s)
            if len(self.values) == len(self.names):
                self._succeed()
        return []

    def _retransmit(self, now: float) -> list[Msg]:
        self._wait(now, self.timing.protocol_timeout_s, progress=False)
        self.timeouts += max(0, len(self.names) - len(self.values) - 1)
        return self._ask()

    def budget(self) -> int:
        """The spec's retries: ArduPilot never answers an unknown name, so a name still
        missing is more likely absent than lost and must not look like a lossy link."""
        return self.timing.retries

    def _waiting_for(self) -> str:
        return "for " + ", ".join(n for n in self.names if n not in self.values)


@dataclass(frozen=True)
class Backoff:
    """Bounded back-off for a whole operation refused for a transient reason.

    ``delays_s`` are the waits before each new attempt (so ``len(delays_s) + 1`` attempts
    in all); a NO_SPACE refusal counts as transient only within ``boot_window_s`` of the
    link coming up (ArduPilot's storage still initialising), later it is a real limit.
    """

    delays_s: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    boot_window_s: float = 20.0


def transient_reason(machine: Transaction, since_link_up_s: float, backoff: Backoff) -> str | None:
    """Why a failed ``machine`` is worth another attempt (None: it is not)."""
    if machine.timed_out:
        return "timeout"
    if machine.refusal == mavlink.MAV_MISSION_DENIED:
        return "busy (MAV_MISSION_DENIED)"
    if machine.refusal == mavlink.MAV_MISSION_NO_SPACE and since_link_up_s < backoff.boot_window_s:
        return "storage not ready (MAV_MISSION_NO_SPACE at boot)"
    return None
