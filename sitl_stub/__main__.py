"""``sitl-stub`` / ``python -m sitl_stub``: start the stub autopilot on a MAVLink link."""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from collections.abc import Callable

from mavferry.core.wind import Wind, WindError, parse_wind_option
from mavferry.mission.items import DEFAULT_CLIMB_M_S

DEFAULT_HOME = (-35.363261, 149.165230, 584.0)  # ArduPilot SITL's CMAC home


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon = float(parts[0]), float(parts[1])
        alt = float(parts[2]) if len(parts) > 2 else 0.0
    except (ValueError, IndexError):
        raise argparse.ArgumentTypeError(f"{text!r}: expected LAT,LON[,ALT]") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and -1000 <= alt <= 100_000):
        raise argparse.ArgumentTypeError(f"{text!r}: not a position (alt in -1000..100000 m)")
    return lat, lon, alt


#: The largest value a time, speed or rate flag takes (a finite bound: inf would hang).
_FLAG_MAX = 1e6


def _positive(text: str) -> float:
    value = float(text)
    if not 1e-3 <= value <= _FLAG_MAX:
        raise argparse.ArgumentTypeError(f"{text}: must be in [0.001, {_FLAG_MAX:g}]")
    return value


def _wind(text: str) -> Wind:
    """``--wind SPEED@FROM`` (or calm): one steady wind, so neither ``any`` nor ``vehicle``."""
    try:
        wind = parse_wind_option(text)
    except WindError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not isinstance(wind, Wind) or wind.any_direction:
        raise argparse.ArgumentTypeError(f"{text}: the stub flies one wind: SPEED@FROM or calm")
    return wind


def _nonneg(text: str) -> float:
    value = float(text)
    if not 0 <= value <= _FLAG_MAX:
        raise argparse.ArgumentTypeError(f"{text}: must be in [0, {_FLAG_MAX:g}]")
    return value


