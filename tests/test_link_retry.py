"""Transient refusals, retry budgets, parameter reads and lossy links: the policies on their
own (scripted, no sockets) and the stub's seeded ``--loss-pct`` end to end."""

from __future__ import annotations

import time

import pytest
from test_protocol import GCS, VEH, mission, new_server, simulate, wire

from mavferry.core.errors import MavferryError
from mavferry.link.driver import VehicleLink
from mavferry.link.protocol import (
    Backoff,
    DownloadClient,
    ParamReadClient,
    Timing,
    UploadClient,
    retry_budget,
    transient_reason,
)
from mavferry.link.stub import LocalStub
from mavferry.mission.items import mavlink
from sitl_stub.loss import Loss


def test_retry_budget_is_the_spec_until_the_vehicle_answers_then_follows_the_loss():
    t = Timing()
    assert retry_budget(t, 0, 0) == 5
    assert retry_budget(t, 6, 6) == 5  # nothing answered: no vehicle, give up in 9 s
    assert retry_budget(t, 1000, 0) == 5  # clean link: the spec's count
    at20 = retry_budget(t, 1000, 360)  # 36 % of round trips lost (20 % each way)
    at40 = retry_budget(t, 1000, 640)
    assert 5 < at20 < at40 <= t.max_retries
    assert 0.36 ** (at20 + 1) < t.give_up_probability
    assert retry_budget(t, 1000, 990) == t.max_retries


def failed(**kw: object) -> UploadClient:
    m = UploadClient(items=mission(3))
    for k, v in kw.items():
        setattr(m, k, v)
    return m


def test_transient_reasons():
    b = Backoff(boot_window_s=20.0)
    no_space = mavlink.MAV_MISSION_NO_SPACE
    assert transient_reason(failed(timed_out=True), 100.0, b) == "timeout"
    assert "DENIED" in str(transient_reason(failed(refusal=mavlink.MAV_MISSION_DENIED), 100.0, b))
    assert "NO_SPACE at boot" in str(transient_reason(failed(refusal=no_space), 1.0, b))
    assert transient_reason(failed(refusal=no_space), 30.0, b) is None  # a real limit
    assert transient_reason(failed(refusal=mavlink.MAV_MISSION_UNSUPPORTED_FRAME), 1.0, b) is None


class ScriptedLink(VehicleLink):
    """A VehicleLink whose machines end as scripted: (refusal, timed_out) per attempt."""

    def __init__(self, script: list[tuple[int | None, bool]]) -> None:
        super().__init__(conn=None, target=VEH)
        self.script = list(script)
        self.waits: list[float] = []

    def run(self, machine):  # type: ignore[no-untyped-def]
        refusal, timed_out = self.script.pop(0)
        if refusal is None and not timed_out:
            machine.done = True
            return machine
        machine.refusal, machine.timed_out = refusal, timed_out
        raise MavferryError("vehicle refused the mission: " + str(refusal), exit_code=1)

    def pump(self, timeout: float) -> None:
        self.waits.append(timeout)

    def close(self) -> None:
        pass


def test_no_space_at_boot_is_retried_with_back_off():
    link = ScriptedLink([(mavlink.MAV_MISSION_NO_SPACE, False)] * 2 + [(None, False)])
    link.upload(_mission())
    assert (
        link.waits == [0.5, 1.0]
        and link.attempts == ["storage not ready (MAV_MISSION_NO_SPACE at boot)"] * 2
    )


def test_busy_then_timeout_then_give_up_names_the_reasons_and_attempts():
    denied = mavlink.MAV_MISSION_DENIED
    link = ScriptedLink(
        [(denied, False), (None, True), (denied, False), (denied, False), (denied, False)]
    )
    with pytest.raises(MavferryError) as exc:
        link.upload(_mission())
    msg = str(exc.value)
    assert msg.startswith("vehicle refused the mission")
    assert "5 attempts" in msg and "busy (MAV_MISSION_DENIED)" in msg and "timeout" in msg
    assert link.waits == [0.5, 1.0, 2.0, 4.0]


def test_a_permanent_refusal_is_not_retried():
    link = ScriptedLink([(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, False)])
    with pytest.raises(MavferryError, match=r"^vehicle refused the mission: "):
        link.upload(_mission())
    assert link.waits == []


def test_no_space_long_after_boot_is_a_real_limit():
    link = ScriptedLink([(mavlink.MAV_MISSION_NO_SPACE, False)])
    link.link_up_at = time.monotonic() - 60.0
    with pytest.raises(MavferryError):
        link.upload(_mission())
    assert link.waits == []


