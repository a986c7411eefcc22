"""MAVProxy (a real third-party ground station) against sitl-stub: load our .waypoints, save it back."""

from __future__ import annotations

import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from mavferry.core.geo import destination
from mavferry.link.driver import VehicleLink
from mavferry.mission.items import Mission, MissionItem, mavlink, same_item

pytestmark = [pytest.mark.interop, pytest.mark.sitl]
M = mavlink
HOME = (47.397742, 8.545594, 488.0)


def _mavproxy() -> list[str] | None:
    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    return [sys.executable, exe] if Path(exe).exists() else None


class Session:
    """A MAVProxy process fed commands on stdin, its output read line by line."""

    def __init__(self, cmd: list[str], cwd: Path) -> None:
        self.proc = subprocess.Popen(
            cmd, cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1,
        )  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)

    def expect(self, text: str, timeout: float = 15.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"MAVProxy never said {text!r}; it said:\n{''.join(self.seen)}")

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=5)


def test_mavproxy_loads_and_saves_our_waypoints(start_stub, tmp_path):
    mavproxy = _mavproxy()
    if mavproxy is None:
        pytest.skip("MAVProxy is not installed (pip install --no-deps MAVProxy pyserial)")
    from mavferry.mission.formats import read_mission, write_mission

    items = [
        MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, lat_deg=HOME[0], lon_deg=HOME[1],
                    alt_m=HOME[2]),
        MissionItem(M.MAV_CMD_NAV_TAKEOFF, alt_m=30.0),
        MissionItem(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, param1=1, param2=12.5,
                    param3=-1),
    ]  # fmt: skip
    for k in range(5):
        lat, lon = destination(HOME[0], HOME[1], 72.0 * k, 400.0 + 37.0 * k)
        items.append(MissionItem(M.MAV_CMD_NAV_WAYPOINT, param1=k, lat_deg=lat, lon_deg=lon,
                                 alt_m=30.0 + k))  # fmt: skip
    items += [
        MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, param1=3, param2=4),
        MissionItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH),
    ]
    mission = Mission(tuple(items))
    write_mission(mission, tmp_path / "ours.waypoints")
    stub = start_stub(speedup=1, home=HOME)
    session = Session(
        [*mavproxy, f"--master={stub.url}", "--default-modules=wp,param,mode,arm,cmdlong",
         "--state-basedir", str(tmp_path)],
        tmp_path,
    )  # fmt: skip
    try:
        session.expect("online system 1")
        session.send("wp load ours.waypoints")
        session.expect("Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
        session.send("wp save back.waypoints")
        session.expect(f"Saved {len(mission)} waypoints to back.waypoints")
        session.send("mode GUIDED")
        session.expect("GUIDED>")
        session.send("exit")
    finally:
        session.close()
    back = read_mission(tmp_path / "back.waypoints")
    assert len(back) == len(mission)
    for a, b in zip(mission.items, back.items, strict=True):
        # MAVProxy keeps downloaded items as MISSION_ITEM (float32 lat/lon) and saves with %f
        assert same_item(a, b, tol_deg=5e-6), (a, b)
    # what MAVProxy uploaded is exactly what we wrote, to the degE7
    with VehicleLink.connect(stub.url, timeout=5) as link:
        held = link.download()
    for a, b in zip(mission.items[1:], held.items[1:], strict=True):
        assert same_item(a, b), (a, b)
