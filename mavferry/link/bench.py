"""``mavferry bench sitl`` and ``bench link``: the stub and the link, measured.

``bench sitl`` flies a ring mission at ``--speedup 0`` and compares every leg's flown time
with distance / speed + hold; ``bench link`` times upload + verify of one mission over a
clean loopback and over links that drop a share of the packets each way (the stub's
``--loss-pct``, seeded by the run number).
"""

from __future__ import annotations

import itertools
import statistics
import time
from dataclasses import dataclass
from typing import Any

from mavferry.core.errors import MavferryError
from mavferry.core.geo import destination, distance_m
from mavferry.link.driver import VehicleLink
from mavferry.link.stub import LocalStub
from mavferry.link.telemetry import ItemReached, VehicleStatus
from mavferry.mission.items import Mission, MissionItem, mavlink

HOME = (47.397742, 8.545594, 488.0)


def ring_mission(
    *, n_wp: int, radius_m: float, laps: int, hold_s: float, speed_m_s: float, alt_m: float = 40.0
) -> Mission:
    """Home, takeoff, speed, ``n_wp`` waypoints on a ring, DO_JUMP for ``laps`` laps, RTL."""
    lat0, lon0, alt0 = HOME
    items = [
        MissionItem(
            mavlink.MAV_CMD_NAV_WAYPOINT,
            mavlink.MAV_FRAME_GLOBAL,
            lat_deg=lat0,
            lon_deg=lon0,
            alt_m=alt0,
        ),
        MissionItem(mavlink.MAV_CMD_NAV_TAKEOFF, alt_m=alt_m),
        MissionItem(
            mavlink.MAV_CMD_DO_CHANGE_SPEED,
            mavlink.MAV_FRAME_MISSION,
            param1=1,
            param2=speed_m_s,
            param3=-1,
        ),
    ]
    for k in range(n_wp):
        lat, lon = destination(lat0, lon0, 360.0 * k / n_wp + 7.0 * (k % 3), radius_m * (1 + k % 2))
        items.append(
            MissionItem(
                mavlink.MAV_CMD_NAV_WAYPOINT, param1=hold_s, lat_deg=lat, lon_deg=lon, alt_m=alt_m
            )
        )
    if laps > 1:
        items.append(
            MissionItem(
                mavlink.MAV_CMD_DO_JUMP, mavlink.MAV_FRAME_MISSION, param1=3, param2=laps - 1
            )
        )
    items.append(MissionItem(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return Mission(tuple(items))


@dataclass(frozen=True)
class LegTiming:
    """One flown leg of the ring: waypoint ``a`` to ``b``."""

    a: int
    b: int
    distance_m: float
    expected_s: float
    """distance / speed + the hold."""
    flown_s: float

    @property
    def error_pct(self) -> float:
        """The flown time's error against the expected one (%)."""
        return 100.0 * (self.flown_s - self.expected_s) / self.expected_s


@dataclass(frozen=True)
class SitlBench:
    """``bench sitl``: the ring flown, its legs and its speed."""

    laps: int
    legs: tuple[LegTiming, ...]
    n_wp: int
    mission_sim_s: float
    wall_s: float

    def to_json(self) -> dict[str, Any]:
        """The figures (also ``bench sitl``'s table)."""
        errors = [abs(e.error_pct) for e in self.legs]
        return {
            "laps": self.laps,
            "legs": len(self.legs),
            "mission_sim_s": self.mission_sim_s,
            "wall_s": self.wall_s,
            "sim_per_wall": self.mission_sim_s / self.wall_s if self.wall_s > 0 else None,
            "max_leg_error_pct": max(errors),
            "mean_abs_leg_error_pct": statistics.fmean(errors),
        }


def bench_sitl(hours: float, speed_m_s: float) -> SitlBench:
    """Fly a 6-waypoint ring of about ``hours`` on a stub at ``--speedup 0``."""
    hold, n_wp, radius = 10.0, 6, 1500.0
    one = ring_mission(n_wp=n_wp, radius_m=radius, laps=1, hold_s=hold, speed_m_s=speed_m_s)
    pts = [(it.lat_deg, it.lon_deg) for it in one.items[3 : 3 + n_wp]]
    dists = [distance_m(*pts[k], *pts[(k + 1) % n_wp]) for k in range(n_wp)]
    lap_s = sum(d / speed_m_s + hold for d in dists)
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
    legs = []
    for (s0, t0), (s1, t1) in itertools.pairwise(wp):
        d = dists[(s0 - 3) % n_wp]
        legs.append(LegTiming(s0, s1, d, d / speed_m_s + hold, t1 - t0))
    if not legs:
        raise MavferryError("the flight reported no waypoint legs", exit_code=1)
    return SitlBench(laps, tuple(legs), n_wp, reached[-1][1] - reached[0][1], wall_s)


@dataclass(frozen=True)
class LinkRuns:
    """The uploads of one kind of link."""

    label: str
    loss_pct: float
    runs: int
    times_s: tuple[float, ...]
    """Upload + verify of each completed run."""
    retries: tuple[int, ...]
    """The client's retransmissions of each completed run."""
    failures: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        t = self.times_s
        return {
            "loss_pct": self.loss_pct,
            "runs": self.runs,
            "ok": len(t),
            "median_s": statistics.median(t) if t else None,
            "max_s": max(t) if t else None,
            "mean_retries": statistics.fmean(self.retries) if t else None,
            "failures": list(self.failures),
        }


@dataclass(frozen=True)
class LinkBench:
    """``bench link``: one mission's upload + verify, per link."""

    items: int
    links: tuple[LinkRuns, ...]

    def to_json(self) -> dict[str, Any]:
        """The mission's items, then each link's figures under its label."""
        return {"items": self.items, **{r.label: r.to_json() for r in self.links}}


def parse_lossy(text: str) -> list[tuple[float, int]]:
    """``LOSS%:RUNS,...`` (``--lossy``) → [(loss %, runs)]; MavferryError if malformed."""
    try:
        lossy = [(float(a), int(b)) for a, b in (part.split(":") for part in text.split(","))]
    except ValueError:
        raise MavferryError(f"--lossy {text!r}: expected LOSS%:RUNS[,LOSS%:RUNS...]") from None
    if any(not 0 < p < 100 or n < 1 for p, n in lossy):
        raise MavferryError(f"--lossy {text!r}: loss within 0..100 %, runs >= 1")
    return lossy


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


def bench_link(items: int, trials: int, lossy: list[tuple[float, int]]) -> LinkBench:
    """Upload + verify an ``items`` mission ``trials`` times on a clean link, then on each
    lossy one of ``lossy`` (:func:`parse_lossy`)."""
    mission = ring_mission(n_wp=items - 5, radius_m=500.0, laps=2, hold_s=1.0, speed_m_s=10.0)
    links = []
    for label, p, n in [
        ("clean", 0.0, trials),
        *((f"{p:g} % loss each way", p, n) for p, n in lossy),
    ]:
        runs = [_time_upload(mission, p, seed) for seed in range(n)]
        ok = [r for r in runs if r[0]]
        links.append(
            LinkRuns(
                label,
                p,
                n,
                tuple(r[1] for r in ok),
                tuple(r[2] for r in ok),
                tuple(r[3] for r in runs if not r[0]),
            )
        )
    return LinkBench(len(mission), tuple(links))
