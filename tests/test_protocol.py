"""The mission protocol state machines against the stub's server, with scripted loss,
duplication and reordering on a simulated clock (no sockets)."""

from __future__ import annotations

import heapq
import itertools
import math
import random
import struct
from dataclasses import astuple

import pytest

from mavferry.link.protocol import (
    ClearClient,
    CommandClient,
    DownloadClient,
    Timing,
    UploadClient,
)
from mavferry.mission.items import Mission, MissionItem, WireItem, mavlink, to_wire
from sitl_stub.mission_server import MissionServer

GCS = (255, 190)
VEH = (1, 1)
HOME = WireItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
                0, 0, 0, 0, 473977420, 85455940, 488.0)  # fmt: skip


def wire(msg, src):
    """Pack and decode a message as the wire would (exercises the encoding)."""
    buf = msg.pack(mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
    return mavlink.MAVLink(None).decode(bytearray(buf))


def mission(n: int) -> list[WireItem]:
    items = [MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL, lat_deg=47.39,
                         lon_deg=8.54, alt_m=488.0)]  # fmt: skip
    for k in range(1, n):
        items.append(
            MissionItem(
                mavlink.MAV_CMD_NAV_WAYPOINT,
                param1=k % 7,
                lat_deg=47.39 + k * 1e-4,
                lon_deg=8.54 - k * 3e-5,
                alt_m=30.0 + k,
            )
        )
    return to_wire(Mission(tuple(items)))


def simulate(client, server, *, drop=0.0, dup=0.0, reorder=0.0, seed=0, until=120.0,
             drop_fn=None, dt=0.002):  # fmt: skip
    """Run client against server; return (end time, messages the client sent)."""
    rng = random.Random(seed)
    q: list = []
    counter = itertools.count()
    sent = []
    t = 0.0

    def post(msgs, dest, src):
        for m in msgs:
            if dest == "server":
                sent.append(m)
            if drop_fn is not None and drop_fn(m, dest):
                continue
            if rng.random() < drop:
                continue
            for _ in range(2 if rng.random() < dup else 1):
                delay = 0.001 + (rng.random() * 0.2 if rng.random() < reorder else 0.0)
                heapq.heappush(q, (t + delay, next(counter), dest, wire(m, src)))

    post(client.start(t), "server", GCS)
    while not client.done and t < until:
        t = round(t + dt, 6)
        while q and q[0][0] <= t:
            _, _, dest, m = heapq.heappop(q)
            if dest == "server":
                post(server.handle(m, t), "client", VEH)
            else:
                post(client.on_message(m, t), "server", VEH and GCS)
        post(client.on_tick(t), "server", GCS)
        post(server.tick(t), "client", VEH)
    return t, sent


def new_server(**kw) -> MissionServer:
    commits = []
    server = MissionServer(lambda: HOME, commits.append, **kw)
    server.commits = commits  # type: ignore[attr-defined]
    return server


def test_upload_and_download_clean():
    items = mission(20)
    server = new_server()
    up = UploadClient(target=VEH, items=items)
    t, _ = simulate(up, server)
    assert up.done and up.error is None and server.items == items
    assert t < 0.2
    down = DownloadClient(target=VEH)
    simulate(down, server)
    assert down.error is None
    assert down.received[0] == HOME  # seq 0 is the vehicle's home
    assert down.received[1:] == items[1:]


@pytest.mark.parametrize("seed", range(8))
def test_upload_lossy_dup_reorder_is_all_or_nothing(seed):
    items = mission(30)
    server = new_server()
    old = mission(3)
    server.items = list(old)
    up = UploadClient(target=VEH, items=items)
    simulate(up, server, drop=0.2, dup=0.2, reorder=0.3, seed=seed)
    assert up.done
    if up.error is None:
        assert server.items == items
    else:
        assert "retries" in up.error and server.items == old


def test_upload_lossy_mostly_succeeds():
    ok = 0
    for seed in range(10):
        server = new_server()
        up = UploadClient(target=VEH, items=mission(30))
        simulate(up, server, drop=0.2, seed=100 + seed)
        ok += up.error is None
    assert ok >= 8


