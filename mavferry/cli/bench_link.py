"""``mavferry bench sitl`` and ``mavferry bench link``: the stub and the link, measured."""

from __future__ import annotations

import itertools
import statistics
import time
from typing import Annotated, Any

import typer

from mavferry.cli.common import bench_app, emit_json, out_console, table
from mavferry.cli.options import deprecated, either
from mavferry.core.errors import MavferryError
from mavferry.core.geo import destination, distance_m
from mavferry.link.driver import ItemReached, VehicleLink, VehicleStatus
from mavferry.link.stub import LocalStub
from mavferry.mission.items import Mission, MissionItem, mavlink

HOME = (47.397742, 8.545594, 488.0)
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]


def ring_mission(
    *, n_wp: int, radius_m: float, laps: int, hold_s: float, speed_m_s: float, alt_m: float = 40.0
) -> Mission:
    """Home, takeoff, speed, ``n_wp`` waypoints on a ring, DO_JUMP for ``laps`` laps, RTL."""
    lat0, lon0, alt0 = HOME
    items = [
        MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL, lat_deg=lat0,
                    lon_deg=lon0, alt_m=alt0),
        MissionItem(mavlink.MAV_CMD_NAV_TAKEOFF, alt_m=alt_m),
        MissionItem(mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_FRAME_MISSION, param1=1,
                    param2=speed_m_s, param3=-1),
    ]  # fmt: skip
    for k in range(n_wp):
        lat, lon = destination(lat0, lon0, 360.0 * k / n_wp + 7.0 * (k % 3), radius_m * (1 + k % 2))
        items.append(
            MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, param1=hold_s, lat_deg=lat, lon_deg=lon,
                        alt_m=alt_m)
        )  # fmt: skip
    if laps > 1:
        items.append(
            MissionItem(
                mavlink.MAV_CMD_DO_JUMP, mavlink.MAV_FRAME_MISSION, param1=3, param2=laps - 1
            )
        )
    items.append(MissionItem(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return Mission(tuple(items))


@bench_app.command("sitl")
def bench_sitl(
    duration_h: Annotated[
        float | None,
        typer.Option("--duration-h", help="Mission length (h; default 1).", min=0.01),
    ] = None,
    old_hours: Annotated[float | None, deprecated("--hours", "--duration-h", min=0.01)] = None,
    speed_m_s: Annotated[
        float, typer.Option("--speed-m-s", help="Ground speed of the ring mission.", min=0.1)
    ] = 12.0,
    as_json: JsonOpt = False,
) -> None:
    """Fly a ring mission of about --duration-h at --speedup 0: wall time and leg timing errors."""
    hours = either(duration_h, old_hours, "--duration-h", "--hours", 1.0)
    hold, n_wp, radius = 10.0, 6, 1500.0
    one = ring_mission(n_wp=n_wp, radius_m=radius, laps=1, hold_s=hold, speed_m_s=speed_m_s)
    pts = [(it.lat_deg, it.lon_deg) for it in one.items[3 : 3 + n_wp]]
    legs = [distance_m(*pts[k], *pts[(k + 1) % n_wp]) for k in range(n_wp)]
    lap_s = sum(d / speed_m_s + hold for d in legs)
    laps = max(1, round(hours * 3600.0 / lap_s))
    mission = ring_mission(n_wp=n_wp, radius_m=radius, laps=laps, hold_s=hold, speed_m_s=speed_m_s)
    reached: list[tuple[int, float]] = []
    with LocalStub(speedup=0, home=HOME) as stub, VehicleLink.connect(stub.url, 10) as link:
        link.upload(mission)
        link.verify(mission)
        wall0 = time.monotonic()
        link.arm_and_start()
        for ev in link.events(idle_timeout_s=10):
            if isinstance(ev, ItemReached):
                reached.append((ev.seq, ev.time_s))
            if isinstance(ev, VehicleStatus) and not ev.armed and reached:
                break
        wall_s = time.monotonic() - wall0
    wp = [(seq, t) for seq, t in reached if 3 <= seq < 3 + n_wp]
    errors = []
    for (s0, t0), (s1, t1) in itertools.pairwise(wp):
        d = legs[(s0 - 3) % n_wp]
        expected = d / speed_m_s + hold
        errors.append((s0, s1, d, expected, t1 - t0, 100.0 * (t1 - t0 - expected) / expected))
    if not errors:
        raise MavferryError("the flight reported no waypoint legs", exit_code=1)
    flown_s = reached[-1][1] - reached[0][1] if reached else 0.0
    worst = max(abs(e[5]) for e in errors)
    result = {
        "laps": laps,
        "legs": len(errors),
        "mission_sim_s": flown_s,
        "wall_s": wall_s,
        "sim_per_wall": flown_s / wall_s if wall_s > 0 else None,
        "max_leg_error_pct": worst,
        "mean_abs_leg_error_pct": statistics.fmean(abs(e[5]) for e in errors),
    }
    if as_json:
        emit_json(result)
        return
    con = out_console(False)
    rows = [[f"{a}->{b}", d, exp, got, err] for a, b, d, exp, got, err in errors[:n_wp]]
    con.print(
        table("first lap: leg timing", ["leg", "dist m", "d/v+hold s", "flown s", "err %"], rows)
    )
    con.print(table("bench sitl", ["figure", "value"], [[k, v] for k, v in result.items()]))


def _time_upload(mission: Mission, loss_pct: float, seed: int) -> tuple[bool, float, int, str]:
    """Upload + verify ``mission`` to a fresh stub dropping ``loss_pct`` % each way (seeded)."""
    loss = ("--loss-pct", f"{loss_pct:g}", "--loss-seed", str(seed)) if loss_pct else ()
    t0 = time.monotonic()
    try:
        with (
            LocalStub(speedup=1, home=HOME, extra_args=loss) as stub,
            VehicleLink.connect(stub.url, timeout=20) as link,
        ):
            t0 = time.monotonic()
            link.upload(mission)
            link.verify(mission)
            return True, time.monotonic() - t0, link.retries_used, ""
    except MavferryError as exc:
        return False, time.monotonic() - t0, 0, str(exc)


@bench_app.command("link")
def bench_link(
    items: Annotated[
        int, typer.Option("--items", help="Items of the mission uploaded each run.", min=8)
    ] = 110,
    trials: Annotated[int, typer.Option("--trials", help="Runs on the clean link.", min=1)] = 5,
    lossy_trials: Annotated[
        str,
        typer.Option(
            "--lossy",
            help="LOSS%:RUNS,... lossy links to measure (the stub's --loss-pct, each way, "
            "seeded by the run number).",
        ),
    ] = "20:20,40:10",
    as_json: JsonOpt = False,
) -> None:
    """Upload + verify an --items mission to a stub over loopback, clean and lossy."""
    try:
        lossy = [
            (float(a), int(b)) for a, b in (part.split(":") for part in lossy_trials.split(","))
        ]
    except ValueError:
        raise MavferryError(
            f"--lossy {lossy_trials!r}: expected LOSS%:RUNS[,LOSS%:RUNS...]"
        ) from None
    if any(not 0 < p < 100 or n < 1 for p, n in lossy):
        raise MavferryError(f"--lossy {lossy_trials!r}: loss within 0..100 %, runs >= 1")
    mission = ring_mission(n_wp=items - 5, radius_m=500.0, laps=2, hold_s=1.0, speed_m_s=10.0)
    rows: list[list[object]] = []
    result: dict[str, dict[str, Any]] = {}
    for label, p, n in [("clean", 0.0, trials)] + [
        (f"{p:g} % loss each way", p, n) for p, n in lossy
    ]:
        runs = [_time_upload(mission, p, seed) for seed in range(n)]
        ok = [r for r in runs if r[0]]
        times = [r[1] for r in ok]
        fails = [r[3] for r in runs if not r[0]]
        row: dict[str, Any] = {
            "loss_pct": p,
            "runs": n,
            "ok": len(ok),
            "median_s": statistics.median(times) if times else None,
            "max_s": max(times) if times else None,
            "mean_retries": statistics.fmean(r[2] for r in ok) if ok else None,
            "failures": fails,
        }
        result[label] = row
        rows.append([label, n, len(ok), row["median_s"], row["max_s"], row["mean_retries"]])
    if as_json:
        emit_json({"items": len(mission), **result})
        return
    con = out_console(False)
    con.print(
        table(
            f"bench link: upload + verify of {len(mission)} items (sitl-stub --speedup 1)",
            ["link", "runs", "completed", "median s", "max s", "client retransmissions"],
            rows,
        )
    )
    for label, row in result.items():
        for why in row["failures"]:
            con.print(f"{label}: failed: {why}", markup=False)