def _mission():
    from mavferry.mission.items import from_wire

    return from_wire(mission(4))


def param_value(name: str, value: float):
    m = mavlink.MAVLink_param_value_message(
        name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, 900, 1
    )
    return wire(m, VEH)


def test_param_read_asks_again_only_for_missing_names():
    pr = ParamReadClient(target=VEH, names=("ANGLE_MAX", "WPNAV_SPEED", "WPNAV_JERK"))
    first = pr.start(0.0)
    assert [wire(m, GCS).param_id for m in first] == ["ANGLE_MAX", "WPNAV_SPEED", "WPNAV_JERK"]
    pr.on_message(param_value("WPNAV_SPEED", 1000.0), 0.1)
    pr.on_message(param_value("SOMETHING_ELSE", 1.0), 0.1)
    again = pr.on_tick(1.6)
    assert [wire(m, GCS).param_id for m in again] == ["ANGLE_MAX", "WPNAV_JERK"]
    pr.on_message(param_value("ANGLE_MAX", 3000.0), 1.7)
    pr.on_message(param_value("WPNAV_JERK", 1.0), 1.7)
    assert pr.done and pr.error is None
    assert pr.values == {"WPNAV_SPEED": 1000.0, "ANGLE_MAX": 3000.0, "WPNAV_JERK": 1.0}


def test_param_read_fails_naming_what_never_came():
    pr = ParamReadClient(target=VEH, names=("ANGLE_MAX", "NO_SUCH"))
    pr.start(0.0)
    pr.on_message(param_value("ANGLE_MAX", 3000.0), 0.1)
    t = 0.0
    while not pr.done:
        t += 0.1
        pr.on_tick(t)
    assert pr.error is not None and pr.error.endswith("for NO_SUCH after 5 retries")


@pytest.mark.parametrize("seed", range(5))
def test_download_at_40_percent_loss_each_way_completes(seed):
    """The fixed 5 retries lost a 100-item download at 40 % almost always (0.64^6 per item)."""
    items = mission(100)
    server = new_server()
    server.items = items
    down = DownloadClient(target=VEH)
    simulate(down, server, drop=0.4, seed=seed, until=300.0)
    assert down.error is None and down.received[1:] == items[1:]


@pytest.mark.parametrize("seed", range(3))
def test_upload_at_40_percent_loss_each_way_completes_exactly(seed):
    items = mission(100)
    server = new_server()
    up = UploadClient(target=VEH, items=items)
    simulate(up, server, drop=0.4, seed=seed, until=300.0)
    assert up.error is None and server.items == items


def test_invalid_sequence_mid_upload_is_not_the_end():
    up = UploadClient(target=VEH, items=mission(3))
    up.start(0.0)
    up.on_message(wire(mavlink.MAVLink_mission_request_int_message(*GCS, 0, 0), VEH), 0.01)
    up.on_message(
        wire(
            mavlink.MAVLink_mission_ack_message(*GCS, mavlink.MAV_MISSION_INVALID_SEQUENCE, 0), VEH
        ),
        0.02,
    )
    assert not up.done


def test_loss_is_seeded_and_near_its_rate():
    a, b = Loss(20.0, 7), Loss(20.0, 7)
    seq_a = [a.keep() for _ in range(5000)]
    assert seq_a == [b.keep() for _ in range(5000)]
    assert 0.18 < a.dropped / 5000 < 0.22
    with pytest.raises(ValueError):
        Loss(120.0, 0)


@pytest.mark.sitl
def test_stub_loss_pct_each_way_upload_and_verify_complete():
    from mavferry.link.bench import HOME, ring_mission

    m = ring_mission(n_wp=40, radius_m=300.0, laps=2, hold_s=1.0, speed_m_s=10.0)
    args = ("--loss-pct", "30", "--loss-seed", "3")
    with (
        LocalStub(speedup=1, home=HOME, extra_args=args) as stub,
        VehicleLink.connect(stub.url, timeout=20) as link,
    ):
        link.upload(m)
        link.verify(m)
        assert link.retries_used > 0  # the loss was real


@pytest.mark.sitl
def test_stub_rejects_a_loss_outside_0_100():
    import subprocess
    import sys

    p = subprocess.run(
        [sys.executable, "-m", "sitl_stub", "--loss-pct", "101"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert p.returncode == 2 and "--loss-pct must be within 0..100" in p.stderr
