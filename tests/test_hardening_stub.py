"""The stub cannot be jammed (issue 15): one truncated MAVLink 2 frame from any socket used to
stall its single parser and swallow the next client's messages. Each datagram is parsed on
its own now; stub flags are bounded; ``--connect`` strings are checked in one place."""

from __future__ import annotations

import random
import socket
import subprocess
import sys

import pytest

from mavferry.core.errors import MavferryError
from mavferry.core.geo import destination
from mavferry.link.driver import VehicleLink
from mavferry.link.urls import check_connect_url
from mavferry.mission.items import Mission, MissionItem, mavlink
from sitl_stub.datagrams import DatagramReader

M = mavlink
HOME = (47.397742, 8.545594, 488.0)

#: A MAVLink 2 header claiming a 255-byte payload, and only 2 bytes of it: 12 bytes.
TRUNCATED = bytes([0xFD, 255, 0, 0, 0, 255, 190, 0, 0, 0]) + b"\x00\x00"


def mission(n: int = 20) -> Mission:
    items = [
        MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, lat_deg=HOME[0], lon_deg=HOME[1],
                    alt_m=HOME[2]),
        MissionItem(M.MAV_CMD_NAV_TAKEOFF, alt_m=25.0),
    ]  # fmt: skip
    for k in range(n):
        lat, lon = destination(HOME[0], HOME[1], 360 * k / n, 300.0)
        items.append(MissionItem(M.MAV_CMD_NAV_WAYPOINT, lat_deg=lat, lon_deg=lon, alt_m=25.0))
    items.append(MissionItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return Mission(tuple(items))


class _FakeUdp:
    """What DatagramReader needs of a pymavlink mavudp: recv() one datagram, post_message."""

    def __init__(self, datagrams: list[bytes]) -> None:
        self.datagrams = list(datagrams)
        self.posted: list[object] = []

    def recv(self) -> bytes:
        return self.datagrams.pop(0) if self.datagrams else b""

    def post_message(self, m: object) -> None:
        self.posted.append(m)


def test_a_truncated_frame_costs_only_its_own_datagram():
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    hb = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)
    ping = M.MAVLink_mission_request_list_message(1, 1, 0).pack(mav)
    reader = DatagramReader(_FakeUdp([TRUNCATED, hb, TRUNCATED + hb, hb + ping]))
    got = []
    while (m := reader.recv_msg()) is not None:
        got.append(m.get_type())
    # the heartbeat after the truncated frame arrives whole; inside one datagram, a
    # truncated frame may still spoil what follows it, never another datagram
    assert got.count("HEARTBEAT") >= 2 and got[0] == "HEARTBEAT"
    assert got[-2:] == ["HEARTBEAT", "MISSION_REQUEST_LIST"]
    assert reader.dropped_bytes >= len(TRUNCATED)


@pytest.mark.sitl
def test_one_truncated_frame_does_not_jam_the_stub(start_stub):
    stub = start_stub(speedup=0, home=HOME)
    hostile = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        hostile.sendto(TRUNCATED, ("127.0.0.1", stub.port))
        for _ in range(3):
            with VehicleLink.connect(stub.url, timeout=5) as link:
                assert len(link.download()) == 1
            hostile.sendto(TRUNCATED, ("127.0.0.1", stub.port))
    finally:
        hostile.close()
    assert stub.alive()