@pytest.mark.parametrize("seed", range(6))
def test_download_lossy_dup_reorder(seed):
    items = mission(25)
    server = new_server()
    server.items = items
    down = DownloadClient(target=VEH)
    simulate(down, server, drop=0.15, dup=0.3, reorder=0.3, seed=seed)
    assert down.done
    if down.error is None:
        assert down.received[1:] == items[1:]
    else:
        assert "retries" in down.error


def test_lost_final_ack_is_answered_again():
    items = mission(5)
    server = new_server()
    dropped = []

    def drop_first_ack(m, dest):
        if m.get_type() == "MISSION_ACK" and not dropped:
            dropped.append(m)
            return True
        return False

    up = UploadClient(target=VEH, items=items)
    simulate(up, server, drop_fn=drop_first_ack)
    assert dropped and up.error is None and up.retries_used == 1


def test_no_vehicle_fails_after_five_retries_of_count():
    up = UploadClient(target=VEH, items=mission(3))
    sent = up.start(0.0)
    t = 0.0
    for k in range(1, 3000):
        t = k / 100
        sent += up.on_tick(t)
        if up.done:
            break
    assert up.error is not None and "5 retries" in up.error
    assert [m.get_type() for m in sent] == ["MISSION_COUNT"] * 6
    assert t == pytest.approx(1.5 * 6, abs=0.02)


def test_download_item_timeout_is_250_ms_and_only_missing_items_are_asked_again():
    down = DownloadClient(target=VEH, timing=Timing(window=3))
    down.start(0.0)
    count = wire(mavlink.MAVLink_mission_count_message(*GCS, 5, 0), VEH)
    first = down.on_message(count, 0.1)  # a 100 ms round trip: 4 of them exceed the spec's 250
    assert [m.seq for m in first] == [0, 1, 2]  # a window of 3 in flight
    assert down.deadline == pytest.approx(0.35)
    items = mission(5)
    item1 = wire(mavlink.MAVLink_mission_item_int_message(*GCS, *astuple(items[1])[:-1], 0), VEH)
    assert [m.seq for m in down.on_message(item1, 0.2)] == [3]  # topped up
    out = down.on_tick(0.35)
    assert [m.get_type() for m in out] == ["MISSION_REQUEST_INT"] * 2
    assert [m.seq for m in out] == [0, 2]  # 1 arrived, 3 is not late yet


def test_timeouts_shrink_to_four_observed_round_trips_but_never_give_up_sooner():
    down = DownloadClient(target=VEH, rtt_s=0.01)  # measured by an earlier exchange
    down.start(0.0)
    assert down.deadline == pytest.approx(0.05)  # max(min_timeout 50 ms, 4 x 10 ms)
    sent, t = [], 0.0
    while not down.done:
        t = round(t + 0.01, 6)
        sent += down.on_tick(t)
    # six times as many repeats as the spec's 1.5 s timeout would send, same 9 s to give up
    assert down.error is not None and t == pytest.approx(9.0, abs=0.06)
    assert len(sent) > 30


def test_no_space_nack_names_reason_and_keeps_mission():
    server = new_server(max_items=5)
    server.items = mission(2)
    up = UploadClient(target=VEH, items=mission(10))
    simulate(up, server)
    assert up.error is not None and "MAV_MISSION_NO_SPACE" in up.error
    assert server.items == mission(2)


def test_unsupported_frame_mid_upload_keeps_mission():
    items = mission(6)
    bad = items[3]
    items[3] = WireItem(**{**bad.__dict__, "frame": mavlink.MAV_FRAME_LOCAL_NED})
    server = new_server()
    up = UploadClient(target=VEH, items=items)
    simulate(up, server)
    assert up.error is not None and "MAV_MISSION_UNSUPPORTED_FRAME" in up.error
    assert server.items == [] and server.commits == []


