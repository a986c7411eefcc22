"""The report of ``mavferry run``: ``report.md`` for people, ``report.json`` for scripts.

``report.md`` opens with a section for the operator (:func:`operator_plan`): what to load,
in which order, what happens between sorties, the cruise speed, the energy per sortie, the
AD actually flown (with the time on the ground), every warning of the run, and a short
glossary; the sections for the engineer (baselines, timing models, validation) follow.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from mavferry.core.io import dumps_json
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.planners.compare import planner_label


def cap_warning(scenario: Scenario, profile: VehicleProfile, kinematics: str) -> str | None:
    """The warning line when the commanded speed is above what the vehicle can fly (None
    when it is not): printed by ``compile``/``run`` and carried into ``run``'s report."""
    v, cap = scenario.uav.speed_m_s, profile.cap_m_s
    if v <= cap or _ideal_ferry(profile, kinematics):
        return None
    why = (
        f"speed_cap_m_s = {cap:g}"
        if profile.speed_cap_m_s is not None
        else f"ANGLE_MAX {profile.angle_max_deg:g}°"
    )
    plan = (
        f"the plan assumes {cap:.2f} m/s"
        if kinematics == "multicopter"
        else "the constant-velocity plan is optimistic: use --kinematics multicopter"
    )
    return (
        f"warning: the commanded speed {v:g} m/s exceeds the vehicle's cap {cap:.2f} m/s "
        f"({why}): a real ArduCopter cruises at {cap:.2f} m/s; {plan}"
    )


def _ideal_ferry(profile: VehicleProfile, kinematics: str) -> bool:
    """The seed's ideal constant-velocity ferry: no ``[vehicle]``, ``--vehicle``, pack or
    vehicle parameters chosen, so no vehicle whose cap the plan could exceed."""
    return kinematics == "constant" and profile == VehicleProfile()


def cap_note(scenario: Scenario, profile: VehicleProfile, kinematics: str) -> str | None:
    """The note (not a warning) for the ideal ferry flying faster than a default ArduCopter
    could: the plan is what was asked for, and the note says how to plan for a real quad."""
    v, cap = scenario.uav.speed_m_s, profile.cap_m_s
    if v <= cap or not _ideal_ferry(profile, kinematics):
        return None
    return (
        f"note: planned as the ideal constant-velocity ferry at {v:g} m/s (no vehicle "
        f"declared); a default ArduCopter cruises at {cap:.2f} m/s: --kinematics multicopter "
        "plans for it"
    )


def report_warnings(doc: dict[str, Any]) -> list[str]:
    """Every warning of a run, as the log said it: ``warnings`` (the speed cap), the pack
    assumed when the scenario declares none, an extrapolated power model, a learned route
    that was not flown."""
    out = list(doc.get("warnings") or [])
    energy = doc.get("energy") or {}
    if energy.get("battery_source") == "default":
        out.append(energy["line"])
    if energy.get("power_model_extrapolated"):
        out.append(energy["power_line"])
    train = doc.get("train") or {}
    if train.get("warning") and train.get("fallback"):
        out.append(f"{train['warning']} (flown instead: {train['fallback']})")
    return out


