"""One datagram = one parse: the stub's receive path on a UDP link (issue 15).

pymavlink's ``mavudp.recv_msg`` feeds every datagram, from every sender, into one
parser. A 12-byte MAVLink 2 frame whose header claims a 255-byte payload, sent
once from any socket, then holds that parser waiting for 255 bytes, and it eats the
next ground station's messages as that frame's body (one such frame every few
seconds kept ``mavferry download`` failing). MAVLink over UDP never splits a frame
across datagrams, so :class:`DatagramReader` parses each datagram with a parser of
its own and drops whatever incomplete frame is left at its end: a truncated or
garbage datagram costs only itself, whoever sent it.

Other links (TCP, serial) are byte streams and keep pymavlink's own ``recv_msg``.
"""

from __future__ import annotations

from collections import deque
from typing import Any

from mavferry.mission.items import mavlink

#: Datagrams read per call while they hold no message (a flood of garbage must not
#: keep the loop from flying).
MAX_DATAGRAMS_PER_CALL = 64


class DatagramReader:
    """``recv_msg()`` for a pymavlink UDP connection, each datagram parsed on its own."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.pending: deque[Any] = deque()
        self.dropped_bytes = 0
        """Bytes of incomplete frames dropped at the end of a datagram."""

    def recv_msg(self) -> Any:
        """The next message, or None when no datagram is waiting."""
        for _ in range(MAX_DATAGRAMS_PER_CALL):
            if self.pending:
                return self.pending.popleft()
            data = self.conn.recv()  # one datagram (and pymavlink's client bookkeeping)
            if not data:
                return None
            parser = mavlink.MAVLink(None)
            parser.robust_parsing = True
            for m in parser.parse_buffer(bytearray(data)) or []:
                self.conn.post_message(m)
                self.pending.append(m)
            self.dropped_bytes += parser.buf_len()
        return self.pending.popleft() if self.pending else None


def reader_for(conn: Any) -> Any:
    """What the serve loop calls ``recv_msg()`` on: a :class:`DatagramReader` for a UDP
    link, the connection itself otherwise."""
    # pymavlink's mavudp, by name: only __main__ imports mavutil (tests/test_layering.py)
    is_udp = any(cls.__name__ == "mavudp" for cls in type(conn).__mro__)
    return DatagramReader(conn) if is_udp else conn


__all__ = ["MAX_DATAGRAMS_PER_CALL", "DatagramReader", "reader_for"]