def test_nan_and_params_survive_bit_exact():
    items = mission(4)
    items[2] = WireItem(**{**items[2].__dict__, "param3": math.nan, "param4": 1e-30, "z": 123.456})
    server = new_server()
    simulate(UploadClient(target=VEH, items=items), server)
    down = DownloadClient(target=VEH)
    simulate(down, server)
    got = down.received[2]

    def bits(x):
        return struct.pack("<f", x)

    for f in ("param1", "param2", "param3", "param4", "z"):
        assert bits(getattr(got, f)) == bits(getattr(items[2], f))
    assert (got.x, got.y) == (items[2].x, items[2].y)


def test_fence_and_rally_types():
    server = new_server()
    up = UploadClient(target=VEH, items=mission(3), mission_type=mavlink.MAV_MISSION_TYPE_FENCE)
    simulate(up, server)
    assert up.error is not None and "UNSUPPORTED" in up.error
    down = DownloadClient(target=VEH, mission_type=mavlink.MAV_MISSION_TYPE_RALLY)
    simulate(down, server)
    assert down.error is None and down.received == []


def test_clear_and_busy_denied():
    server = new_server()
    server.items = mission(4)
    clear = ClearClient(target=VEH)
    simulate(clear, server)
    assert clear.error is None and server.items == []
    # an upload in progress from someone else is not interrupted
    server.handle(wire(mavlink.MAVLink_mission_count_message(*VEH, 3, 0), (200, 1)), 0.0)
    out = server.handle(wire(mavlink.MAVLink_mission_count_message(*VEH, 3, 0), GCS), 0.0)
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == mavlink.MAV_MISSION_DENIED


def test_server_cancels_silent_upload():
    server = new_server()
    server.handle(wire(mavlink.MAVLink_mission_count_message(*VEH, 3, 0), GCS), 0.0)
    re_requests = [m for t in range(1, 40) for m in server.tick(t * 0.25)]
    assert re_requests[-1].get_type() == "MISSION_ACK"
    assert re_requests[-1].type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert {m.get_type() for m in re_requests[:-1]} == {"MISSION_REQUEST_INT"}
    assert not server.busy


def test_server_answers_several_requests_and_legacy():
    server = new_server()
    server.items = mission(5)
    outs = []
    for seq in (1, 2, 3):
        req = mavlink.MAVLink_mission_request_int_message(*VEH, seq, 0)
        outs += server.handle(wire(req, GCS), 0.0)
    assert [m.seq for m in outs] == [1, 2, 3]
    legacy = server.handle(wire(mavlink.MAVLink_mission_request_message(*VEH, 4, 0), GCS), 0.0)
    assert legacy[0].get_type() == "MISSION_ITEM"
    assert round(legacy[0].x * 1e7) == server.items[4].x


def test_command_client_in_progress_then_accept_and_refusal():
    cmd = CommandClient(target=VEH, command=mavlink.MAV_CMD_COMPONENT_ARM_DISARM, params=(1,))
    first = cmd.start(0.0)[0]
    assert first.confirmation == 0
    again = cmd.on_tick(1.5)[0]
    assert again.confirmation == 1
    ack = mavlink.MAVLink_command_ack_message
    cmd.on_message(wire(ack(400, mavlink.MAV_RESULT_IN_PROGRESS, 0, 0, *GCS), VEH), 1.6)
    assert not cmd.done and cmd.deadline == pytest.approx(3.1)
    cmd.on_message(wire(ack(400, mavlink.MAV_RESULT_ACCEPTED, 0, 0, *GCS), VEH), 1.7)
    assert cmd.done and cmd.error is None
    no = CommandClient(target=VEH, command=400, params=(1,), timing=Timing())
    no.start(0.0)
    no.on_message(wire(ack(400, mavlink.MAV_RESULT_FAILED, 0, 0, *GCS), VEH), 0.1)
    assert no.error is not None and "MAV_RESULT_FAILED" in no.error


def test_stale_accept_before_requests_is_ignored():
    up = UploadClient(target=VEH, items=mission(3))
    up.start(0.0)
    up.on_message(wire(mavlink.MAVLink_mission_ack_message(*GCS, 0, 0), VEH), 0.01)
    assert not up.done
