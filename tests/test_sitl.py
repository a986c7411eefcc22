"""UDP loopback against a real ``sitl-stub`` process: link, CLI, flight timing, robustness."""

from __future__ import annotations

import itertools
import json
import math
import random
import socket
import struct
import subprocess
import sys
import time

import pytest

from mavferry.cli import main as cli_main
from mavferry.core.errors import MavferryError
from mavferry.core.geo import destination, distance_m
from mavferry.link.driver import ItemReached, VehicleLink, VehicleStatus
from mavferry.link.stub import free_udp_port
from mavferry.mission.items import Mission, MissionItem, mavlink, same_item

pytestmark = pytest.mark.sitl
M = mavlink
HOME = (47.397742, 8.545594, 488.0)


def ring(n: int = 4, dist: float = 600.0, hold: float = 4.0, speed: float = 12.0, laps: int = 2):
    items = [
        MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, lat_deg=HOME[0], lon_deg=HOME[1],
                    alt_m=HOME[2]),
        MissionItem(M.MAV_CMD_NAV_TAKEOFF, alt_m=25.0),
        MissionItem(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, param1=1, param2=speed,
                    param3=-1),
    ]  # fmt: skip
    for k in range(n):
        lat, lon = destination(HOME[0], HOME[1], 360 * k / n, dist)
        items.append(MissionItem(M.MAV_CMD_NAV_WAYPOINT, param1=hold, lat_deg=lat, lon_deg=lon,
                                 alt_m=25.0))  # fmt: skip
    items.append(MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, param1=3, param2=laps - 1))
    items.append(MissionItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return Mission(tuple(items))


def test_upload_verify_download_clear(start_stub):
    stub = start_stub(speedup=0, home=HOME)
    mission = ring()
    with VehicleLink.connect(stub.url, timeout=5) as link:
        assert link.target == (1, 1)
        t0 = time.monotonic()
        link.upload(mission)
        got = link.verify(mission)
        assert time.monotonic() - t0 < 1.0
        assert same_item(got.items[0], mission.items[0])  # home at seq 0 = the stub's home
        link.clear()
        assert len(link.download()) == 1  # only home remains, as on ArduPilot


def test_flown_reached_times_match_distance_over_speed(start_stub):
    stub = start_stub(speedup=0, home=HOME)
    mission = ring(speed=12.0, hold=4.0)
    wps = mission.items[3:7]
    reached: list[tuple[int, float]] = []
    with VehicleLink.connect(stub.url, timeout=5) as link:
        link.upload(mission)
        link.request_telemetry(10.0)
        link.arm_and_start()
        for ev in link.events(idle_timeout_s=5):
            if isinstance(ev, ItemReached):
                reached.append((ev.seq, ev.time_s))
            if isinstance(ev, VehicleStatus) and not ev.armed and reached:
                break
    seqs = [s for s, _ in reached]
    assert 1 not in seqs and 7 not in seqs  # takeoff coalesced with DO_CHANGE_SPEED; no DO_JUMP
    assert seqs == [2, 3, 4, 5, 6, 3, 4, 5, 6, 8]
    for (s0, t0), (s1, t1) in itertools.pairwise(reached[1:-1]):
        a, b = wps[s0 - 3], wps[s1 - 3]
        expected = distance_m(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg) / 12.0 + 4.0
        assert t1 - t0 == pytest.approx(expected, rel=5e-3)


def test_arming_is_retried_until_prearm_passes(start_stub):
    stub = start_stub(speedup=1, home=HOME, extra_args=("--prearm-s", "1.5"))
    with VehicleLink.connect(stub.url, timeout=5) as link:
        link.upload(ring())
        link.arm_and_start(timeout=10)
        assert link.poll(0.3) is not None and link.status is not None and link.status.armed
    stub2 = start_stub(speedup=1, home=HOME, extra_args=("--prearm-s", "100"))
    with (
        VehicleLink.connect(stub2.url, timeout=5) as link,
        pytest.raises(MavferryError, match=r"would not arm within 1 s.*PreArm"),
    ):
        link.arm_and_start(timeout=1)


def test_no_heartbeat_is_a_clean_error_within_the_timeout():
    t0 = time.monotonic()
    with pytest.raises(MavferryError) as err:
        VehicleLink.connect(f"udpout:127.0.0.1:{free_udp_port()}", timeout=0.5)
    assert err.value.exit_code == 1 and "no heartbeat" in str(err.value)
    assert time.monotonic() - t0 < 2.0


def test_stub_sending_first_with_udpout():
    from mavferry.link.stub import LocalStub

    port = free_udp_port()
    with (
        LocalStub(speedup=1, extra_args=("--connect", f"udpout:127.0.0.1:{port}")),
        VehicleLink.connect(f"udpin:127.0.0.1:{port}", timeout=5) as link,
    ):
        assert link.target == (1, 1)
        assert len(link.download()) == 1


def test_cli_upload_start_download_clear(start_stub, tmp_path, capsys):
    from mavferry.mission.formats import read_mission, write_mission

    stub = start_stub(speedup=1, home=HOME)
    src = tmp_path / "m.waypoints"
    mission = ring()
    write_mission(mission, src)
    with pytest.raises(SystemExit) as code:
        cli_main(["upload", str(src), "--connect", stub.url, "--json"])
    assert code.value.code in (0, None)
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"file", "items", "sysid", "compid", "verified", "comparison", "started"}
    assert (doc["file"], doc["items"], doc["verified"], doc["started"]) == (
        str(src),
        len(mission),
        True,
        False,
    )
    with pytest.raises(SystemExit) as code:
        cli_main(["upload", str(src), "--connect", stub.url, "--start", "--timeout-s", "5"])
    assert code.value.code in (0, None)
    assert "verified" in capsys.readouterr().out
    out = tmp_path / "back.plan"
    with pytest.raises(SystemExit) as code:
        cli_main(["download", "--connect", stub.url, "-o", str(out)])
    assert code.value.code in (0, None)
    back = read_mission(out)
    assert all(same_item(a, b) for a, b in zip(mission.items[1:], back.items[1:], strict=True))
    with pytest.raises(SystemExit) as code:
        cli_main(["download", "--connect", stub.url, "-o", str(out)])
    assert code.value.code == 2 and "already exists" in capsys.readouterr().err
    with pytest.raises(SystemExit) as code:
        cli_main(["download", "--connect", stub.url, "-o", str(out), "--force", "--json"])
    assert code.value.code in (0, None)
    doc = json.loads(capsys.readouterr().out)
    assert doc["output"] == str(out) and doc["format"] == "plan" and doc["items"] == len(back)
    with pytest.raises(SystemExit) as code:
        cli_main(["clear", "--connect", stub.url, "--json"])
    assert code.value.code in (0, None)
    assert json.loads(capsys.readouterr().out)["cleared"] is True
    with pytest.raises(SystemExit) as code:
        cli_main(["download", "--connect", stub.url, "-o", str(out), "--force", "--json"])
    assert json.loads(capsys.readouterr().out)["items"] == 1  # only the home item is left


