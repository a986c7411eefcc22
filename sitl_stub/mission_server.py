"""The vehicle side of the MAVLink mission protocol, as a socket-free state machine.

Feed it decoded pymavlink messages with :meth:`MissionServer.handle` and call
:meth:`MissionServer.tick` now and then with the (wall) clock; both return the
messages to send, already addressed to the requester's sysid/compid.

* Upload: MISSION_COUNT → MISSION_REQUEST_INT for each seq in turn →
  MISSION_ACK. A missing item is re-requested every ``item_timeout_s``; after
  ``upload_timeout_s`` of silence the upload is cancelled. Any error ACK
  (NO_SPACE, INVALID_SEQUENCE, UNSUPPORTED_FRAME, UNSUPPORTED, DENIED …)
  leaves the stored mission unchanged: items are committed only when the last
  one has arrived. A duplicate MISSION_COUNT from the same partner restarts
  the upload; one from somebody else while busy is DENIED.
* Download: stateless. MISSION_REQUEST_LIST → MISSION_COUNT; each
  MISSION_REQUEST_INT / MISSION_REQUEST is answered on its own (several may be
  in flight), so the server is never busy waiting for the final MISSION_ACK.
  Seq 0 is always the vehicle's home and is always there (as on ArduPilot).
* Legacy MISSION_ITEM / MISSION_REQUEST (float lat/lon) are accepted too.
* Fence items (mission_type 1, issue 24) are stored beside the mission by the same
  upload, download and clear (seq from 0, no home; the items are kept as sent, like
  ArduPilot's fence store; the stub does not enforce them). Rally points (mission_type 2)
  are stored nowhere: downloads report 0 items, uploads are refused with
  MAV_MISSION_UNSUPPORTED, clears succeed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeAlias

from mavferry.link.protocol import wire_from_msg
from mavferry.mission.items import WireItem, mavlink

#: A pymavlink message (its fields are dynamic attributes, so typed as Any).
Msg: TypeAlias = Any

#: Frames a stored item may use (the plain and the ``_INT`` global frames, and MISSION).
SUPPORTED_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
        mavlink.MAV_FRAME_MISSION,
    }
)
MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
_STORED = {MISSION, FENCE}
_OTHER_TYPES = {mavlink.MAV_MISSION_TYPE_RALLY}
#: Fence commands the store accepts (MAV_CMD_NAV_FENCE_*, 5000-5004).
_FENCE_COMMANDS = frozenset(range(5000, 5005))


def item_msg(w: WireItem, sysid: int, compid: int, *, legacy: bool = False) -> Msg:
    """MISSION_ITEM_INT (or legacy MISSION_ITEM) carrying ``w``, addressed to sysid/compid."""
    if legacy:
        return mavlink.MAVLink_mission_item_message(
            sysid, compid, w.seq, w.frame, w.command, w.current, w.autocontinue,
            w.param1, w.param2, w.param3, w.param4, w.x / 1e7, w.y / 1e7, w.z, w.mission_type,
        )  # fmt: skip
    return mavlink.MAVLink_mission_item_int_message(
        sysid, compid, w.seq, w.frame, w.command, w.current, w.autocontinue,
        w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z, w.mission_type,
    )  # fmt: skip


def ack(sysid: int, compid: int, result: int, mission_type: int = MISSION) -> Msg:
    """MISSION_ACK addressed to sysid/compid."""
    return mavlink.MAVLink_mission_ack_message(sysid, compid, result, mission_type)


class MissionServer:
    """Stores the mission and speaks the vehicle side of the protocol (module docstring)."""

    def __init__(
        self,
        home: Callable[[], WireItem],
        on_commit: Callable[[list[WireItem]], None],
        *,
        max_items: int = 724,
        item_timeout_s: float = 0.25,
        upload_timeout_s: float = 8.0,
    ) -> None:
        self.home = home
        self.on_commit = on_commit
        self.max_items = max_items
        self.item_timeout_s = item_timeout_s
        self.upload_timeout_s = upload_timeout_s
        self.items: list[WireItem] = []
        self.fence: list[WireItem] = []
        # upload in progress
        self._mtype = MISSION
        self._partner: tuple[int, int] | None = None
        self._count = 0
        self._buf: list[WireItem] = []
        self._last_rx = 0.0
        self._last_req = 0.0
        self._finished: tuple[tuple[int, int], int] | None = None  # last upload: partner, count

    @property
    def busy(self) -> bool:
        """True while an upload is in progress."""
        return self._partner is not None

    def stored(self, seq: int, mtype: int = MISSION) -> WireItem:
        """Item ``seq`` as a download returns it (seq 0 is home; a fence has no home)."""
        if mtype == FENCE:
            return self.fence[seq]
        if seq == 0:
            return self.home()
        return self.items[seq]

    def count(self, mtype: int = MISSION) -> int:
        """Items a download reports: home always counts in a mission, as on ArduPilot."""
        if mtype == FENCE:
            return len(self.fence)
        return max(1, len(self.items))

    def handle(self, m: Msg, now: float) -> list[Msg]:
        """React to one message from ``m.get_srcSystem()/get_srcComponent()``."""
        t = m.get_type()
        src = (m.get_srcSystem(), m.get_srcComponent())
        mtype = getattr(m, "mission_type", MISSION)
        if t == "MISSION_COUNT":
            return self._on_count(m, src, mtype, now)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(m, src, mtype, now)
        if t == "MISSION_REQUEST_LIST":
            n = self.count(mtype) if mtype in _STORED else 0
            return [mavlink.MAVLink_mission_count_message(*src, n, mtype)]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if mtype not in _STORED or not 0 <= m.seq < self.count(mtype):
                return [ack(*src, mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype)]
            return [item_msg(self.stored(m.seq, mtype), *src, legacy=t == "MISSION_REQUEST")]
        if t == "MISSION_CLEAR_ALL":
            if mtype in _STORED:
                if self.busy:
                    return [ack(*src, mavlink.MAV_MISSION_DENIED, mtype)]
                self._store(mtype, [])
            return [ack(*src, mavlink.MAV_MISSION_ACCEPTED, mtype)]
        return []  # MISSION_ACK of a download and anything else: nothing to do

    def tick(self, now: float) -> list[Msg]:
        """Re-request a missing upload item, or give the upload up."""
        if self._partner is None:
            return []
        if now - self._last_rx > self.upload_timeout_s:
            partner, self._partner = self._partner, None
            return [ack(*partner, mavlink.MAV_MISSION_OPERATION_CANCELLED, self._mtype)]
        if now - self._last_req >= self.item_timeout_s:
            return [self._request(now)]
        return []

    # ---- upload ----------------------------------------------------------------------------
    def _store(self, mtype: int, items: list[WireItem]) -> None:
        """Commit an upload (or a clear) of ``mtype``."""
        if mtype == FENCE:
            self.fence = items
            return
        self.items = items
        self.on_commit(list(items))

    def _request(self, now: float) -> Msg:
        assert self._partner is not None
        self._last_req = now
        return mavlink.MAVLink_mission_request_int_message(
            *self._partner, len(self._buf), self._mtype
        )

    def _on_count(self, m: Msg, src: tuple[int, int], mtype: int, now: float) -> list[Msg]:
        if mtype in _OTHER_TYPES:
            return [ack(*src, mavlink.MAV_MISSION_UNSUPPORTED, mtype)]
        if mtype not in _STORED:
            return [ack(*src, mavlink.MAV_MISSION_INVALID, mtype)]
        if self._partner is not None and self._partner != src:
            return [ack(*src, mavlink.MAV_MISSION_DENIED, mtype)]
        if m.count > self.max_items:
            self._partner = None
            return [ack(*src, mavlink.MAV_MISSION_NO_SPACE, mtype)]
        if m.count == 0:
            self._partner = None
            self._store(mtype, [])
            return [ack(*src, mavlink.MAV_MISSION_ACCEPTED, mtype)]
        self._partner, self._count, self._buf, self._finished = src, m.count, [], None
        self._mtype = mtype
        self._last_rx = now
        return [self._request(now)]

    def _on_item(self, m: Msg, src: tuple[int, int], mtype: int, now: float) -> list[Msg]:
        if mtype not in _STORED or (self._partner is not None and mtype != self._mtype):
            return []
        if self._partner != src:
            if (
                self._finished is not None
                and self._finished[0] == src
                and m.seq < self._finished[1]
            ):
                # a repeat of the upload we just finished: our ACK was lost, send it again
                return [ack(*src, mavlink.MAV_MISSION_ACCEPTED, mtype)]
            return []  # not part of an upload we run: ignore
        self._last_rx = now
        if m.seq < len(self._buf):
            return []  # duplicate of an item we have
        if m.seq != len(self._buf):
            if m.seq >= self._count:
                self._partner = None
                return [ack(*src, mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype)]
            return [self._request(now)]  # out of order: ask again for the one we need
        w = wire_from_msg(m)
        error = self._check(w) if mtype == MISSION else self._check_fence(w)
        if error is not None:
            self._partner = None
            return [ack(*src, error, mtype)]
        self._buf.append(w)
        if len(self._buf) < self._count:
            return [self._request(now)]
        self._partner = None
        self._finished = (src, self._count)
        self._store(mtype, self._buf)
        return [ack(*src, mavlink.MAV_MISSION_ACCEPTED, mtype)]

    @staticmethod
    def _check_fence(w: WireItem) -> int | None:
        """The MAV_MISSION_RESULT that refuses a fence item, or None."""
        if w.command not in _FENCE_COMMANDS:
            return int(mavlink.MAV_MISSION_UNSUPPORTED)
        if not (math.isfinite(w.param1) and w.param1 > 0):
            return int(mavlink.MAV_MISSION_INVALID_PARAM1)
        return None

    @staticmethod
    def _check(w: WireItem) -> int | None:
        """The MAV_MISSION_RESULT that refuses ``w``, or None when it can be stored."""
        if w.frame not in SUPPORTED_FRAMES:
            return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
        if w.command == mavlink.MAV_CMD_DO_JUMP and not (
            math.isfinite(w.param1) and math.isfinite(w.param2)
        ):
            return int(mavlink.MAV_MISSION_INVALID_PARAM1)
        if not math.isfinite(w.z) and w.command < mavlink.MAV_CMD_NAV_LAST:
            return None  # NaN altitude means "keep the current one": stored as sent
        return None