@pytest.mark.sitl
def test_fuzz_hostile_datagrams_between_uploads(start_stub):
    """Before each of three uploads (and their verification downloads), a second socket sends
    100 seeded hostile datagrams: headers claiming any length, random bytes, corrupted real
    frames, and last a truncated frame, then falls quiet. Every download (of what the
    previous round uploaded) and every upload completes."""
    stub = start_stub(speedup=0, home=HOME)
    rng = random.Random(1515)
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    real = M.MAVLink_mission_request_list_message(1, 1, 0).pack(mav)
    hostile = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held = 1  # the stub holds home only
    try:
        for n in (20, 5, 40):
            for _ in range(99):
                kind = rng.randrange(3)
                if kind == 0:
                    data = bytes([0xFD, rng.randrange(256), 0, 0, rng.randrange(256), 255, 190])
                    data += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 6)))
                elif kind == 1:
                    data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
                else:
                    buf = bytearray(real)
                    buf[rng.randrange(len(buf))] ^= 0xFF
                    data = bytes(buf[: rng.randrange(1, len(buf) + 1)])
                hostile.sendto(data, ("127.0.0.1", stub.port))
            hostile.sendto(TRUNCATED, ("127.0.0.1", stub.port))
            with VehicleLink.connect(stub.url, timeout=5) as link:
                assert len(link.download()) == held
                m = mission(n)
                link.upload(m)
                link.verify(m)
                held = len(m)
    finally:
        hostile.close()
    assert stub.alive()


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--sysid", "300"),
        ("--sysid", "0"),
        ("--speedup", "inf"),
        ("--speed-m-s", "nan"),
        ("--prearm-s", "1e308"),
        ("--parent-pid", "99999999999999999999"),
        ("--home", "1,2,inf"),
    ],
)
def test_stub_flags_are_bounded(flag, value):
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_stub", flag, value, "--exit-idle-s", "1"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert proc.returncode == 2
    assert f"argument {flag}" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    ("url", "msg"),
    [
        ("udpout:127.0.0.1:99999", "port '99999' is not a number in 1..65535"),
        ("udpin:127.0.0.1:0", "port '0'"),
        ("tcp:127.0.0.1", "expected tcp:HOST:PORT"),
        ("udp::14550", "expected udp:HOST:PORT"),
        ("udpout:bad host:14550", "is not a host name"),
        ("udpout:ho$t:14550", "is not a host name"),
        ("bogus:1:2", "unknown connection type 'bogus'"),
        ("/dev/ttyUSB0,fast", "baud rate 'fast'"),
        ("/dev/ttyUSB0,0", "baud rate '0'"),
        (__file__, "is not a serial device"),
        ("", "empty"),
    ],
)
def test_connect_urls_are_checked(url, msg):
    with pytest.raises(MavferryError, match=msg) as exc:
        check_connect_url(url)
    assert exc.value.exit_code == 2


@pytest.mark.parametrize(
    "url",
    ["udpout:127.0.0.1:14550", "udpin:0.0.0.0:14550", "tcp:localhost:5760",
     "tcpin:127.0.0.1:5760", "/dev/ttyUSB0", "/dev/ttyUSB0,57600", "COM3,115200"],
)  # fmt: skip
def test_connect_urls_accepted(url):
    assert check_connect_url(url) == url


def test_connect_overflow_port_is_one_line_on_every_command(capsys, tmp_path):
    from mavferry.cli import main

    for argv in (
        ["download", "--connect", "udpout:127.0.0.1:99999", "-o", str(tmp_path / "m.waypoints")],
        ["clear", "--connect", "udpout:127.0.0.1:99999"],
    ):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.count("\n") == 1 and "65535" in err


def test_serial_connect_needs_no_extra_install():
    """pyserial is a dependency: a serial --connect fails for the device, not for the module."""
    with pytest.raises(MavferryError) as exc:
        VehicleLink.connect("/dev/ttyUSB_mavferry_test", timeout=1)
    assert "serial" not in str(exc.value).lower() or "No module" not in str(exc.value)
    assert "No module named" not in str(exc.value)


def test_a_stub_refusing_its_flags_is_one_line():
    from mavferry.link.stub import LocalStub

    stub = LocalStub(extra_args=("--sysid", "300"))
    with pytest.raises(MavferryError) as exc:
        stub.start()
    assert "\n" not in str(exc.value) and "--sysid: 300: must be an integer in 1..255" in str(
        exc.value
    )
    assert not stub.log_path.exists()  # its log is gone with it: nothing left in the temp folder


@pytest.mark.sitl
def test_upload_verifies_an_altitude_only_float32_holds(start_stub):
    """1e30 m goes to the vehicle as a float32 and comes back ~1e23 m away: the same value."""
    from dataclasses import replace

    stub = start_stub(speedup=0, home=HOME)
    m = mission(3)
    items = list(m.items)
    items[3] = replace(items[3], alt_m=1e30)
    odd = Mission(tuple(items))
    with VehicleLink.connect(stub.url, timeout=5) as link:
        link.upload(odd)
        got = link.verify(odd)
    assert got.items[3].alt_m != 1e30