def test_cli_unreachable_exits_1_with_one_line(capsys):
    t0 = time.monotonic()
    with pytest.raises(SystemExit) as code:
        cli_main(
            ["clear", "--connect", f"udpout:127.0.0.1:{free_udp_port()}", "--timeout-s", "0.5"]
        )
    err = capsys.readouterr().err
    assert code.value.code == 1 and "no heartbeat" in err and err.count("\n") == 1
    assert time.monotonic() - t0 < 3.0


def _raw(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", port))
    s.settimeout(0.2)
    return s


def _recv_type(s: socket.socket, mav, want: str, timeout: float = 3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            data = s.recv(4096)
        except TimeoutError:
            continue
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == want:
                return m
    return None


def test_heartbeat_params_commands_addressed_to_requester(start_stub):
    stub = start_stub(speedup=1, home=HOME)
    s = _raw(stub.port)
    tx = M.MAVLink(s.makefile("wb", buffering=0), srcSystem=255, srcComponent=230)  # MAVProxy ids
    rx = M.MAVLink(None)
    rx.robust_parsing = True
    tx.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    hb = _recv_type(s, rx, "HEARTBEAT")
    assert hb is not None and (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    tx.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                         0, 0, 0, 0, 0, 0)  # fmt: skip
    ack = _recv_type(s, rx, "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == (
        255,
        230,
    )
    ver = _recv_type(s, rx, "AUTOPILOT_VERSION")
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    tx.command_long_send(1, 1, M.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0)
    home = _recv_type(s, rx, "HOME_POSITION")
    assert home.latitude == round(HOME[0] * 1e7)
    tx.param_set_send(1, 1, b"WPNAV_SPEED", 1234.5, M.MAV_PARAM_TYPE_REAL32)
    pv = _recv_type(s, rx, "PARAM_VALUE")
    assert pv.param_id == "WPNAV_SPEED" and pv.param_value == 1234.5
    tx.param_set_send(1, 1, b"RTL_ALT", math.nan, M.MAV_PARAM_TYPE_REAL32)
    pv = _recv_type(s, rx, "PARAM_VALUE")
    assert struct.pack("<f", pv.param_value) == struct.pack("<f", math.nan)
    tx.command_long_send(1, 1, 42424, 0, 0, 0, 0, 0, 0, 0, 0)
    assert _recv_type(s, rx, "COMMAND_ACK").result == M.MAV_RESULT_UNSUPPORTED
    tx.file_transfer_protocol_send(0, 1, 1, [0, 0, 0, 4] + [0] * 247)  # MAVFTP OpenFileRO
    nak = _recv_type(s, rx, "FILE_TRANSFER_PROTOCOL")
    assert nak.payload[3] == 129  # NAK: clients fall back to the plain protocols
    s.close()


def _fuzz_messages(rng: random.Random, n: int):
    classes = [
        M.MAVLink_mission_count_message, M.MAVLink_mission_item_int_message,
        M.MAVLink_mission_item_message, M.MAVLink_mission_request_int_message,
        M.MAVLink_mission_request_list_message, M.MAVLink_mission_ack_message,
        M.MAVLink_mission_set_current_message, M.MAVLink_mission_clear_all_message,
        M.MAVLink_command_long_message, M.MAVLink_command_int_message,
        M.MAVLink_param_set_message, M.MAVLink_param_request_read_message,
        M.MAVLink_set_mode_message, M.MAVLink_request_data_stream_message,
        M.MAVLink_file_transfer_protocol_message, M.MAVLink_heartbeat_message,
    ]  # fmt: skip
    floats = [math.nan, math.inf, -math.inf, 0.0, -1.0, 1e30, 3.0, 65535.0]
    for _ in range(n):
        cls = rng.choice(classes)
        args = []
        for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
            length = (
                cls.array_lengths[cls.ordered_fieldnames.index(name)]
                if name in cls.ordered_fieldnames
                else 0
            )
            if ftype == "char":
                args.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 17))))
            elif ftype in ("float", "double"):
                v = [rng.choice(floats) for _ in range(length)] if length else rng.choice(floats)
                args.append(v)
            else:
                bits = {"uint8_t": 8, "int8_t": 8, "uint16_t": 16, "int16_t": 16, "uint32_t": 32,
                        "int32_t": 32, "uint64_t": 64, "int64_t": 64}[ftype]  # fmt: skip
                lo, hi = (
                    (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
                    if ftype[0] == "i"
                    else (0, 2**bits - 1)
                )

                def pick(lo=lo, hi=hi):
                    return rng.choice([lo, hi, 0, 1, rng.randint(lo, hi)])

                args.append([pick() for _ in range(length)] if length else pick())
        # aim half of them at the stub, so they reach the handlers
        if "target_system" in cls.fieldnames and rng.random() < 0.7:
            args[cls.fieldnames.index("target_system")] = 1
            if "target_component" in cls.fieldnames:
                args[cls.fieldnames.index("target_component")] = rng.choice([0, 1])
        if cls is M.MAVLink_command_long_message and rng.random() < 0.7:
            args[2] = rng.choice([400, 176, 300, 22, 20, 21, 178, 224, 410, 511, 512, 520])
        yield cls(*args)


def test_garbage_and_fuzzed_messages_leave_the_stub_answering(start_stub):
    stub = start_stub(speedup=0, home=HOME)
    rng = random.Random(5)
    s = _raw(stub.port)
    for _ in range(300):
        s.send(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
    s.send(b"\xfd" * 280)  # MAVLink 2 start bytes with nothing behind them
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    sent = 0
    for msg in _fuzz_messages(rng, 1500):
        try:
            buf = msg.pack(mav)
        except Exception:
            continue
        if rng.random() < 0.2:  # corrupt some: bad CRC / truncated
            buf = bytearray(buf)
            buf[rng.randrange(len(buf))] ^= 0xFF
            buf = bytes(buf[: rng.randrange(1, len(buf) + 1)])
        s.send(bytes(buf))
        sent += 1
    assert sent > 1000
    s.close()
    assert stub.alive()
    with VehicleLink.connect(stub.url, timeout=5) as link:
        mission = ring()
        link.upload(mission)
        link.verify(mission)
    assert stub.alive()


def test_watchdogs_end_an_orphaned_stub(tmp_path):
    from mavferry.link.stub import LocalStub

    idle = LocalStub(speedup=1, idle_exit_s=0.5).start()
    parent = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.5)"])
    orphan = LocalStub(speedup=1, idle_exit_s=60, extra_args=("--parent-pid", str(parent.pid)))
    orphan.start()
    try:
        parent.wait(timeout=5)
        deadline = time.monotonic() + 5
        while (idle.alive() or orphan.alive()) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not idle.alive() and "no ground station" in idle.log()
        assert not orphan.alive() and "parent process" in orphan.log()
    finally:
        for stub in (idle, orphan):
            stub.stop()
            stub.log_path.unlink(missing_ok=True)


def test_nack_names_the_vehicles_reason_and_keeps_the_mission(start_stub):
    stub = start_stub(speedup=0, home=HOME)
    big = Mission(ring().items[:1] + tuple(ring().items[3:4]) * 800)
    with VehicleLink.connect(stub.url, timeout=5) as link:
        link.upload(ring())
        with pytest.raises(MavferryError, match="MAV_MISSION_NO_SPACE") as err:
            link.upload(big)
        assert err.value.exit_code == 1
        link.verify(ring())  # the stored mission is unchanged
