"""Wind calibration flights on the real ArduCopter SITL (issue 23; not a test module).

Each flight starts its own SITL (``tests/test_ardupilot.py``'s :class:`ArduCopter`) with a
second defaults file setting ``SIM_WIND_SPD``, ``SIM_WIND_DIR`` and ``SIM_WIND_TURB 0``,
swaps the battery (MAV_CMD_BATTERY_RESET), flies the mission compiled by mavferry and
writes one JSON per flight: the vehicle time of every MISSION_ITEM_REACHED, the energy
from BATTERY_STATUS at the end, and the WIND messages ArduPilot sent (its own estimate).

    python tests/wind_calibration.py OUTDIR NAME...     # names: see FLIGHTS
    python tests/wind_calibration.py OUTDIR check 8@90 4@0:sorties ...   # compile + validate

docs/wind.md keeps the figures these flights gave.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_ardupilot import ArduCopter, scenario_10ms  # noqa: E402

from mavferry.core.route import Route  # noqa: E402
from mavferry.core.scenario import load_scenario  # noqa: E402
from mavferry.link.driver import ItemReached, Position, VehicleLink, VehicleStatus  # noqa: E402
from mavferry.mission.compiler import compile_mission  # noqa: E402
from mavferry.mission.items import mavlink  # noqa: E402
from mavferry.pipeline.sorties import _energy_used, _swap  # noqa: E402
from mavferry.timing.flight import scenario_flight  # noqa: E402

#: A cross of two 1500 m legs from A: east (A-B) and north (A-C), flown A,B,A,C.
CROSS = """name = "cross"
[uav]
speed_m_s = {speed}
altitude_m = 40.0
hover_s = 0.0
[home]
lat = 41.300000
lon = -7.750000
[[nodes]]
id = "A"
lat = 41.300000
lon = -7.750000
[[nodes]]
id = "B"
lat = 41.300000
lon = -7.732045
[[nodes]]
id = "C"
lat = 41.313510
lon = -7.750000
[traffic]
default_rate = 0.05
"""

#: name -> (scenario kind, commanded speed, wind speed, wind from deg, route)
FLIGHTS: dict[str, tuple[str, float, float, float]] = {
    "n1-calm": ("n1", 10.0, 0.0, 0.0),
    "n1-4at0": ("n1", 10.0, 4.0, 0.0),
    "n1-4at90": ("n1", 10.0, 4.0, 90.0),
    "n1-8at0": ("n1", 10.0, 8.0, 0.0),
    "n1-8at90": ("n1", 10.0, 8.0, 90.0),
    "n1-8at45": ("n1", 10.0, 8.0, 45.0),
    "n1-4at225": ("n1", 10.0, 4.0, 225.0),
    "cross15-8at90": ("cross", 15.0, 8.0, 90.0),
    "cross15-4at90": ("cross", 15.0, 4.0, 90.0),
    "cross6-4at90": ("cross", 6.0, 4.0, 90.0),
}


def scenario_file(tmp: Path, kind: str, speed: float) -> tuple[Path, str]:
    if kind == "n1":
        return scenario_10ms(tmp, 1), "A,B,C,D,C,B"
    path = tmp / f"cross{speed:g}.toml"
    path.write_text(CROSS.format(speed=speed))
    return path, "A,B,A,C"


def fly_one(out: Path, name: str) -> dict[str, Any]:
    kind, speed, wind, from_deg = FLIGHTS[name]
    work = out / name
    work.mkdir(parents=True, exist_ok=True)
    sc_path, route = scenario_file(work, kind, speed)
    scenario = load_scenario(sc_path)
    mission = compile_mission(scenario, Route(tuple(route.split(","))), laps=3,
                              flight=scenario_flight(scenario, "multicopter")).mission  # fmt: skip
    parm = work / "wind.parm"
    parm.write_text(
        f"SIM_WIND_SPD {wind}\nSIM_WIND_DIR {from_deg}\nSIM_WIND_TURB 0\nSIM_WIND_T 0\nSIM_WIND_T_ALT 40\nLOG_BACKEND_TYPE 0\n"
    )
    sitl = ArduCopter(work, defaults_extra=str(parm))
    t0 = time.monotonic()
    winds: list[dict[str, float]] = []
    reached: list[tuple[int, float]] = []
    try:
        sitl.start()
        with VehicleLink.connect(sitl.url, timeout=30) as link:
            observe = link._observe

            def spy(m: Any) -> None:
                if m.get_type() == "WIND":
                    winds.append({"t": link.time_s, "direction": m.direction,
                                  "speed": m.speed, "speed_z": m.speed_z})  # fmt: skip
                observe(m)

            link._observe = spy  # type: ignore[method-assign]
            for attempt in range(5):
                try:
                    link.upload(mission)
                    break
                except Exception:
                    if attempt == 4:
                        raise
                    link.pump(2.0)
            link.request_telemetry(4.0)
            link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                         mavlink.MAVLINK_MSG_ID_WIND, 1e6)  # fmt: skip
            _swap(link)
            link.arm_and_start()
            armed = False
            low: float | None = None
            for ev in link.events(idle_timeout_s=30):
                if isinstance(ev, ItemReached):
                    reached.append((ev.seq, ev.time_s))
                    if ev.seq == len(mission.items) - 1:
                        break  # RTL reached at touchdown (the copter may stay armed)
                elif isinstance(ev, Position):
                    if reached and reached[-1][0] >= len(mission.items) - 2 and ev.rel_alt_m < 0.2:
                        low = low if low is not None else ev.time_s
                        if ev.time_s - low > 10.0:
                            reached.append((len(mission.items) - 1, low))
                            break  # on the ground at home, not disarmed (wind at 0 m)
                    else:
                        low = None
                elif isinstance(ev, VehicleStatus):
                    armed = armed or ev.armed
                    if armed and not ev.armed:
                        break
                if time.monotonic() - t0 > 900:
                    break
            energy = _energy_used(link, scenario.vehicle)
    finally:
        sitl.stop()
    items = [
        {"seq": i, "cmd": it.command, "lat": it.lat_deg, "lon": it.lon_deg, "p1": it.param1}
        for i, it in enumerate(mission.items)
    ]
    res = {"name": name, "kind": kind, "speed_m_s": speed, "wind_m_s": wind,
           "from_deg": from_deg, "route": route, "reached": reached, "energy_wh": energy,
           "winds": winds[-20:], "items": items, "wall_s": time.monotonic() - t0}  # fmt: skip
    (out / f"{name}.json").write_text(json.dumps(res, indent=1))
    return res


def analyse(path: Path, *, workdir: Path | None = None) -> dict[str, Any]:
    """Planned (mavferry, in the flight's wind) against flown: per leg, the mission time
    (first to last cycle waypoint) and the energy (take-off to touchdown)."""
    import dataclasses

    from mavferry.core.wind import make_wind
    from mavferry.mission.interpret import timeline

    r = json.loads(path.read_text())
    tmp = workdir if workdir is not None else path.parent / r["name"]
    tmp.mkdir(parents=True, exist_ok=True)
    sc_path, route = scenario_file(tmp, r["kind"], r["speed_m_s"])
    scenario = load_scenario(sc_path)
    wind = make_wind(r["wind_m_s"], r["from_deg"], source="option", where="cal")
    scenario = dataclasses.replace(scenario, wind=wind)
    model = scenario_flight(scenario, "multicopter")
    mission = compile_mission(scenario, Route(tuple(route.split(","))), laps=3,
                              flight=model).mission  # fmt: skip
    tl = timeline(mission, speed_m_s=scenario.uav.speed_m_s, flight=model)
    wp = mavlink.MAV_CMD_NAV_WAYPOINT
    planned = [ev.reached_s for ev in tl.events if ev.command == wp]
    flown = [t for seq, t in r["reached"] if mission.items[seq].command == wp]
    n = min(len(flown), len(planned))
    legs = [(flown[k + 1] - flown[k], planned[k + 1] - planned[k]) for k in range(n - 1)]
    return {
        "name": r["name"],
        "mission_flown_s": flown[-1] - flown[0],
        "mission_planned_s": planned[-1] - planned[0],
        "energy_flown_wh": r["energy_wh"],
        "energy_planned_wh": tl.energy_wh,
        "legs": legs,
        "wind_msg": r["winds"][-1] if r["winds"] else None,
    }


def check(out: Path, wind: float, from_deg: float, *, sorties: bool = False) -> dict[str, Any]:
    """The real check: ``mavferry compile`` in the wind, then ``validate --connect`` against a
    SITL flying that wind (the 3-lap network1 mission, or with ``sorties`` a 5 Ah pack's
    sorties of 2 laps), the CLI as a user runs it; its JSON is kept."""
    import subprocess

    name = f"check-{'sorties-' if sorties else ''}{wind:g}at{from_deg:g}"
    work = out / name
    work.mkdir(parents=True, exist_ok=True)
    sc_path, route = scenario_file(work, "n1", 10.0)
    parm = work / "wind.parm"
    parm.write_text(
        f"SIM_WIND_SPD {wind}\nSIM_WIND_DIR {from_deg}\nSIM_WIND_TURB 0\nSIM_WIND_T 0\n"
        "SIM_WIND_T_ALT 40\nLOG_BACKEND_TYPE 0\n"
    )
    quad = work / "quad5000.toml"
    quad.write_text("[vehicle]\nbattery_mah = 5000\n")
    wp = work / "m.waypoints"
    common = ["--kinematics", "multicopter", "--wind", f"{wind:g}@{from_deg:g}"]

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "mavferry", *args], capture_output=True,
                              text=True, timeout=1500, cwd=ROOT)  # fmt: skip

    if sorties:
        c = cli("compile", str(sc_path), "--route", route, "--laps", "2", "-o", str(wp),
                "--vehicle", str(quad), "--sorties", "--json", *common)  # fmt: skip
        files = [s["file"] for s in json.loads(c.stdout)["sorties"]] if c.returncode == 0 else []
        extra = ["--vehicle", str(quad)]
    else:
        c = cli("compile", str(sc_path), "--route", route, "--laps", "3", "-o", str(wp), *common)
        files, extra = [str(wp)], []
    res: dict[str, Any] = {"name": name, "compile_rc": c.returncode, "compile_err": c.stderr}
    if c.returncode == 0:
        sitl = ArduCopter(work, defaults_extra=str(parm))
        try:
            sitl.start()
            v = cli("validate", str(sc_path), *files, "--connect", sitl.url, "--timeout-s", "30",
                    "--json", *common, *extra)  # fmt: skip
        finally:
            sitl.stop()
        res |= {"validate_rc": v.returncode, "validate_err": v.stderr[-2000:]}
        if v.stdout.strip():
            res["validation"] = json.loads(v.stdout)
    (out / f"{name}.json").write_text(json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    outdir = Path(sys.argv[1])
    if sys.argv[2] == "check":  # check SPEED FROM [sorties] ...
        for spec in sys.argv[3:]:
            speed, _, rest = spec.partition("@")
            from_s, _, kind = rest.partition(":")
            r = check(outdir, float(speed), float(from_s), sorties=kind == "sorties")
            print(
                r["name"],
                r.get("validate_rc"),
                r.get("validation", {}).get("verdict"),
                r.get("validation", {}).get("gap"),
                r["compile_err"][-300:],
                flush=True,
            )
        sys.exit(0)
    for n in sys.argv[2:]:
        try:
            r = fly_one(outdir, n)
            print(
                n,
                "energy",
                r["energy_wh"],
                "reached",
                len(r["reached"]),
                f"{r['wall_s']:.0f}s",
                flush=True,
            )
        except Exception as exc:
            print(n, "FAILED", repr(exc), flush=True)
