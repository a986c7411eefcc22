"""mavferry against ArduPilot itself: the ArduCopter SITL of ``../shared/ardupilot/``.

What a stub PASS cannot show: that uploads, downloads and verification survive a real
autopilot's storage, that the arming sequence holds, and that a real ArduCopter flies
the planned timeline. Each test starts its own SITL instance (``-I N`` on free ports, in
its own temporary folder) and stops it by PID at teardown, also on failure. Skipped,
with the reason, where the binary is absent (a user's fresh clone has no ``../shared``).
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mavferry.core.route import Route
from mavferry.core.scenario import load_scenario
from mavferry.link.driver import VehicleLink
from mavferry.link.normalise import compare_missions, version_text
from mavferry.mission.compiler import compile_mission
from mavferry.mission.formats import read_mission, write_mission
from mavferry.pipeline.validate import VEHICLE_PARAMS
from mavferry.timing.flight import scenario_flight

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "ardupilot"
BINARY = SHARED / "arducopter"
DEFAULTS = SHARED / "copter.parm"
HOME = "41.300000,-7.750000,100,0"
RECORDED = json.loads((ROOT / "tests" / "data" / "ardupilot" / "identity.json").read_text())
ROUTES = {1: "A,B,C,D,C,B", 2: "A,B,C,D,B", 3: "A,F,B,C,E,D,C,B", 4: "A,F,E,D,F,B,C,B"}

pytestmark = [
    pytest.mark.ardupilot,
    pytest.mark.skipif(
        not BINARY.is_file(),
        reason=f"ArduCopter SITL not found at {BINARY} (../shared/ardupilot/arducopter)",
    ),
]


def _ports(instance: int) -> tuple[list[int], list[int]]:
    """TCP and UDP ports ArduCopter SITL ``-I instance`` binds (seen with ss on this build)."""
    base = 10 * instance
    return [5760 + base, 5762 + base, 5763 + base], [5501 + base]


def _free(instance: int) -> bool:
    tcp, udp = _ports(instance)
    for kind, ports in ((socket.SOCK_STREAM, tcp), (socket.SOCK_DGRAM, udp)):
        for port in ports:
            with socket.socket(socket.AF_INET, kind) as s:
                try:
                    s.bind(("0.0.0.0", port))
                except OSError:
                    return False
    return True


class ArduCopter:
    """One SITL process in its own folder on a free instance; ``url`` is its MAVLink port.

    For a fleet: ``sysid`` sets the system id at boot (a second defaults file), and
    ``taken`` (shared by the fleet's instances) keeps two of them off one ``-I``."""

    def __init__(
        self,
        workdir: Path,
        sysid: int | None = None,
        taken: set[int] | None = None,
        defaults_extra: str | None = None,
    ) -> None:
        self.workdir, self.sysid = workdir, sysid
        self.defaults_extra = defaults_extra  # a further defaults file (SIM_WIND_*, issue 23)
        self.taken = set() if taken is None else taken
        self.proc: subprocess.Popen[bytes] | None = None
        self.url = ""
        self.log = workdir / "arducopter.log"

    def start(self) -> ArduCopter:
        self.workdir.mkdir(parents=True, exist_ok=True)
        defaults = str(DEFAULTS)
        if self.sysid is not None:
            parm = self.workdir / "sysid.parm"
            # this build (master of July 2025, 4.7.0-dev) calls SYSID_THISMAV MAV_SYSID: a
            # defaults line with the old name is ignored without a word (both answered as 1)
            parm.write_text(f"MAV_SYSID {self.sysid}\n")
            defaults += f",{parm}"
        if self.defaults_extra is not None:
            defaults += f",{self.defaults_extra}"
        rng = random.Random(os.getpid() ^ time.monotonic_ns() ^ (self.sysid or 0))
        for _ in range(20):
            instance = rng.randrange(10, 250)  # -I is a uint8 in SITL: 376 would be 120
            if instance in self.taken or not _free(instance):
                continue
            port = _ports(instance)[0][0]
            with self.log.open("wb") as log:
                self.proc = subprocess.Popen(
                    [str(BINARY), "-w", "--model", "+", "--speedup", "40", f"-I{instance}",
                     "--defaults", defaults, "--home", HOME, "--sim-address=127.0.0.1"],
                    cwd=self.workdir, stdin=subprocess.DEVNULL, stdout=log,
                    stderr=subprocess.STDOUT,
                )  # fmt: skip
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and self.proc.poll() is None:
                # its stdout is block-buffered while it waits for a connection, so probe the
                # port itself (SITL starts on the first connection and listens again after)
                with socket.socket() as probe:
                    probe.settimeout(0.5)
                    if probe.connect_ex(("127.0.0.1", port)) == 0:
                        self.url = f"tcp:127.0.0.1:{port}"
                        self.taken.add(instance)
                        return self
                time.sleep(0.05)
            self.stop()  # lost a race for the ports, or a slow start: try another instance
        raise RuntimeError(f"ArduCopter SITL did not start: {self.log.read_text()[-2000:]}")

    def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.proc = None


@pytest.fixture
def copter(tmp_path: Path) -> Iterator[ArduCopter]:
    sitl = ArduCopter(tmp_path)
    try:
        yield sitl.start()
    finally:
        sitl.stop()


def mavferry(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    """The CLI as a user runs it."""
    return subprocess.run(
        [sys.executable, "-m", "mavferry", *args],
        capture_output=True, text=True, timeout=timeout, cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200"},
    )  # fmt: skip


def scenario_10ms(tmp: Path, n: int, *, hover_s: float | None = None) -> Path:
    """missions/networkN.toml at 10 m/s (a default quad caps at 10.05 m/s)."""
    text = (ROOT / "missions" / f"network{n}.toml").read_text()
    out = []
    for line in text.splitlines():
        if line.startswith("speed_m_s"):
            line = "speed_m_s = 10.0"
        if hover_s is not None and line.startswith("hover_s"):
            line = f"hover_s = {hover_s}"
        out.append(line)
    path = tmp / f"network{n}-10ms{'' if hover_s is None else f'-hover{hover_s:g}'}.toml"
    path.write_text("\n".join(out) + "\n")
    return path


def compiled(tmp: Path, n: int, *, hover_s: float | None = None) -> tuple[Path, Path]:
    """The scenario at 10 m/s and its route compiled for 3 laps (what ``mavferry compile
    SCENARIO --route R --laps 3 --kinematics multicopter`` writes)."""
    sc = scenario_10ms(tmp, n, hover_s=hover_s)
    wp = sc.with_suffix(".waypoints")
    scenario = load_scenario(sc)
    route = Route(tuple(ROUTES[n].split(",")))
    write_mission(
        compile_mission(scenario, route, laps=3, flight=scenario_flight(scenario, "multicopter")),
        wp,
    )
    return sc, wp


def test_identity_and_parameters_are_the_recorded_ones(copter):
    with VehicleLink.connect(copter.url, timeout=20) as link:
        assert link.kind == "ardupilot-copter"
        assert link.identify() == version_text(RECORDED["autopilot_version"]["flight_sw_version"])
        params = link.read_params(tuple(VEHICLE_PARAMS))
    for name, value in RECORDED["params"].items():
        if name in params:
            assert params[name] == pytest.approx(value), name
    assert set(params) == set(VEHICLE_PARAMS)


def test_upload_download_verify_network1_to_4(copter, tmp_path):
    for n in (1, 2, 3, 4):
        _, wp = compiled(tmp_path, n)
        up = mavferry("upload", str(wp), "--connect", copter.url, "--timeout-s", "20", "--json")
        assert up.returncode == 0, up.stderr
        assert json.loads(up.stdout)["verified"] is True
        sent = read_mission(wp)
        with VehicleLink.connect(copter.url, timeout=20) as link:
            got = link.download()
        assert compare_missions(sent, got, "ardupilot-copter") == []
        # the vehicle did normalise: byte equality would have failed (the bug of issue 13)
        assert compare_missions(sent, got, "exact") != []


def test_clear_then_the_vehicle_holds_nothing(copter, tmp_path):
    _, wp = compiled(tmp_path, 1)
    assert mavferry("upload", str(wp), "--connect", copter.url).returncode == 0
    cleared = mavferry("clear", "--connect", copter.url)
    assert cleared.returncode == 0, cleared.stderr
    with VehicleLink.connect(copter.url, timeout=20) as link:
        assert link.download_wire() == []  # ArduCopter: MISSION_COUNT 0 after a clear, no home
    back = tmp_path / "after-clear.plan"
    p = mavferry("download", "--connect", copter.url, "-o", str(back))
    assert p.returncode == 1 and "holds no mission" in p.stderr and not back.exists()


def _validate(
    copter: ArduCopter, sc: Path, wp: Path, *extra: str
) -> subprocess.CompletedProcess[str]:
    return mavferry(
        "validate", str(sc), str(wp), "--connect", copter.url, "--timeout-s", "20", *extra
    )


@pytest.mark.slow
def test_validate_network1_multicopter_passes_within_1_percent(copter, tmp_path):
    sc, wp = compiled(tmp_path, 1)
    p = _validate(copter, sc, wp, "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["verdict"] == "PASS" and abs(res["gap"]) < 0.01, res
    assert res["kinematics"] == "multicopter"  # the default with --connect to a multirotor
    assert res["autopilot"].startswith("ArduPilot") and res["laps_flown"] == 3
    assert all(abs(leg["flown_s"] / leg["planned_s"] - 1) < 0.02 for leg in res["legs"]), res


@pytest.mark.slow
def test_validate_network1_planned_constant_fails_with_the_legs_table(copter, tmp_path):
    sc, wp = compiled(tmp_path, 1)
    p = _validate(copter, sc, wp, "--kinematics", "constant")
    assert p.returncode == 1, p.stderr
    assert "legs (mean over laps)" in p.stdout and "verdict: FAIL" in p.stdout
    assert "Traceback" not in p.stderr


@pytest.mark.slow
def test_validate_with_5_s_holds_passes(copter, tmp_path):
    sc, wp = compiled(tmp_path, 1, hover_s=5.0)
    p = _validate(copter, sc, wp, "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["verdict"] == "PASS" and abs(res["gap"]) < 0.01, res


@pytest.mark.slow
def test_run_connect_end_to_end(copter, tmp_path):
    sc = scenario_10ms(tmp_path, 1)
    out = tmp_path / "run"
    p = mavferry("run", str(sc), "--connect", copter.url, "--laps", "3", "--out", str(out))
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert report["verdict"] == "PASS" and report["kinematics"] == "multicopter"
    assert abs(report["validation"]["gap"]) < 0.01
    assert report["validation"]["autopilot"].startswith("ArduPilot")


@pytest.mark.slow
def test_fly_online_delivers_what_the_simulator_predicts(copter):
    """Issue 18: ``mavferry fly`` on a real ArduCopter, one mission rewrite per leg; the
    prediction flies every leg stop to stop under the multicopter law (the default with
    --connect) and the flown AD is within 2 % of it."""
    p = mavferry("fly", "network1", "--connect", copter.url, "--duration-s", "1200",
                 "--timeout-s", "20", "--json")  # fmt: skip
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    res = json.loads(p.stdout)
    assert res["kinematics"] == "multicopter" and res["legs"] >= 20
    assert abs(res["error"]) <= 0.02 and res["overhead_s_per_leg"] < 3.0, res


def test_unreachable_vehicle_is_one_line(tmp_path):
    with contextlib.closing(socket.socket()) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sc, wp = compiled(tmp_path, 1)
    p = mavferry(
        "validate", str(sc), str(wp), "--connect", f"tcp:127.0.0.1:{port}", "--timeout-s", "2"
    )
    assert p.returncode != 0 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr


# ---- batteries (issue 16): sorties against ArduCopter's own BATTERY_STATUS ----


def _quad(tmp: Path, mah: int = 5000) -> Path:
    path = tmp / f"quad{mah}.toml"
    path.write_text(f"[vehicle]\nbattery_mah = {mah}\n")
    return path


def test_a_mission_the_pack_cannot_fly_is_refused_before_take_off(copter, tmp_path):
    sc, wp = compiled(tmp_path, 1)  # 3 laps at 10 m/s: ~90 Wh, a 5 Ah pack has 50.4 usable
    quad = _quad(tmp_path)
    p = mavferry("validate", str(sc), str(wp), "--vehicle", str(quad), "--connect", copter.url)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert "50.4 Wh usable" in lines[0] and "refused before take-off" in lines[0]
    with VehicleLink.connect(copter.url, timeout=20) as link:
        assert link.download_wire() == []  # nothing was uploaded (SITL started with -w)
    out = tmp_path / "whole.waypoints"
    c = mavferry("compile", str(sc), "--route", ROUTES[1], "--laps", "3", "-o", str(out),
                 "--vehicle", str(quad), "--kinematics", "multicopter")  # fmt: skip
    assert c.returncode == 2 and "--sorties" in c.stderr and not out.exists()


@pytest.mark.slow
def test_sorties_fly_on_arducopter_with_the_reserve_intact(copter, tmp_path):
    """compile --sorties, then validate the sortie files with --connect: each sortie
    flown after a MAV_CMD_BATTERY_RESET; energy from BATTERY_STATUS within 3 % of the plan
    (issue target; measured -0.25 / +0.14 %) and above the 20 % reserve at each landing.
    SITL's unlimited pack: a finite one (+:batt5.json) is not refilled by BATTERY_RESET."""
    sc = scenario_10ms(tmp_path, 1)
    quad = _quad(tmp_path)
    out = tmp_path / "m.waypoints"
    c = mavferry("compile", str(sc), "--route", ROUTES[1], "--laps", "2", "-o", str(out),
                 "--vehicle", str(quad), "--kinematics", "multicopter", "--sorties", "--json")  # fmt: skip
    assert c.returncode == 0, c.stderr
    files = [s["file"] for s in json.loads(c.stdout)["sorties"]]
    assert len(files) == 2
    p = mavferry("validate", str(sc), *files, "--vehicle", str(quad), "--kinematics",
                 "multicopter", "--connect", copter.url, "--timeout-s", "20", "--json",
                 timeout=600)  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout)
    assert res["verdict"] == "PASS" and abs(res["gap"]) < 0.01, res
    assert res["autopilot"].startswith("ArduPilot")
    for s in res["sorties"]:
        assert s["visits_flown"] == s["visits_planned"]
        assert s["energy_used_wh"] == pytest.approx(s["energy_planned_wh"], rel=0.03), s
        assert 100 * (1 - s["energy_used_wh"] / 63.0) >= 20.0  # the reserve, from the vehicle
