"""``--connect`` strings, checked in one place before pymavlink sees them.

pymavlink's ``mavlink_connection`` turns a malformed string into a traceback
(``udpout:127.0.0.1:99999`` → ``OverflowError`` from the socket layer) or into
something other than a link (a regular file is opened as a log to replay). The
forms accepted here, each a one-line MavferryError (exit 2) when malformed:

- ``udp:HOST:PORT`` / ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send first),
  ``udpbcast:HOST:PORT``, ``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (serve),
  with PORT in 1..65535;
- a serial device, ``/dev/ttyUSB0`` or ``/dev/ttyUSB0,57600`` (``COM3,57600`` on
  Windows), with a baud rate in 1..10,000,000 (opening one needs pyserial, a dependency).
"""

from __future__ import annotations

import errno
import re
import socket
import stat
from pathlib import Path

from mavferry.core.errors import MavferryError

NETWORK_SCHEMES = ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin")
MAX_BAUD = 10_000_000
_HOST = re.compile(r"^[A-Za-z0-9._\-]+$|^\[[0-9A-Fa-f:.]+\]$")


def check_connect_url(url: str) -> str:
    """``url`` unchanged when it is one of the forms above; MavferryError (exit 2) naming the
    flag and the problem otherwise."""
    bad = f"--connect {url!r}"
    if not url or not url.isprintable() or url != url.strip():
        raise MavferryError(f"{bad}: empty, or holds spaces or control characters")
    scheme, sep, rest = url.partition(":")
    if sep and scheme.lower() in NETWORK_SCHEMES:
        host, sep2, port_text = rest.rpartition(":")
        if not sep2 or not host:
            raise MavferryError(f"{bad}: expected {scheme}:HOST:PORT")
        if not _HOST.match(host):
            raise MavferryError(f"{bad}: {host!r} is not a host name or address")
        if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
            raise MavferryError(f"{bad}: port {port_text!r} is not a number in 1..65535")
        return url
    device, comma, baud_text = url.partition(",")
    if comma and (not baud_text.isdigit() or not 1 <= int(baud_text) <= MAX_BAUD):
        raise MavferryError(f"{bad}: baud rate {baud_text!r} is not a number in 1..{MAX_BAUD:,}")
    if re.fullmatch(r"COM\d+", device, flags=re.IGNORECASE):
        return url
    if sep and not device.startswith(("/", ".")):
        known = ", ".join(f"{s}:" for s in NETWORK_SCHEMES)
        raise MavferryError(
            f"{bad}: unknown connection type {scheme!r} (use {known} or a serial device)"
        )
    try:
        mode = Path(device).stat().st_mode
    except OSError:
        return url  # opening it says why (no such device, permission), as a failed operation
    if not stat.S_ISCHR(mode):
        raise MavferryError(f"{bad}: {device} is not a serial device")
    return url


def check_listen_port_free(url: str) -> None:
    """MavferryError (exit 1) when ``url`` listens on UDP (``udp:``/``udpin:``) at a port
    another socket holds. pymavlink binds with SO_REUSEADDR, and on Linux two UDP sockets
    that both set it share a port: a second stub or ground station would bind without an
    error and steal the datagrams. A probe bind *without* SO_REUSEADDR fails on a port in use."""
    scheme, _, rest = url.partition(":")
    if scheme.lower() not in ("udp", "udpin"):
        return
    host, _, port_text = rest.rpartition(":")
    host = host.strip("[]")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        with socket.socket(family, socket.SOCK_DGRAM) as probe:
            probe.bind((host, int(port_text)))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise MavferryError(
                f"--connect {url}: UDP port {port_text} on {host} is already in use (another "
                "sitl-stub, MAVProxy or ground station listens there): pick another port",
                exit_code=1,
            ) from None
        # another failure (an address not of this machine) is the connection's to report