def _int_in(lo: int, hi: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        value = int(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text}: must be an integer in {lo}..{hi}")
        return value

    parse.__name__ = "integer"
    return parse


#: Multicopter profile flags: (flag, VehicleProfile field, help).
_PROFILE_FLAGS = (
    ("--angle-max-deg", "angle_max_deg", "ANGLE_MAX in degrees (sets the speed cap; default 30)"),
    ("--speed-cap-m-s", "speed_cap_m_s", "explicit speed cap (overrides --angle-max-deg)"),
    ("--accel-m-s2", "accel_m_s2", "WPNAV_ACCEL in m/s² (default 2.5)"),
    ("--jerk-m-s3", "jerk_m_s3", "WPNAV_JERK in m/s³ (default 1)"),
    ("--accel-z-m-s2", "accel_z_m_s2", "WPNAV_ACCEL_Z in m/s² (default 1)"),
    ("--takeoff-delay-s", "takeoff_delay_s", "spool-up at the take-off (default 2.8)"),
    ("--airframe-overhead", "airframe_overhead", "scale of the calibrated residuals (default 1)"),
)


def parser() -> argparse.ArgumentParser:
    """The command line of ``sitl-stub``."""
    p = argparse.ArgumentParser(
        prog="sitl-stub",
        description="A MAVLink stub autopilot (ArduCopter-like) flying missions at "
        "constant velocity (or with --kinematics multicopter timing) on a simulated clock.",
    )
    from importlib.metadata import PackageNotFoundError, version

    try:
        ours = version("mavferry")
    except PackageNotFoundError:  # pragma: no cover (run from a tree that is not installed)
        ours = "not installed"
    p.add_argument("--version", action="version", version=f"sitl-stub (mavferry) {ours}")
    p.add_argument(
        "--connect",
        default="udpin:127.0.0.1:14550",
        help="pymavlink connection string (udpin:HOST:PORT listens, udpout:HOST:PORT "
        "sends first, tcpin:HOST:PORT serves TCP). Default %(default)s",
    )
    p.add_argument(
        "--home",
        type=_home,
        default=DEFAULT_HOME,
        help="LAT,LON,ALT of the vehicle at boot (alt AMSL, m). Default ArduPilot's CMAC.",
    )
    p.add_argument(
        "--speedup",
        type=_nonneg,
        default=1.0,
        help="simulated seconds per wall second; 0 = as fast as possible. Default 1 (real "
        "time, for a ground station); the stubs mavferry starts itself run at its --speedup, "
        "default 0",
    )
    p.add_argument("--speed-m-s", type=_positive, default=10.0, help="cruise speed (WPNAV_SPEED)")
    p.add_argument(
        "--climb-m-s", type=_positive, default=DEFAULT_CLIMB_M_S, help="climb/descent rate"
    )
    p.add_argument(
        "--radius-m", type=_positive, default=2.0, help="waypoint acceptance radius (WPNAV_RADIUS)"
    )
    p.add_argument(
        "--kinematics",
        choices=("constant", "multicopter"),
        default="constant",
        help="flight timing: constant velocity, or the multicopter model of mavferry.core.vehicle "
        "(acceleration, corners, holds, speed cap). Default %(default)s",
    )
    p.add_argument(
        "--wind",
        type=_wind,
        default=None,
        help="multicopter: fly in a steady wind SPEED@FROM (m/s @ degrees true it blows from, "
        "e.g. 8@270), with the planner's wind leg law and air-speed power (docs/wind.md); "
        "answers WIND messages with it. Default calm",
    )
    for flag, field, what in _PROFILE_FLAGS:
        p.add_argument(flag, type=_positive if field != "airframe_overhead" else _nonneg,
                       default=None, dest=field, help=f"multicopter: {what}")  # fmt: skip
    p.add_argument(
        "--prearm-s",
        type=_nonneg,
        default=0.0,
        help="refuse to arm for this many simulated seconds after boot "
        "(a real ArduCopter SITL needs ~40 s). Default 0",
    )
    p.add_argument(
        "--battery-mah",
        type=_positive,
        default=None,
        help="the physical pack (mAh at the nominal 12.6 V): the flight crashes when it is "
        "empty, like SITL's battCapacityAh. Default unlimited; BATT_CAPACITY is the monitor's",
    )
    p.add_argument(
        "--sysid", type=_int_in(1, 255), default=1, help="MAVLink system id (1..255). Default 1"
    )
    p.add_argument(
        "--exit-idle-s",
        type=_nonneg,
        default=0.0,
        help="exit after this many wall seconds without a message from a ground station "
        "(0 = never)",
    )
    p.add_argument(
        "--loss-pct",
        type=float,
        default=0.0,
        help="drop this %% of the messages received and of those sent, seeded (--loss-seed); "
        "a lossy radio without a proxy. Default 0",
    )
    p.add_argument("--loss-seed", type=int, default=0, help="seed of --loss-pct. Default 0")
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object on stdout once serving (sysid, connect, home, speedup, "
        "kinematics); the log stays on stderr",
    )
    p.add_argument(
        "--parent-pid",
        type=_int_in(0, 2**31 - 1),
        default=0,
        help="exit when this process is gone (for stubs started by tests and validate)",
    )
    return p


def main(argv: list[str] | None = None) -> None:
    """Parse the flags, open the link and serve until a watchdog fires or Ctrl-C."""
    args = parser().parse_args(argv)
    if args.speedup < 0 or args.speedup != args.speedup:
        parser().error("--speedup must be >= 0")
    if not 0.0 <= args.loss_pct <= 100.0:
        parser().error("--loss-pct must be within 0..100")
    from pymavlink import mavutil

    from mavferry.core.errors import MavferryError
    from mavferry.link.urls import check_listen_port_free
    from mavferry.mission.items import mavlink
    from sitl_stub.autopilot import Autopilot
    from sitl_stub.clock import SimClock
    from sitl_stub.serve import serve
    from sitl_stub.vehicle import Vehicle

    try:  # pymavlink would share a UDP port another stub holds, silently
        check_listen_port_free(args.connect)
    except MavferryError as exc:
        print(f"sitl-stub: error: {exc}", file=sys.stderr)
        sys.exit(1)
    try:
        conn = mavutil.mavlink_connection(  # no dialect=: that would set mavutil's global one
            args.connect,
            source_system=args.sysid,
            source_component=1,
            autoreconnect=True,
        )
    except Exception as exc:
        print(f"sitl-stub: error: cannot open {args.connect}: {exc}", file=sys.stderr)
        sys.exit(1)
    # MAVLink 2 through our own dialect instance (mavutil's global dialect is MAVLink 1)
    conn.mav = mavlink.MAVLink(conn, srcSystem=args.sysid, srcComponent=1)
    conn.mav.robust_parsing = True
    if args.loss_pct:
        from sitl_stub.loss import lossy

        lossy(conn, args.loss_pct, args.loss_seed)
    wall = time.monotonic()
    lat, lon, alt = args.home
    from mavferry.core.vehicle import VehicleProfile

    given = {f: getattr(args, f) for _, f, _ in _PROFILE_FLAGS if getattr(args, f) is not None}
    profile = VehicleProfile(radius_m=args.radius_m, climb_m_s=args.climb_m_s, **given)
    vehicle = Vehicle(
        lat, lon, alt,
        speed_m_s=args.speed_m_s, climb_m_s=args.climb_m_s,
        radius_m=args.radius_m, prearm_s=args.prearm_s,
        kinematics=args.kinematics, profile=profile,
    )  # fmt: skip
    if args.wind is not None:
        vehicle.wind = args.wind
    if args.battery_mah is not None:
        vehicle.battery.pack_mah = vehicle.battery.capacity_mah = args.battery_mah
    clock = SimClock(args.speedup, wall)
    ap = Autopilot(vehicle, clock, conn.mav.send, sysid=args.sysid, wall_s=wall)
    print(
        f"sitl-stub: sysid {args.sysid} on {args.connect}, home {lat},{lon},{alt}, "
        f"speedup {args.speedup:g}, kinematics {args.kinematics}",
        file=sys.stderr,
        flush=True,
    )
    if args.json:
        from mavferry.core.io import dumps_json

        ready = {"sysid": args.sysid, "connect": args.connect, "home": [lat, lon, alt],
                 "speedup": args.speedup, "kinematics": args.kinematics}  # fmt: skip
        print(dumps_json(ready), flush=True)
    try:
        why = serve(conn, ap, idle_exit_s=args.exit_idle_s, parent_pid=args.parent_pid)
    except KeyboardInterrupt:
        why = "interrupted"
    except Exception:  # a bug of the stub: the traceback for LocalStub and the user, exit 1
        print(f"sitl-stub: crashed:\n{traceback.format_exc()}", file=sys.stderr, flush=True)
        conn.close()
        sys.exit(1)
    print(f"sitl-stub: exiting: {why}", file=sys.stderr, flush=True)
    conn.close()


if __name__ == "__main__":
    main()
