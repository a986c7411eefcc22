"""Links that end: timeouts that hold, a dead stub named as such, ports in use (issue 25
items 7 and 8).

- ``upload --timeout 5`` against a stub killed mid-transfer gave up after 45.8 s (the
  retries and back-offs of every exchange); now an exchange gives up once nothing at all
  came from the vehicle for ``--timeout`` seconds;
- validate whose own stub was killed reported the stub's start-up banner as the reason;
- a ground side that sees a heartbeat but no armed vehicle after the start, or an
  emergency STATUSTEXT (ArduCopter's ``Crash: Disarming``), waited for the wall timeout;
- a second stub bound a UDP port another stub held and stole its datagrams.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from mavferry.cli import main
from mavferry.core.errors import MavferryError
from mavferry.core.geo import destination
from mavferry.link.driver import LinkSilent, StatusText, VehicleLink, VehicleStatus
from mavferry.link.stub import LocalStub, free_udp_port
from mavferry.mission.items import Mission, MissionItem, mavlink
from mavferry.pipeline.validate import _check_ground

pytestmark = pytest.mark.sitl

HOME = (41.3, -7.75, 0.0)


def long_mission(n: int = 700) -> Mission:
    items = [MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL,
                         lat_deg=HOME[0], lon_deg=HOME[1])]  # fmt: skip
    for k in range(n):
        lat, lon = destination(HOME[0], HOME[1], k % 360, 100.0 + k % 50)
        items.append(MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, lat_deg=lat, lon_deg=lon, alt_m=30))
    return Mission(tuple(items))


@pytest.fixture
def doomed_stub():
    """A stub the test kills (not the shared fixture's: its teardown reports a dead stub)."""
    stub = LocalStub(speedup=0, home=HOME, idle_exit_s=20.0).start()
    yield stub
    stub.stop()
    stub.log_path.unlink(missing_ok=True)


def kill_mid_transfer(monkeypatch: pytest.MonkeyPatch, stub: LocalStub) -> list[float]:
    """Kill ``stub`` when it asks for item 50 of an upload (mid-transfer, deterministically);
    the returned list gets the time of the kill."""
    from mavferry.link.protocol import UploadClient

    killed: list[float] = []
    on_message = UploadClient.on_message

    def wrapped(self: UploadClient, m: object, now: float) -> list[object]:
        if not killed and getattr(m, "seq", -1) >= 50 and stub.proc is not None:
            stub.proc.kill()
            killed.append(time.monotonic())
        return on_message(self, m, now)  # type: ignore[arg-type]

    monkeypatch.setattr(UploadClient, "on_message", wrapped)
    return killed


def test_an_upload_to_a_stub_killed_mid_transfer_gives_up_near_the_timeout(
    doomed_stub, monkeypatch
):
    stub = doomed_stub
    timeout = 2.0
    with VehicleLink.connect(stub.url, timeout=timeout) as link:
        killed = kill_mid_transfer(monkeypatch, stub)
        with pytest.raises(LinkSilent, match=r"went silent during the upload exchange"):
            link.upload(long_mission())
        waited = time.monotonic() - killed[0]
    assert waited < timeout + 2.0, f"gave up {waited:.1f} s after the stub died"


def test_the_cli_upload_gives_up_near_its_timeout(doomed_stub, tmp_path, capsys, monkeypatch):
    from mavferry.mission.formats import write_mission

    stub = doomed_stub
    path = write_mission(long_mission(), tmp_path / "long.waypoints")
    killed = kill_mid_transfer(monkeypatch, stub)
    with pytest.raises(SystemExit) as exc:
        main(["upload", str(path), "--connect", stub.url, "--timeout-s", "2"])
    err = capsys.readouterr().err
    assert killed, err
    waited = time.monotonic() - killed[0]
    assert exc.value.code == 1 and "went silent" in err and err.count("\n") == 1, err
    assert waited < 2.0 + 2.0, f"gave up {waited:.1f} s after the stub died"


def test_a_killed_stub_is_named_as_exited_not_by_its_banner():
    stub = LocalStub(speedup=0, home=HOME).start()
    assert stub.proc is not None
    stub.proc.send_signal(signal.SIGKILL)
    stub.proc.wait(timeout=5)
    with pytest.raises(MavferryError) as exc:
        stub.__exit__(None, None, None)
    msg = str(exc.value)
    assert "the stub exited (killed by SIGKILL)" in msg and "sitl-stub: sysid" not in msg


def test_an_emergency_or_a_vehicle_never_armed_ends_the_flight():
    with pytest.raises(MavferryError, match="reported 'Crash: Disarming'"):
        _check_ground(StatusText(1.0, mavlink.MAV_SEVERITY_EMERGENCY, "Crash: Disarming"),
                      True, 1.0, 15.0, [])  # fmt: skip
    with pytest.raises(MavferryError, match="did not show armed within 15 s"):
        _check_ground(VehicleStatus(1.0, "AUTO", False, 3), False, 15.5, 15.0, [])
    # what a normal flight sees: PreArm texts are CRITICAL, not emergencies
    _check_ground(StatusText(1.0, mavlink.MAV_SEVERITY_CRITICAL, "PreArm: EKF"), False, 1, 15, [])
    _check_ground(VehicleStatus(1.0, "AUTO", True, 4), True, 100.0, 15.0, [])


def test_a_second_stub_on_a_held_port_fails_with_a_clear_line(start_stub):
    stub = start_stub(speedup=0, home=HOME)
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_stub", "--connect", f"udpin:127.0.0.1:{stub.port}",
         "--exit-idle-s", "2"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert proc.returncode == 1
    assert f"UDP port {stub.port} on 127.0.0.1 is already in use" in proc.stderr
    with VehicleLink.connect(stub.url, timeout=5) as link:  # the first one still answers
        assert link.target == (1, 1)


def test_connect_udpin_on_a_port_in_use_says_so(capsys):
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink binds
        held.bind(("127.0.0.1", port))
        with pytest.raises(SystemExit) as exc:
            main(["clear", "--connect", f"udpin:127.0.0.1:{port}", "--timeout-s", "1"])
    err = capsys.readouterr().err
    assert exc.value.code == 1 and f"UDP port {port} on 127.0.0.1 is already in use" in err


# ---- two ground stations (issue 25 item 9) -------------------------------------------------


def _ring(k: int) -> Mission:
    """A small mission whose waypoints depend on ``k`` (two different missions)."""
    items = [
        MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL, lat_deg=HOME[0],
                    lon_deg=HOME[1]),
        MissionItem(mavlink.MAV_CMD_NAV_TAKEOFF, alt_m=20.0),
    ]  # fmt: skip
    for j in range(4):
        lat, lon = destination(HOME[0], HOME[1], 90.0 * j + 10.0 * k, 300.0)
        items.append(MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, lat_deg=lat, lon_deg=lon, alt_m=20))
    items.append(
        MissionItem(mavlink.MAV_CMD_DO_JUMP, mavlink.MAV_FRAME_MISSION, param1=2, param2=1)
    )
    items.append(MissionItem(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return Mission(tuple(items))


def test_a_mission_replaced_by_another_ground_station_voids_the_flight(start_stub):
    from mavferry.pipeline.validate import FlyOptions, fly_mission, still_holds

    stub = start_stub(speedup=100, home=HOME)
    ours, theirs = _ring(0), _ring(1)
    with (
        VehicleLink.connect(stub.url, timeout=5) as link,
        VehicleLink.connect(stub.url, timeout=5, source_system=200) as other,
    ):
        link.upload(ours)
        link.verify(ours)
        still_holds(link, ours, "after the start")  # nothing changed yet: passes
        other.upload(theirs)  # the second station, between our verification and the start
        with pytest.raises(MavferryError, match=r"after the start, the vehicle no longer holds"):
            still_holds(link, ours, "after the start")
        # and during the flight: the other station uploads while we fly
        timer = threading.Timer(0.5, lambda: other.upload(theirs))
        timer.start()
        try:
            with pytest.raises(MavferryError, match="the vehicle no longer holds the mission"):
                fly_mission(link, ours, FlyOptions(idle_timeout_s=10, wall_timeout_s=60),
                            cycle_seqs={2, 3, 4, 5}, max_visits=None)  # fmt: skip
        finally:
            timer.join()


def test_a_udp_link_asks_for_a_wide_receive_buffer():
    """A ground station reading K fast stubs in turn lost MISSION_ITEM_REACHED when the
    default receive buffer (~208 KiB) overflowed during one slow read: UDP links ask for
    UDP_RECEIVE_BUFFER_B (the kernel may cap it at net.core.rmem_max)."""
    from mavferry.link.driver import UDP_RECEIVE_BUFFER_B, open_connection

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        default = probe.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_B)
        granted = probe.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    if granted <= default:
        pytest.skip(f"the kernel grants no receive buffer above its default {default} B")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    conn = open_connection(f"udpout:127.0.0.1:{port}", 255, 190, timeout=1.0)
    try:
        assert conn.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == granted
    finally:
        conn.close()
