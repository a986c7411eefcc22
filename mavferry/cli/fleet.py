"""``--uavs K`` on ``baselines`` and ``evaluate``: fleet plans scored by the fleet referee.

The commands in :mod:`mavferry.cli.plan` call these when K > 1 or ``--uavs`` is given;
without it a scenario's ``[fleet] uavs`` sets K (default 1: the single-ferry output).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from mavferry.cli.common import console, emitted, err_console, out_console, say, table
from mavferry.core.scenario import Scenario
from mavferry.planners.fleet import fleet_count
from mavferry.timing.flight import FlightModel

if TYPE_CHECKING:
    from mavferry.pipeline.compile import FleetCompileResult
    from mavferry.pipeline.fleet import FleetComparison
    from mavferry.pipeline.validate import FlyOptions


def fleet_size(scenario: Scenario, uavs: int | None) -> int | None:
    """K for a fleet command, or None for the single-ferry path (K = 1 and no ``--uavs``:
    an explicit ``--uavs 1`` is a fleet of one here)."""
    k = fleet_count(scenario, uavs)
    return None if uavs is None and k == 1 else k


def print_fleet(res: FleetComparison, *, as_json: bool) -> None:
    """A table, or one JSON object with ``plans`` (each: ``strategy``, ``routes``,
    ``offsets_s``, ``ad_s``, ``sim_laps``, ...); a note on stderr when a row was simulated
    over fewer than ``sim_laps`` laps (the message budget)."""
    say(err_console, res.note)
    if emitted(res, as_json):
        return
    out_console(as_json).print(
        table(
            f"{res.scenario}: {res.uavs} ferries, average delay under {res.kinematics} timing "
            f"(K-ferry lower bound {res.lower_bound_s:.2f} s)",
            ["strategy", "routes", "phase s", "AD s", "sim AD s (±95%)", "AD/LB_K", "AD/best_1"],
            [
                [
                    r["strategy"],
                    " | ".join(",".join(x) for x in r["routes"]),
                    ",".join(f"{x:.1f}" for x in r["offsets_s"]),
                    f"{r['ad_s']:.2f}",
                    f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}",
                    f"{r['vs_lower_bound']:.2f}",
                    f"{r['vs_single_best']:.3f}",
                ]
                for r in res.plans
            ],
        )
    )


def print_fleet_compiled(res: FleetCompileResult, *, as_json: bool) -> None:
    """``compile --uavs K``'s table: every vehicle's mission, altitude, speed and start (or
    the JSON)."""
    if emitted(res, as_json):
        return
    console.print(
        table(
            f"{res.scenario.name}: {res.plan.k} missions, {res.manifest} ({res.plan.strategy}, "
            f"fleet AD {res.ad_s:.2f} s under {res.kinematics} timing)",
            ["vehicle", "sysid", "mission", "route flown", "altitude m", "speed m/s", "start s",
             "laps", "lap s"],
            [
                [v.vehicle, v.sysid, name, ",".join(v.compiled.route.nodes), v.altitude_m,
                 f"{v.speed_m_s:.3f}", f"{v.start_s:.1f}", v.compiled.laps,
                 f"{v.compiled.lap_time_s:.1f}"]
                for v, name in zip(res.vehicles, res.missions, strict=True)
            ],
        )
    )  # fmt: skip


def validate_fleet_cmd(
    scenario: Scenario, k: int, manifest: Path, fly: FlyOptions, *, as_json: bool,
    flight: FlightModel | None = None,
) -> bool:  # fmt: skip
    """``validate --uavs K plan.json [--connect URL1;…;URLK]``: fly every vehicle
    together (a stub each, or the K autopilots given); True on PASS."""
    from mavferry.pipeline.fleet import load_fleet, split_connect, validate_fleet

    if fly.connect is not None:  # a wrong count of autopilots: refused before the manifest
        split_connect(fly.connect, k)
    specs = load_fleet(manifest, scenario, k, radius_m=fly.radius_m)
    res = validate_fleet(scenario, specs, fly, flight=flight)
    if emitted(res, as_json):
        return res.passed
    con = out_console(as_json)
    con.print(
        table(
            f"{scenario.name}: {k} vehicles flown together ({res.kinematics} timing)",
            ["vehicle", "sysid", "route", "start s", "visits flown", "lap s planned / flown",
             "AD s planned / flown (delivered by it)", "gap", "error"],
            [
                [v.vehicle, v.sysid, ",".join(v.route), f"{v.start_s:.1f}",
                 f"{v.flown_visits}/{v.planned_visits}",
                 f"{v.planned_lap_s:.2f} / {v.flown_lap_s:.2f}",
                 f"{v.planned_ad_s:.2f} / {v.flown_ad_s:.2f}", f"{100 * v.gap:+.2f} %",
                 v.error or "-"]
                for v in res.vehicles
            ],
        )
    )  # fmt: skip
    for v in res.vehicles:
        if v.autopilot:
            con.print(f"vehicle {v.vehicle}: {v.autopilot}", markup=False, highlight=False)
    for note in res.notes:
        con.print(f"note: {note}", markup=False, highlight=False)
    con.print(
        f"fleet AD: flown {res.flown.ad_s:.2f} ± {res.flown.ci95_s:.2f} s, planned "
        f"{res.planned.ad_s:.2f} s, gap {100 * res.gap:+.2f} % (tolerance "
        f"±{100 * fly.tolerance:g} %)\nverdict: {res.verdict}",
        markup=False,
        highlight=False,
    )
    return res.passed