def _digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def sortie_groups(out: Path, flights: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Consecutive sorties whose mission files are byte for byte the same (one file flown
    again, :func:`mavferry.pipeline.sorties.write_sortie_files`), as one group (``first``,
    ``last``, ``count``, ``file``): "fly s01 twenty times", not twenty names. A file that is not there (a document rendered elsewhere) is a
    group of its own."""
    groups: list[dict[str, Any]] = []
    prev: str | None = None
    for f in flights:
        name = Path(f["file"]).name
        digest = _digest(out / name)
        if groups and digest is not None and digest == prev:
            groups[-1]["last"] = f["number"]
            groups[-1]["count"] += 1
            groups[-1]["last_file"] = name
        else:
            groups.append({"first": f["number"], "last": f["number"], "count": 1,
                           "file": name, "last_file": name})  # fmt: skip
        prev = digest
    return groups


def operator_plan(out: Path, doc: dict[str, Any]) -> dict[str, Any]:
    """``report.json``'s ``operator``: the figures and the loading order the operator
    section of ``report.md`` says in words."""
    val, mission, so = doc["validation"], doc["mission"], doc.get("sorties")
    plan: dict[str, Any] = {
        "ad_planned_s": val["analytic_ad_s"],
        "ad_flown_s": val["flown_ad_s"],
        "ad_flown_ci95_s": val["flown_ci95_s"],
        "flown_on": val["autopilot"],
        "verdict": val["verdict"],
        "route": mission["route_flown"],
        "cruise_m_s": mission.get("cruise_m_s", doc["scenario"]["speed_m_s"]),
        "commanded_m_s": doc["scenario"]["speed_m_s"],
        "altitude_m": doc["scenario"]["altitude_m"],
        "warnings": report_warnings(doc),
    }
    if not so:
        waypoints = [f for f in mission["files"] if f.endswith(".waypoints")]
        return plan | {
            "sorties": None,
            "load": [{"file": waypoints[0] if waypoints else None, "times": 1}],
            "laps": mission["laps"],
            "air_s": mission["total_time_s"],
        }
    groups = sortie_groups(out, so["flights"])
    return plan | {
        "sorties": so["count"],
        "load": [
            {"file": g["file"], "times": g["count"], "sorties": [g["first"], g["last"]]}
            for g in groups
        ],
        "groups": groups,
        "ad_without_swaps_s": so["ad_without_swaps_s"],
        "wh_per_sortie_max": max(f["energy_planned_wh"] for f in so["flights"]),
        "usable_wh": so["usable_wh"],
        "capacity_wh": so["capacity_wh"],
        "reserve_pct": so["reserve_pct"],
        "between": (
            f"swap the pack ({so['swap_s']:g} s on the ground planned)"
            if so.get("charge_w") is None
            else f"charge the pack at {so['charge_w']:g} W"
        )
        + (f" at the base {so['base']}" if so.get("base") else ""),
    }


def with_operator(out: Path, doc: dict[str, Any]) -> dict[str, Any]:
    """The run document with its ``operator`` part (a fleet's document has none yet)."""
    if doc.get("fleet") or doc.get("operator"):
        return doc
    return doc | {"operator": operator_plan(out, doc)}


def _span(g: dict[str, Any], width_of: str) -> str:
    """``s01…s20`` of a group (``s03`` for one sortie)."""
    w = len(width_of)
    a, b = f"s{g['first']:0{w}d}", f"s{g['last']:0{w}d}"
    return a if g["count"] == 1 else f"{a}…{b}"


def _plan_file(name: str) -> str:
    return name.removesuffix(".waypoints") + ".plan"


def operator_section(op: dict[str, Any]) -> list[str]:
    """The top of ``report.md``: what the operator loads and flies, and what to expect."""
    route = ",".join(op["route"])
    flown = (
        f"{op['ad_flown_s']:.1f} ± {op['ad_flown_ci95_s']:.1f} s as flown on {op['flown_on']}: "
        f"{op['verdict']}"
    )
    lines = ["## For the operator", ""]
    if op["sorties"]:
        lines += [
            f"**Average delay (AD): {op['ad_planned_s']:.1f} s** with the time on the ground "
            f"between sorties; {flown}. A ferry that never landed would deliver "
            f"{op['ad_without_swaps_s']:.1f} s: that figure is not what this plan flies.",
            "",
        ]
    else:
        lines += [f"**Average delay (AD): {op['ad_planned_s']:.1f} s**; {flown}.", ""]
    cruise = f"{op['commanded_m_s']:g} m/s commanded (DO_CHANGE_SPEED in every file)"
    if op["cruise_m_s"] < op["commanded_m_s"]:
        cruise += f"; planned at the vehicle's cap {op['cruise_m_s']:.2f} m/s"
    rows = [
        ("route", f"{route}, repeated"),
        ("cruise", f"{cruise}, {op['altitude_m']:g} m above home"),
    ]
    if op["sorties"]:
        width = str(op["sorties"])
        width = "0" * max(2, len(width))
        rows += [
            ("sorties", f"{op['sorties']}, each from take-off to landing on one pack"),
            ("energy per sortie", f"at most {op['wh_per_sortie_max']:.1f} Wh planned of the "
             f"{op['usable_wh']:.1f} Wh usable (a {op['capacity_wh']:.1f} Wh pack less the "
             f"{op['reserve_pct']:g} % reserve, which the plan never touches)"),
            ("between sorties", f"land, {op['between']}, take off with the next file"),
        ]  # fmt: skip
    else:
        rows += [
            ("mission", f"one flight: take-off, {op['laps']} laps, then the end action; "
             f"{op['air_s']:.0f} s in the air"),
            ("energy", "not planned: check that your pack flies this long"),
        ]  # fmt: skip
    lines += ["| | |", "|---|---|", *[f"| {k} | {v} |" for k, v in rows], ""]
    lines += ["What to load, in this order:", ""]
    if op["sorties"]:
        for k, g in enumerate(op["groups"], start=1):
            span = _span(g, width)
            what = (
                f"fly it once (sortie {g['first']})"
                if g["count"] == 1
                else f"sorties {span} are the same mission: fly `{g['file']}` {g['count']} "
                f"times, {op['between']} after each landing"
            )
            lines.append(
                f"{k}. `{g['file']}` (Mission Planner, MAVProxy) or `{_plan_file(g['file'])}` "
                f"(QGroundControl): {what}."
            )
        if len(op["groups"]) > 1:
            lines += ["", f"Between the files too: land, {op['between']}, take off."]
    else:
        name = op["load"][0]["file"] or "mission.waypoints"
        lines.append(
            f"1. `{name}` (Mission Planner, MAVProxy) or `{_plan_file(name)}` "
            "(QGroundControl): fly it once."
        )
    if op["warnings"]:
        lines += ["", "**Warnings** (as the run printed them):", ""]
        lines += [f"- {w}" for w in op["warnings"]]
    return [*lines, ""]


GLOSSARY = [
    "**AD** (average delay): the mean time from a message's creation at its source node to "
    "its delivery at its destination, over every message; what the planners minimise.",
    "**analytic** AD: computed in closed form from the route's leg times and the traffic "
    "rates (docs/referee.md), no simulation; **simulated**: seeded messages replayed on the "
    "planned timeline; **flown**: the same messages replayed on the timeline the autopilot "
    "flew. ± is a 95 % confidence interval.",
    "**lower bound (direct flight)**: the AD if every message flew straight from its source "
    "to its destination the moment it was made (Σ λ·t_direct / Σ λ); no route does better, "
    "so *AD / lower bound* says how far a route is from that ideal. (A fleet report's "
    "**LB_K** adds the least wait for a ferry's visit: a tighter bound, docs/fleet.md.)",
    "**route from cycle**: the learned policy, followed greedily, settled into this "
    "repeating cycle (*best-window*: it never settled, and the best window of its rollout "
    "was taken).",
    "**peak RSS**: the most memory the process held (resident set size) while it trained.",
    "**sortie**: one flight from take-off to landing on one pack; **reserve**: the share of "
    "the pack the plan never uses; **pack left at landing**: what the plan expects in the "
    "pack at touchdown, the reserve included.",
]


def glossary_section() -> list[str]:
    """The words of the report, spelt out."""
    return ["", "## Words used in this report", "", *[f"- {g}" for g in GLOSSARY]]


def _wind_words(doc: dict[str, Any]) -> str:
    """``, planned for wind 8 m/s from 090°`` (issue 23); nothing in calm air."""
    wind = (doc.get("validation") or {}).get("wind") or {}
    return f", planned for wind {wind['words']}" if wind.get("speed_m_s") else ""


def render_markdown(doc: dict[str, Any]) -> str:
    """Markdown of the run document (see :func:`write_report` for its keys); the operator
    section from ``doc["operator"]`` (:func:`operator_plan`) when it is there."""
    sc, train = doc["scenario"], doc["train"]
    lines = [
        f"# mavferry run: {sc['name']} with {train['algo']} (seed {train['seed']})",
        "",
        *(operator_section(doc["operator"]) if doc.get("operator") else []),
        _scenario_line(sc),
        "",
        "## Learned route"
        + (" (scored as a ferry that never lands)" if doc.get("sorties") else ""),
        "",
        f"**{','.join(train['route'])}** — analytic AD {train['ad_s']:.2f} s, simulated "
        f"{train['sim_ad_s']:.2f} ± {train['sim_ci95_s']:.2f} s; route from {train['extraction']}; "
        f"trained in {train['train_s']:.1f} s ({train['episodes']} episodes), peak RSS "
        f"{train['peak_rss_mb']:.0f} MB.",
        "",
        *(
            [f"**The learned route was not flown.** Flown instead: {train['fallback']}.", ""]
            if train.get("fallback")
            else []
        ),
        *_planner_table(doc),
        "",
        f"(AD and lap times under the {doc.get('kinematics', 'constant')} timing model"
        f"{_wind_words(doc)}.)",
        "",
        "![AD against the baselines](ad_vs_baselines.png)",
        "",
        "![learning curve](learning_curve.png)",
        "",
        *_both_models_section(doc.get("both_models", [])),
        *_mission_section(doc),
        *_validation_section(doc["validation"]),
    ]
    if doc.get("sorties"):
        lines += _sorties_section(doc["sorties"])
    lines += _energy_source(doc.get("energy"))
    if doc.get("adaptive"):
        lines += _adaptive_section(doc["adaptive"])
    lines += ["", f"Whole run: {doc['wall_s']:.1f} s of wall time."]
    return "\n".join([*lines, *glossary_section(), ""])


def _scenario_line(sc: dict[str, Any]) -> str:
    return (
        f"Scenario `{sc['file']}`: {sc['nodes']} nodes, {sc['speed_m_s']:g} m/s at {sc['altitude_m']:g} m, "
        f"hover {sc['hover_s']:g} s, total traffic {sc['total_rate']:.3f} msg/s."
    )


def _planner_table(doc: dict[str, Any]) -> list[str]:
    """Every planner's route against the direct-flight lower bound (the one-ferry table)."""
    return [
        "| planner | route | AD s | simulated AD s (±95 %) | AD / lower bound (direct flight) | lap s |",
        "|---|---|---|---|---|---|",
        *[
            f"| {planner_label(r)}{' (flown)' if r.get('flown') else ''} | {','.join(r['route'])} | {r['ad_s']:.2f} | {r['sim_ad_s']:.2f} ± "
            f"{r['sim_ci95_s']:.2f} | {r['vs_lower_bound']:.2f} | {r['lap_s']:.1f} |"
            for r in doc["routes"]
        ],
        f"| lower bound (direct flight) | | {doc['lower_bound_s']:.2f} | | 1.00 | |",
    ]


def _both_models_section(both: list[dict[str, Any]]) -> list[str]:
    return [
        "### Under both timing models",
        "",
        "Constant velocity (distance / speed) against the multicopter model of the scenario's "
        "`[vehicle]` (speed cap, acceleration, corners; docs/kinematics.md):",
        "",
        "| planner | route | lap s constant | AD s constant | lap s multicopter | AD s multicopter |",
        "|---|---|---|---|---|---|",
        *[
            f"| {b['name']} | {','.join(b['route'])} | {b['constant_lap_s']:.1f} | {b['constant_ad_s']:.2f} "
            f"| {b['multicopter_lap_s']:.1f} | {b['multicopter_ad_s']:.2f} |"
            for b in both
        ],
        "",
        _best_change(both),
        "",
    ]


def _mission_section(doc: dict[str, Any]) -> list[str]:
    mission = doc["mission"]
    return [
        "## Mission",
        "",
        (
            f"Route flown {','.join(mission['route_flown'])} (rotated so that the approach from home is "
            f"shortest), {mission['laps']} laps, {mission['items']} items, lap {mission['lap_length_m']:.0f} m / "
            f"{mission['lap_time_s']:.1f} s, total mission time {mission['total_time_s']:.0f} s. Files: "
            if not doc.get("sorties")
            else f"Route {','.join(mission['route_flown'])}, {mission['laps']} laps, lap "
            f"{mission['lap_length_m']:.0f} m / {mission['lap_time_s']:.1f} s, flown as the "
            f"{doc['sorties'].get('count', '?')} sorties below (one mission file each, its own "
            "take-off and landing; the laps as one mission would take "
            f"{mission['total_time_s']:.0f} s in the air and were not flown so). Files: "
        )
        + _files_words(doc)
        + ".",
        "",
        "![route on a map](route_map.png)",
        "",
    ]


def _validation_section(val: dict[str, Any]) -> list[str]:
    lines = [
        "## Validation in SITL",
        "",
        f"Flown on {val['autopilot']}: {val['laps_flown']} of {val['laps_planned']} laps in "
        f"{val['flight_s']:.0f} s of vehicle time ({val['wall_s']:.1f} s of wall time).",
        "",
        "| figure | value |",
        "|---|---|",
        f"| flown AD | {val['flown_ad_s']:.2f} ± {val['flown_ci95_s']:.2f} s |",
        f"| planned AD (same messages, planned timeline) | {val['planned_ad_s']:.2f} s |",
        f"| analytic AD of the route | {val['analytic_ad_s']:.2f} s |",
        f"| flown vs planned | {100 * val['gap']:+.2f} % (tolerance ±{100 * val['tolerance']:g} %) |",
        f"| delivery ratio of the flight | {100 * val['delivery_ratio']:.1f} % |",
        f"| **verdict** | **{val['verdict']}** |",
        "",
        "| leg | planned s | flown s |",
        "|---|---|---|",
        *[f"| {leg['from']}→{leg['to']} | {leg['planned_s']:.2f} | {leg['flown_s']:.2f} |"
          for leg in val["legs"]],
    ]  # fmt: skip
    for note in val.get("notes", []):
        lines += ["", f"Note: {note}"]
    return lines


def _files_words(doc: dict[str, Any]) -> str:
    """The run's mission files in words: one entry per sortie file, with the times it is
    flown ("`mission-s01.waypoints` (flown 20 times, with its `.plan`)")."""
    files = doc["mission"]["files"]
    groups = (doc.get("operator") or {}).get("groups")
    if not groups:
        return ", ".join(f"`{f}`" for f in files)
    sortie_files = {f for f in files if f.endswith((".waypoints", ".plan")) and "-s" in f}
    times: dict[str, int] = {}
    for g in groups:
        times[g["file"]] = times.get(g["file"], 0) + g["count"]
    words = [
        f"`{f}` (flown {'once' if n == 1 else f'{n} times'}, with its `.plan`)"
        for f, n in times.items()
    ]
    rest = [f"`{f}`" for f in files if f not in sortie_files]
    return ", ".join(words) + "".join(f", {r}" for r in rest)


def _wh(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _sorties_section(so: dict[str, Any]) -> list[str]:
    """The energy section: the sorties, planned energy against the usable pack, the split."""
    lines = [
        "",
        "## Energy and sorties",
        "",
        f"The pack holds {so['capacity_wh']:.1f} Wh, {so['usable_wh']:.1f} Wh usable "
        f"({so['reserve_pct']:g} % reserve): the mission is flown as {so['count']} sorties with "
        + (
            f"{so['swap_s']:g} s swaps"
            if so.get("charge_w") is None
            else f"the pack charged at {so['charge_w']:g} W"
        )
        + (f" at the base {so['base']}" if so.get("base") else "")
        + f" between them ({so['energy_wh']:.1f} Wh in all). "
        f"Long-run AD {so['ad_with_swaps_s']:.2f} s with the time on the ground, "
        f"{so['ad_without_swaps_s']:.2f} s if the ferry never landed.",
        "",
        "| sortie | file | visits | energy planned Wh | energy used Wh | used of usable "
        "| pack left at landing % |",
        "|---|---|---|---|---|---|---|",
    ]
    usable = so["usable_wh"]
    for f in so["flights"]:
        share = f["energy_planned_wh"] / usable
        bar = "█" * round(20 * share) + "░" * (20 - round(20 * share))
        lines.append(
            f"| {f['number']} | `{Path(f['file']).name}` | {f['visits_flown']}/{f['visits_planned']} "
            f"| {f['energy_planned_wh']:.2f} | {_wh(f.get('energy_used_wh'))} "
            f"| {bar} {100 * share:.0f} % "
            f"| {f['reserve_pct_left_planned']:.1f} |"
        )
    lines += ["", "Sortie split (long-run AD of the recurring sorties):", "",
              "| split | recurring sorties | AD s |", "|---|---|---|"]  # fmt: skip
    for k, c in enumerate(so["split"]):
        lines.append(
            f"| {'chosen: ' if k == 0 else ''}{c['label']} | {c['pattern']} | {c['ad_s']:.2f} |"
        )
    lines += ["", "(Energy planned from the power model, mavferry.timing.energy; used: "
              "BATTERY_STATUS after each landing, the battery swapped before each sortie.)"]  # fmt: skip
    return lines


def _energy_source(energy: dict[str, Any] | None) -> list[str]:
    """Where the pack came from (battery_source) and whether the power model extrapolates."""
    if energy is None:
        return []
    src = energy["battery_source"]
    lines = ["", f"{energy['line']} (`battery_source: {src}`)."]
    if energy["energy"] == "ignored":
        return [*lines, "", "**Energy ignored**: one mission, no sorties, no reserve check."]
    extrapolated = str(energy["power_model_extrapolated"]).lower()
    return [*lines, "", f"{energy['power_line']} (`power_model_extrapolated: {extrapolated}`)."]


def _num(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def _adaptive_section(ad: dict[str, Any]) -> list[str]:
    """Traffic nobody knows in advance: the online controllers under each knowledge mode
    (:mod:`mavferry.pipeline.adaptive_report`), the asked row in bold, and AD over time."""
    asked = ad["asked"]
    what = (
        f"highlighted: {asked['controller']} under `{asked['knowledge']}` knowledge"
        if asked["controller"]
        else f"no controller asked (--controller highlights one); the plot is under "
        f"`{asked['knowledge']}` knowledge"
    )
    eps = ", ".join(f"{a} {'its default' if e is None else e}" for a, e in ad["episodes"].items())
    lines = [
        "",
        "## Traffic nobody knows in advance",
        "",
        f"Online controllers flown on the scenario's own traffic ({ad['traffic']['summary']}), "
        f"{ad['hours']:g} h each, seed {ad['seed']}, all on the same messages; AD of the messages "
        f"generated after the {ad['warmup_s']:g} s warm-up, 95 % CI from 20 batch means. "
        f"Compared {ad['why']}; {what}. `fixed` is the oracle fixed cycle "
        f"{','.join(ad['oracle_route'])} (the best cycle on the true long-run mean rates): it "
        "flies the same cycle whatever it knows, so it has one row (knowledge *any*). The "
        f"learners ({eps} training episodes on the mean rates) are trained once and flown under "
        f"each knowledge. Every flight: {ad['flights_note']} (docs/adaptive.md).",
        "",
        "| controller | knowledge | AD s (±95 %) | AD / fixed | delivered | lost | train s | episodes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in ad["rows"]:
        cells = [
            r["controller"]
            + (" ◀ asked" if r["asked"] else "")
            + (" ◀ picked (lowest AD)" if r.get("picked") else ""),
            r["knowledge"],
            f"{_num(r['ad_s'])} ± {_num(r['ad_ci95_s'])}",
            _num(r["ratio_to_fixed"], ".3f"),
            f"{_num(None if r['delivery_ratio'] is None else 100 * r['delivery_ratio'], '.1f')} %",
            str(r["lost"]),
            _num(r["train_s"], ".1f"),
            "-" if r["episodes"] is None else str(r["episodes"]),
        ]
        if r["asked"]:
            cells = [f"**{c}**" for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    if ad.get("pick"):  # issue 26: the recommended row, by measured AD
        lines += ["", f"**Recommended:** {ad['pick']['note']}."]
    ser = ad["series"]
    lines += [
        "",
        f"![AD over time]({ad['plot']})",
        "",
        f"AD over time under `{ser['knowledge']}` knowledge: the mean delay of the messages "
        f"generated in each {ser['window_s']:g} s window (delivered by the end of the "
        "flight; a gap is a window in which no message was generated), with each source's "
        "rate factor below (on/off bursts, the schedule, outages).",
        "",
        f"(Comparison: {ad['wall_s']:.1f} s of wall time.)",
    ]
    return lines


def _best_change(both: list[dict[str, Any]]) -> str:
    """Whether the best of these routes differs between the two models."""
    if not both:
        return ""
    c = min(both, key=lambda b: b["constant_ad_s"])
    m = min(both, key=lambda b: b["multicopter_ad_s"])
    if c["route"] == m["route"]:
        return f"The best of these routes is the same under both models: {','.join(c['route'])}."
    return (
        f"The best route changes: {','.join(c['route'])} ({c['name']}) under constant velocity, "
        f"{','.join(m['route'])} ({m['name']}) under the multicopter model."
    )


def write_report(out: Path, doc: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``report.json`` (the document, with ``operator``: :func:`operator_plan`) and
    ``report.md`` (its rendering) into ``out``."""
    doc = with_operator(out, doc)
    (out / "report.json").write_text(dumps_json(doc, indent=2) + "\n")
    (out / "report.md").write_text(
        render_fleet_markdown(doc) if doc.get("fleet") else render_markdown(doc)
    )
    return out / "report.md", out / "report.json"


def render_fleet_markdown(doc: dict[str, Any]) -> str:
    """Markdown of a ``run --uavs K`` document: the single-ferry training, then
    :func:`fleet_section`."""
    sc, train, fl = doc["scenario"], doc["train"], doc["fleet"]
    lines = [
        f"# mavferry run: {sc['name']}, {fl['uavs']} ferries, {train['algo']} (seed {train['seed']})",
        "",
        *fleet_operator_section(doc),
        _scenario_line(sc),
        "",
        "## Learned route (one ferry)",
        "",
        f"**{','.join(train['route'])}** — analytic AD {train['ad_s']:.2f} s; route from "
        f"{train['extraction']}; trained in {train['train_s']:.1f} s ({train['episodes']} episodes).",
        "",
        *_planner_table(doc),
        "",
        "![AD against the baselines](ad_vs_baselines.png)",
        "",
        "![learning curve](learning_curve.png)",
        *fleet_section(fl, doc.get("plan")),
        "",
        f"Whole run: {doc['wall_s']:.1f} s of wall time.",
        *glossary_section(),
        "",
    ]
    return "\n".join(lines)


def fleet_operator_section(doc: dict[str, Any]) -> list[str]:
    """The top of a fleet's ``report.md``: which file goes on which vehicle, when each one
    starts (the manifest's ``start_s``, the first at 0, as ``compile --uavs`` says), the
    fleet AD flown."""
    fl = doc["fleet"]
    mis, fli = fl["missions"], fl["flights"]
    if "vehicles" not in mis:  # a plan with sorties (plan.json): each vehicle's sorties in order
        lines = _plan_operator_lines(doc, fl, mis, fli)
    else:
        lines = _fleet_operator_lines(doc, fl, mis, fli)
    warns = report_warnings(doc)
    energy = doc.get("energy") or {}
    why = energy.get("why") or (energy.get("line") if energy.get("energy") == "ignored" else None)
    if why:
        warns.append(f"energy not planned: {why}")
    if warns:
        lines += ["", "**Warnings** (as the run printed them):", "", *[f"- {w}" for w in warns]]
    return [*lines, ""]


def _plan_operator_lines(
    doc: dict[str, Any], fl: dict[str, Any], mis: dict[str, Any], fli: dict[str, Any]
) -> list[str]:
    """The operator's lines of a fleet with packs: what to load on which vehicle, in which
    order, and when each vehicle takes off on the fleet clock."""
    plan = doc.get("plan") or {}
    lines = [
        "## For the operator",
        "",
        f"**Fleet average delay (AD): {fl['ad_s']:.1f} s** planned with the time on the "
        f"ground (fleet referee); {fli['flown_ad_s']:.1f} ± {fli['flown_ci95_s']:.1f} s as "
        f"flown on sitl-stubs: {fli['verdict']}.",
        "",
        f"`{mis['manifest']}` lists every vehicle's missions in flying order (cruise "
        f"{doc['scenario']['speed_m_s']:g} m/s commanded, each vehicle at its own altitude). "
        "Each vehicle flies its sorties in the order below and has its pack swapped (or "
        "charged) on the ground between them; start each vehicle at its time on the fleet "
        "clock, and repeat the period as long as the operation lasts.",
        "",
        "| vehicle | first take-off | sorties of one period, in flying order |",
        "|---|---|---|",
    ]
    for v in plan.get("vehicles", []):
        first = v["offset_s"] + (v["sorties"][0]["takeoff_s"] if v["sorties"] else 0.0)
        files = ", ".join(f"`{x['mission']}`" for x in v["sorties"])
        lines.append(f"| {v['vehicle']} | +{first:.1f} s | {files} |")
    return lines


def _fleet_operator_lines(
    doc: dict[str, Any], fl: dict[str, Any], mis: dict[str, Any], fli: dict[str, Any]
) -> list[str]:
    """The operator's lines of a fleet without packs: one mission per vehicle."""
    plan = {v["vehicle"]: v for v in mis["vehicles"]}
    order = sorted(fli["vehicles"], key=lambda v: (v["start_s"], v["vehicle"]))
    span = (
        f"{mis['laps']} laps each"
        if mis.get("laps") is not None
        else f"{mis['duration_s']:.0f} s each"
    )
    lines = [
        "## For the operator",
        "",
        f"**Fleet average delay (AD): {fl['ad_s']:.1f} s** planned (fleet referee, long run); "
        f"{fli['flown_ad_s']:.1f} ± {fli['flown_ci95_s']:.1f} s as flown on sitl-stubs: "
        f"{fli['verdict']}.",
        "",
        f"Load one file per vehicle ({span}; cruise {doc['scenario']['speed_m_s']:g} m/s "
        "commanded, each vehicle at its own altitude) and start them in this order, each at "
        "its time after the first: the hand-overs between ferries need these phases.",
        "",
        "| start | vehicle (sysid) | load | altitude m | route |",
        "|---|---|---|---|---|",
    ]
    for v in order:
        p = plan.get(v["vehicle"], {})
        name = p.get("mission", "?")
        lines.append(
            f"| +{v['start_s']:.1f} s | {v['vehicle']} ({v['sysid']}) | `{name}` | "
            f"{p.get('altitude_m', float('nan')):g} | "
            f"{','.join(v['route'])} |"
        )
    return lines


def plan_section(plan: dict[str, Any], fli: dict[str, Any], ad_s: float) -> list[str]:
    """A plan with sorties flown: every vehicle's schedule over one period, its flights, and
    the fleet replay across the swaps."""
    lines = [
        "",
        "### Each vehicle's schedule (sorties and swaps)",
        "",
        f"One period is {plan['period_s']:.1f} s ({plan['sorties_per_period']} sorties, "
        f"`plan.json`); times on the fleet clock. One vehicle always in the air: "
        f"{'yes' if plan['airborne_always'] else 'no'}. Each vehicle flew "
        f"{fli['periods_flown']} periods on its own autopilot.",
        "",
        "| vehicle | altitude m | sortie | mission | take-off s | visits | touchdown s "
        "| on the ground s | energy Wh |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for v in plan["vehicles"]:
        for s in v["sorties"]:
            t0 = v["offset_s"] + s["takeoff_s"]
            lines.append(
                f"| {v['vehicle']} | {v['altitude_m']:g} | {s['sortie']} | `{s['mission']}` | "
                f"{t0:.1f} | {','.join(s['nodes'])} | {t0 + s['touchdown_s']:.1f} | "
                f"{s['downtime_s']:.1f} | {s['energy_wh']:.1f} |"
            )
    lines += [
        "",
        "| vehicle | sorties flown | visits flown | AD s planned / flown (alone) |",
        "|---|---|---|---|",
        *[
            f"| {v['vehicle']} | {v['sorties_flown']} | {v['visits_flown']}/{v['visits_planned']} "
            f"| {v['planned_ad_s']:.2f} / {v['flown_ad_s']:.2f} |"
            for v in fli["vehicles"]
        ],
        "",
        *_fleet_figures(fli, f"| fleet AD of the plan (referee, time on the ground included) | "
                        f"{ad_s:.2f} s |"),
    ]  # fmt: skip
    return lines


def _routes_txt(routes: list[list[str]]) -> str:
    return " / ".join(",".join(r) for r in routes)


def fleet_section(fl: dict[str, Any], plan: dict[str, Any] | None = None) -> list[str]:
    """The fleet section of ``run --uavs K``: strategies, AD against K, flights, verdict
    (with sorties: each vehicle's schedule from ``plan``, :func:`plan_section`)."""
    k = fl["uavs"]
    single = fl["single_best"]
    lines = [
        "",
        f"## A fleet of {k} ferries",
        "",
        f"Every fleet strategy planned for {k} ferries and scored by the fleet referee "
        f"(docs/fleet.md); LB_K is the {k}-ferry lower bound ({fl['lower_bound_s']:.2f} s: the "
        "direct flight plus the least wait for a visit, so above the direct-flight bound of the "
        "one-ferry table), "
        f"best₁ the best single-ferry AD of this run ({single['planner']}, "
        f"{single['ad_s']:.2f} s). A ferry's *phase* is when, on the fleet clock, it completes "
        "its first visit of its route's first node (modulo its lap); when to *start* each "
        "vehicle is in the operator section and the flights table.",
        "",
        "| strategy | routes | phase s | AD s | sim AD s (±95 %) | AD / LB_K | AD / best₁ | chosen |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in fl["strategies"]:
        lines.append(
            f"| {r['strategy']} | {_routes_txt(r['routes'])} | "
            f"{', '.join(f'{x:.1f}' for x in r['offsets_s'])} | {r['ad_s']:.2f} | "
            f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f} | {r['vs_lower_bound']:.2f} | "
            f"{r['vs_single_best']:.3f} | {'**chosen**' if r['chosen'] else ''} |"
        )
    lines += ["", f"Chosen: **{fl['strategy']}**, {fl['chosen_because']}."]
    for note in fl.get("notes", []):
        lines += ["", f"Note: {note}."]
    lines += [
        "",
        "![every vehicle's route](" + fl["map"] + ")",
        "",
        "### Average delay against the fleet size (planning only, not flown)",
        "",
        "| K | best strategy | routes | AD s | LB_K s | AD / LB_K | AD / best₁ | plan s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in fl["per_k"]:
        lines.append(
            f"| {r['uavs']}{' (flown)' if r['flown'] else ''} | {r['strategy']} | "
            f"{_routes_txt(r['routes'])} | {r['ad_s']:.2f} | {r['lower_bound_s']:.2f} | "
            f"{r['vs_lower_bound']:.2f} | {r['vs_single_best']:.3f} | {r['plan_s']:.1f} |"
        )
    if fl["flights"].get("kind") == "sorties" and plan is not None:
        return lines + plan_section(plan, fl["flights"], fl["ad_s"])
    return lines + _missions_section(fl)


def _missions_section(fl: dict[str, Any]) -> list[str]:
    """The K missions of a fleet without a pack and their flights."""
    mis, fli = fl["missions"], fl["flights"]
    span = (
        f"{mis['laps']} laps each"
        if mis.get("laps") is not None
        else f"{mis['duration_s']:.0f} s each (the vehicles' laps differ)"
    )
    lines = [
        "",
        "### Missions and flights",
        "",
        f"Missions {', '.join(f'`{m}`' for m in mis['files'])} and the manifest `{mis['manifest']}`, "
        f"{span}, cruise altitudes {mis['separation_m']:g} m apart; each vehicle flown on its "
        "own sitl-stub, put on the fleet clock at its first cycle waypoint, the same seeded "
        "messages replayed with hand-overs on the planned and the flown timelines.",
        "",
        "| vehicle | sysid | route flown | altitude m | start s | visits flown | lap s planned "
        "| lap s flown | lap gap | error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    alt = {v["vehicle"]: v["altitude_m"] for v in mis["vehicles"]}
    for v in fli["vehicles"]:
        lines.append(
            f"| {v['vehicle']} | {v['sysid']} | {','.join(v['route'])} | {alt[v['vehicle']]:g} | "
            f"{v['start_s']:.1f} | {v['flown_visits']}/{v['planned_visits']} | "
            f"{v['planned_lap_s']:.2f} | {v['flown_lap_s']:.2f} | {100 * v['lap_gap']:+.2f} % | "
            f"{v['error'] or '-'} |"
        )
    lines += [
        "",
        *_fleet_figures(
            fli, f"| fleet AD of the plan (referee) | {fl['ad_s']:.2f} s |",
            f"| delivery ratio flown | {100 * fli['flown_delivery_ratio']:.1f} % |",
        ),
    ]  # fmt: skip
    return lines


def _fleet_figures(fli: dict[str, Any], referee_row: str, *extra: str) -> list[str]:
    """The figures table of a fleet's flights (flown and planned replay, the referee's AD,
    the gap, ``extra`` rows, the verdict) and its notes."""
    lines = [
        "| figure | value |",
        "|---|---|",
        f"| fleet AD flown | {fli['flown_ad_s']:.2f} ± {fli['flown_ci95_s']:.2f} s |",
        f"| fleet AD planned (same messages, planned timelines) | {fli['planned_ad_s']:.2f} s |",
        referee_row,
        f"| flown vs planned | {100 * fli['gap']:+.2f} % (tolerance ±{100 * fli['tolerance']:g} %) |",
        *extra,
        f"| **verdict** | **{fli['verdict']}** |",
    ]
    for note in fli.get("notes", []):
        lines += ["", f"Note: {note}."]
    return lines
