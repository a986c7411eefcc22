"""``run``'s comparison of online controllers on traffic nobody knows in advance (issue 18).

For a scenario, :func:`compare` flies the grid of :func:`mavferry.pipeline.simulate.fly_grid`
— the oracle fixed cycle, ``replan`` and every learner's state-feedback policy, under each
knowledge mode (``full``, ``observed``, ``beacons``) — on the same seeded traffic, and
returns the ``adaptive`` section of ``report.json``:

- ``rows``: one per controller × knowledge, ``fixed`` once (``knowledge = "any"``: it flies
  its cycle whatever it knows), each with AD, its 95 % CI, delivery ratio, lost, the
  learner's training time and episodes, and ``ratio_to_fixed`` = AD / AD of the fixed cycle;
- ``series``: AD over time of every controller under the chosen knowledge: the mean delay of
  the messages generated in each window (:meth:`mavferry.dtn.online.OnlineSim.window_ad`);
  the delivered-weighted mean of a controller's windows is its AD;
- ``traffic``: when the rates change in that flight (per-source on/off or schedule factors,
  period starts, outages), for the plot (:func:`mavferry.pipeline.plots.ad_over_time`).

:func:`plan` turns ``run``'s options into an :class:`AdaptiveRequest` (or none) and refuses
combinations that would have no effect. The budget (:data:`DEFAULT_HOURS` of flight, the
learners' :data:`DEFAULT_EPISODES`) keeps the grid on network1-onoff near two minutes on a
2-core machine; the section says which hours and episodes were used.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavferry.core.errors import MavferryError
from mavferry.core.scenario import Scenario
from mavferry.dtn.online import KNOWLEDGE_MODES, OnlineSim, stop_to_stop_legs
from mavferry.learners import registry
from mavferry.pipeline import plots
from mavferry.pipeline.simulate import CONTROLLERS, GridCell, check_volume, fly_grid, grid_hours
from mavferry.planners.online import oracle_cycle
from mavferry.timing.flight import FlightModel

#: Simulated hours of each flight of the grid (a schedule scenario flies at least a day).
DEFAULT_HOURS = 10.0
#: Training episodes of each learner for the grid (None: the learner's own default).
DEFAULT_EPISODES: dict[str, int | None] = {"td0": None, "dqn": 40}
#: The knowledge of the AD-over-time plot when ``--knowledge`` is not given.
DEFAULT_KNOWLEDGE = "beacons"
#: The drain after the horizon (OnlineSim's default: ``lost`` counts what is still aboard then).
DRAIN_S = 3600.0
PLOT_FILE = "ad_over_time.png"
#: Window lengths the AD-over-time series picks from (s).
NICE_WINDOWS_S = (30.0, 60.0, 120.0, 300.0, 600.0, 900.0, 1800.0, 3600.0, 7200.0)


@dataclass(frozen=True)
class AdaptiveRequest:
    """What ``run`` was asked to compare, and the budget."""

    controller: str | None
    """The controller asked (its row is highlighted), or None."""
    knowledge: str
    """The knowledge of the asked row and of the AD-over-time series."""
    hours: float
    episodes: int | None
    """Training episodes of every learner (None: :data:`DEFAULT_EPISODES`)."""
    seed: int
    why: str
    """Why the comparison runs (asked, or the scenario's traffic)."""

    def episodes_of(self, algo: str) -> int | None:
        """The training episodes asked of ``algo`` (None: the learner's default)."""
        return self.episodes if self.episodes is not None else DEFAULT_EPISODES.get(algo)


#: What every flight of the comparison is (the section, the table title and the report say so).
FLIGHTS_NOTE = "one UAV, constant timing model (d/v + hover), no battery swaps"


def flights_note(kinematics: str, windy: bool = False) -> str:
    """:data:`FLIGHTS_NOTE` for the comparison's leg times: under ``multicopter`` each leg is
    flown from a stop to a stop by the run's flight model (the online ferry decides at every
    node), on which the oracle cycle (the fixed row and the rollout's base) is planned too,
    while the learners are trained on the constant model. Under the constant model the legs
    are d/v + hover in still air, also when the run has wind (``windy``: said)."""
    if kinematics == "constant":
        return FLIGHTS_NOTE + (
            " (still air: the run's wind is not in these flights)" if windy else ""
        )
    return (
        f"one UAV, {kinematics} legs from a stop to a stop (the run's flight model, on which "
        "the oracle cycle is planned; the learners trained on d/v + hover), no battery swaps"
    )


def plan(
    scenario: Scenario,
    *,
    controller: str | None = None,
    knowledge: str | None = None,
    adaptive: bool | None = None,
    hours: float | None = None,
    episodes: int | None = None,
    seed: int = 0,
    uavs: int | None = None,
) -> AdaptiveRequest | None:
    """The comparison ``run`` makes, from its options (None: none).

    It runs when asked (``adaptive=True``, a ``controller`` or a ``knowledge``), or by
    default when the scenario's traffic is not stationary Poisson (on/off, schedule, or
    outages), unless ``adaptive=False``. An option that would have no effect is refused in
    one line (MavferryError, exit 2), and so is a fleet (``uavs``: the run's K, default
    the scenario's ``[fleet] uavs``) or a flight too large for the online simulator.
    """
    if controller is not None and controller not in CONTROLLERS:
        raise MavferryError(f"--controller {controller!r}: choose one of {', '.join(CONTROLLERS)}")
    if knowledge is not None and knowledge not in KNOWLEDGE_MODES:
        raise MavferryError(
            f"--knowledge {knowledge!r}: choose one of {', '.join(KNOWLEDGE_MODES)}"
        )
    if hours is not None and not (hours > 0 and math.isfinite(hours)):
        raise MavferryError(f"--adaptive-duration-h {hours}: must be a finite number > 0")
    if episodes is not None and episodes < 1:
        raise MavferryError(f"--adaptive-episodes {episodes}: must be >= 1")
    given = [
        flag
        for flag, value in (("--controller", controller), ("--knowledge", knowledge),
                            ("--adaptive-duration-h", hours), ("--adaptive-episodes", episodes))
        if value is not None
    ]  # fmt: skip
    tr = scenario.traffic
    changing = tr.model != "poisson" or bool(tr.outages)
    if adaptive is False:
        if given:
            raise MavferryError(f"{given[0]}: only with the comparison (drop --no-adaptive)")
        return None
    asked = adaptive is True or controller is not None or knowledge is not None
    if not asked and not changing:
        if given:
            raise MavferryError(
                f"{given[0]}: only when the comparison runs ({scenario.name} has stationary "
                "Poisson traffic: add --adaptive, --controller or --knowledge)"
            )
        return None
    if asked:
        flags = [f for f in ("--adaptive" if adaptive else "",
                             f"--controller {controller}" if controller else "",
                             f"--knowledge {knowledge}" if knowledge else "") if f]  # fmt: skip
        why = f"as asked ({' '.join(flags)})"
    else:
        kinds = [f"{tr.model} traffic"] if tr.model != "poisson" else []
        kinds += [f"{len(tr.outages)} outage(s)"] if tr.outages else []
        why = f"by default, since the scenario has {' and '.join(kinds)} (--no-adaptive skips it)"
    h = DEFAULT_HOURS if hours is None else float(hours)
    k = scenario.uavs if uavs is None else uavs
    if k > 1:
        where = f"--uavs {k}" if uavs is not None else f"{scenario.source}: fleet.uavs = {k}"
        raise MavferryError(
            f"{where}: the comparison of online controllers flies one UAV (pass --no-adaptive)"
        )
    try:
        check_volume(scenario, 3600.0 * grid_hours(scenario, h), DRAIN_S)
    except MavferryError as exc:
        raise MavferryError(
            f"{str(exc).replace('--duration-h', '--adaptive-duration-h')} or --no-adaptive"
        ) from None
    return AdaptiveRequest(
        controller=controller,
        knowledge=knowledge or DEFAULT_KNOWLEDGE,
        hours=h,
        episodes=episodes,
        seed=seed,
        why=why,
    )


def window_for(span_s: float) -> float:
    """The AD-over-time window: the largest of :data:`NICE_WINDOWS_S` giving at least 40
    windows over ``span_s`` (the shortest one for a short flight)."""
    fits = [w for w in NICE_WINDOWS_S if span_s / w >= 40]
    return fits[-1] if fits else NICE_WINDOWS_S[0]


def traffic_changes(scenario: Scenario, horizon_s: float, seed: int) -> dict[str, Any]:
    """When the rates change in the grid's flight (the same seeded draw as its flights):
    each source's factor f_i(t) as breaks and factors up to ``horizon_s``, the schedule's
    period starts, the outages, and a one-line summary."""
    real = OnlineSim(scenario, horizon_s=horizon_s, seed=seed, drain_s=DRAIN_S).real
    tr = scenario.traffic
    sources = []
    for node, seg in zip(scenario.nodes, real.segments, strict=True):
        keep = seg.breaks_s[:-1] < horizon_s
        breaks = [float(b) for b in seg.breaks_s[:-1][keep]] + [horizon_s]
        sources.append(
            {"node": node.id, "breaks_s": breaks, "factors": [float(f) for f in seg.factors[keep]]}
        )
    periods: list[float] = []
    if tr.model == "schedule":
        day = 0
        while day * tr.day_s < horizon_s:
            periods += [day * tr.day_s + p.start_s for p in tr.periods
                        if day * tr.day_s + p.start_s < horizon_s]  # fmt: skip
            day += 1
    outages = [{"node": scenario.nodes[o.node].id, "start_s": o.start_s, "end_s": o.end_s}
               for o in tr.outages if o.start_s < horizon_s]  # fmt: skip
    if tr.model == "onoff":
        bursts = [sum(1 for f in s["factors"] if f == 1.0) for s in sources]
        summary = (
            f"on/off bursts per source (mean on {tr.mean_on_s:g} s, off {tr.mean_off_s:g} s, "
            f"off factor {tr.off_factor:g}): "
            + ", ".join(f"{s['node']} {b}" for s, b in zip(sources, bursts, strict=True))
            + f" on periods in {horizon_s / 3600:g} h"
        )
    elif tr.model == "schedule":
        summary = (
            f"a schedule of {len(tr.periods)} periods per {tr.day_s / 3600:g} h day: "
            f"{len(periods)} period starts in {horizon_s / 3600:g} h"
        )
    else:
        summary = "stationary Poisson rates"
    if outages:
        summary += "; outages: " + ", ".join(
            f"{o['node']} down {o['start_s']:g}-{o['end_s']:g} s" for o in outages
        )
    elif tr.outages:
        summary += f"; none of its {len(tr.outages)} outage(s) starts within the flight"
    return {"model": tr.model, "sources": sources, "period_starts_s": periods,
            "outages": outages, "summary": summary}  # fmt: skip


def _row(c: GridCell, fixed_ad: float, req: AdaptiveRequest) -> dict[str, Any]:
    """One row of the comparison: a flown cell, its ratio to the fixed cycle, whether asked."""
    r = c.result
    know = "any" if c.controller == "fixed" else c.knowledge
    return {
        "controller": c.controller, "knowledge": know, "ad_s": r.ad_s,
        "ad_ci95_s": r.ad_ci95_s, "delivery_ratio": r.delivery_ratio, "lost": r.lost,
        "train_s": c.train_s, "episodes": c.episodes,
        "ratio_to_fixed": r.ad_s / fixed_ad if fixed_ad > 0 else math.nan,
        "counted": r.counted, "generated": r.generated, "decide_ms_mean": r.decide_ms_mean,
        "asked": req.controller == c.controller
        and (c.controller == "fixed" or c.knowledge == req.knowledge),
    }  # fmt: skip


def compare(
    scenario: Scenario,
    req: AdaptiveRequest,
    *,
    out: Path,
    log: Callable[[str], None] = lambda msg: None,
    flight: FlightModel | None = None,
) -> dict[str, Any]:
    """Fly the grid, draw ``out/ad_over_time.png``, return the ``adaptive`` section. With a
    ``flight`` model other than constant (the run's), every flight's legs are that model's,
    from a stop to a stop (:func:`mavferry.dtn.online.stop_to_stop_legs`)."""
    t0 = time.monotonic()
    kinematics = "constant" if flight is None else flight.kinematics
    legs = None if flight is None else stop_to_stop_legs(scenario, flight)  # constant: d/v + hover
    learners = registry.names()
    controllers = ("fixed", "replan", "rollout", *learners)
    h = grid_hours(scenario, req.hours)
    horizon = 3600.0 * h
    warmup = 0.1 * horizon  # OnlineSim's default, as in every flight of the grid
    window = window_for(horizon - warmup)
    episodes = {a: req.episodes_of(a) for a in learners}
    log(
        f"[+] comparing {', '.join(controllers)} under {', '.join(KNOWLEDGE_MODES)} knowledge "
        f"online ({h:g} h each, seed {req.seed}; {req.why})"
    )
    cells = fly_grid(
        scenario, hours=req.hours, seed=req.seed, modes=KNOWLEDGE_MODES, controllers=controllers,
        episodes=episodes, window_s=window,
        progress=lambda what: log(f"        {what} ({time.monotonic() - t0:.0f} s)"),
        leg_time_s=legs,
    )  # fmt: skip
    fixed = next(c for c in cells if c.controller == "fixed")
    fixed_ad = fixed.result.ad_s
    rows = [_row(c, fixed_ad, req) for c in cells if c.controller != "fixed" or c is fixed]
    pick = pick_row(rows, req.knowledge, req.controller)
    for row in rows:
        row["picked"] = row is pick["row"]
    del pick["row"]
    series = []
    for c in cells:
        if c.knowledge == req.knowledge and c.series is not None:
            series.append({"controller": c.controller, "ad_s_overall": c.result.ad_s,
                           **c.series.to_json()})  # fmt: skip
    section: dict[str, Any] = {
        "why": req.why,
        "asked": {"controller": req.controller, "knowledge": req.knowledge},
        "seed": req.seed,
        "hours": h,
        "hours_asked": req.hours,
        "warmup_s": warmup,
        "drain_s": DRAIN_S,
        "episodes": {a: next(c.episodes for c in cells if c.controller == a) for a in learners},
        "episodes_asked": episodes,
        "oracle_route": list(oracle_cycle(scenario, legs).nodes),
        "fixed_ad_s": fixed_ad,
        "rows": rows,
        "pick": pick,
        "series": {"knowledge": req.knowledge, "window_s": window, "controllers": series},
        "traffic": traffic_changes(scenario, horizon, req.seed),
        "plot": PLOT_FILE,
        # what the comparison's flights are, whatever the run's own mission was
        "kinematics": kinematics,
        "uavs": 1,
        "energy": "ignored",
        "flights_note": flights_note(kinematics, flight is not None and not flight.wind.calm),
    }
    log(f"        drawing {PLOT_FILE}")
    plots.ad_over_time(
        section, out / PLOT_FILE,
        title=f"{scenario.name}: AD over time, {req.knowledge} knowledge (seed {req.seed})",
    )  # fmt: skip
    section["wall_s"] = time.monotonic() - t0
    return section


#: The picked row may deliver at most this much less than the fixed cycle (share of messages).
PICK_DELIVERY_SLACK = 0.01


def pick_row(rows: list[dict[str, Any]], knowledge: str, asked: str | None) -> dict[str, Any]:
    """The row ``run`` recommends: the lowest measured AD among the fixed cycle and the rows
    under ``knowledge`` that lost nothing and deliver no less than the fixed cycle minus
    :data:`PICK_DELIVERY_SLACK` (a low AD bought by leaving messages aboard is not a win).
    Returns the row (key ``row``), its controller, knowledge, AD, ratio and a ``note`` that
    says how it was picked and, when a controller was asked, how the asked one compares."""
    fixed = next(r for r in rows if r["controller"] == "fixed")
    ok = [
        r for r in rows
        if (r is fixed or r["knowledge"] == knowledge) and r["lost"] == 0
        and r["delivery_ratio"] >= fixed["delivery_ratio"] - PICK_DELIVERY_SLACK
    ]  # fmt: skip
    best = min(ok, key=lambda r: (r["ad_s"], r is not fixed))
    note = (
        f"picked by measured AD: {best['controller']} ({best['knowledge']}) has the lowest AD "
        f"under {knowledge} knowledge, {best['ad_s']:.2f} s = {best['ratio_to_fixed']:.3f} x "
        "the oracle fixed cycle (among rows that lost nothing and deliver within "
        f"{100 * PICK_DELIVERY_SLACK:g} % of the fixed cycle)"
    )
    if asked is not None:
        mine = next((r for r in rows if r["asked"]), None)
        if mine is not None and mine is not best:
            worse = "worse than the fixed cycle" if mine["ratio_to_fixed"] > 1.0 else "not the best"
            note += (
                f"; the asked {mine['controller']} is {mine['ratio_to_fixed']:.3f} x the fixed "
                f"cycle ({worse})"
            )
    return {"row": best, "controller": best["controller"], "knowledge": best["knowledge"],
            "ad_s": best["ad_s"], "ratio_to_fixed": best["ratio_to_fixed"], "note": note}  # fmt: skip


def table_rows(section: dict[str, Any]) -> tuple[list[str], list[list[Any]]]:
    """Columns and cells of the comparison table (the asked row marked ``◀ asked``, the
    picked one ``◀ picked (lowest AD)``: :func:`pick_row`)."""
    columns = ["controller", "knowledge", "AD s (±95%)", "AD / fixed", "delivered", "lost",
               "train s", "episodes"]  # fmt: skip
    cells = [
        [
            r["controller"]
            + (" ◀ asked" if r["asked"] else "")
            + (" ◀ picked (lowest AD)" if r.get("picked") else ""),
            r["knowledge"],
            f"{r['ad_s']:.2f} ± {r['ad_ci95_s']:.2f}",
            f"{r['ratio_to_fixed']:.3f}",
            f"{100 * r['delivery_ratio']:.1f}%",
            r["lost"],
            "-" if r["train_s"] is None else f"{r['train_s']:.1f}",
            "-" if r["episodes"] is None else r["episodes"],
        ]
        for r in section["rows"]
    ]
    return columns, cells


__all__ = [
    "DEFAULT_EPISODES",
    "DEFAULT_HOURS",
    "DEFAULT_KNOWLEDGE",
    "PLOT_FILE",
    "AdaptiveRequest",
    "compare",
    "pick_row",
    "plan",
    "table_rows",
    "traffic_changes",
    "window_for",
]
