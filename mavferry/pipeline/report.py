"""The report of ``mavferry run``: ``report.md`` for people, ``report.json`` for scripts."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mavferry.core.io import dumps_json
from mavferry.planners.compare import planner_label


def _wind_words(doc: dict[str, Any]) -> str:
    """``, planned for wind 8 m/s from 090°`` (issue 23); nothing in calm air."""
    wind = (doc.get("validation") or {}).get("wind") or {}
    return f", planned for wind {wind['words']}" if wind.get("speed_m_s") else ""


def render_markdown(doc: dict[str, Any]) -> str:
    """Markdown of the run document (see :func:`write_report` for its keys)."""
    sc, train, mission, val = doc["scenario"], doc["train"], doc["mission"], doc["validation"]
    lines = [
        f"# mavferry run: {sc['name']} with {train['algo']} (seed {train['seed']})",
        "",
        f"Scenario `{sc['file']}`: {sc['nodes']} nodes, {sc['speed_m_s']:g} m/s at {sc['altitude_m']:g} m, "
        f"hover {sc['hover_s']:g} s, total traffic {sc['total_rate']:.3f} msg/s.",
        "",
        "## Learned route",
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
        "| planner | route | AD s | simulated AD s (±95 %) | AD / lower bound | lap s |",
        "|---|---|---|---|---|---|",
    ]
    for r in doc["routes"]:
        lines.append(
            f"| {planner_label(r)}{' (flown)' if r.get('flown') else ''} | {','.join(r['route'])} | {r['ad_s']:.2f} | {r['sim_ad_s']:.2f} ± "
            f"{r['sim_ci95_s']:.2f} | {r['vs_lower_bound']:.2f} | {r['lap_s']:.1f} |"
        )
    lines += [
        f"| lower bound | | {doc['lower_bound_s']:.2f} | | 1.00 | |",
        "",
        f"(AD and lap times under the {doc.get('kinematics', 'constant')} timing model"
        f"{_wind_words(doc)}.)",
        "",
        "![AD against the baselines](ad_vs_baselines.png)",
        "",
        "![learning curve](learning_curve.png)",
        "",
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
            for b in doc.get("both_models", [])
        ],
        "",
        _best_change(doc.get("both_models", [])),
        "",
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
        + ", ".join(f"`{f}`" for f in mission["files"])
        + ".",
        "",
        "![route on a map](route_map.png)",
        "",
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
    ]
    for leg in val["legs"]:
        lines.append(
            f"| {leg['from']}→{leg['to']} | {leg['planned_s']:.2f} | {leg['flown_s']:.2f} |"
        )
    for note in val.get("notes", []):
        lines += ["", f"Note: {note}"]
    if doc.get("sorties"):
        lines += _sorties_section(doc["sorties"])
    lines += _energy_source(doc.get("energy"))
    if doc.get("adaptive"):
        lines += _adaptive_section(doc["adaptive"])
    lines += ["", f"Whole run: {doc['wall_s']:.1f} s of wall time.", ""]
    return "\n".join(lines)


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
        "| reserve left % |",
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
        "each knowledge. One UAV, the constant timing model (d/v + hover), no battery swaps "
        "(docs/adaptive.md).",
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
    """Write ``report.json`` (the document) and ``report.md`` (its rendering) into ``out``."""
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
        f"Scenario `{sc['file']}`: {sc['nodes']} nodes, {sc['speed_m_s']:g} m/s at {sc['altitude_m']:g} m, "
        f"hover {sc['hover_s']:g} s, total traffic {sc['total_rate']:.3f} msg/s.",
        "",
        "## Learned route (one ferry)",
        "",
        f"**{','.join(train['route'])}** — analytic AD {train['ad_s']:.2f} s; route from "
        f"{train['extraction']}; trained in {train['train_s']:.1f} s ({train['episodes']} episodes).",
        "",
        "| planner | route | AD s | simulated AD s (±95 %) | AD / lower bound | lap s |",
        "|---|---|---|---|---|---|",
        *[
            f"| {planner_label(r)} | {','.join(r['route'])} | {r['ad_s']:.2f} | {r['sim_ad_s']:.2f} ± "
            f"{r['sim_ci95_s']:.2f} | {r['vs_lower_bound']:.2f} | {r['lap_s']:.1f} |"
            for r in doc["routes"]
        ],
        f"| lower bound | | {doc['lower_bound_s']:.2f} | | 1.00 | |",
        "",
        "![AD against the baselines](ad_vs_baselines.png)",
        "",
        "![learning curve](learning_curve.png)",
        *fleet_section(fl, doc.get("plan")),
        "",
        f"Whole run: {doc['wall_s']:.1f} s of wall time.",
        "",
    ]
    return "\n".join(lines)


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
        "| figure | value |",
        "|---|---|",
        f"| fleet AD flown | {fli['flown_ad_s']:.2f} ± {fli['flown_ci95_s']:.2f} s |",
        f"| fleet AD planned (same messages, planned timelines) | {fli['planned_ad_s']:.2f} s |",
        f"| fleet AD of the plan (referee, time on the ground included) | {ad_s:.2f} s |",
        f"| flown vs planned | {100 * fli['gap']:+.2f} % (tolerance ±{100 * fli['tolerance']:g} %) |",
        f"| **verdict** | **{fli['verdict']}** |",
    ]
    for note in fli.get("notes", []):
        lines += ["", f"Note: {note}."]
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
        f"(docs/fleet.md); LB_K is the {k}-ferry lower bound ({fl['lower_bound_s']:.2f} s), "
        f"best₁ the best single-ferry AD of this run ({single['planner']}, "
        f"{single['ad_s']:.2f} s).",
        "",
        "| strategy | routes | offsets s | AD s | sim AD s (±95 %) | AD / LB_K | AD / best₁ | chosen |",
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
    mis, fli = fl["missions"], fl["flights"]
    if fli.get("kind") == "sorties" and plan is not None:
        return lines + plan_section(plan, fli, fl["ad_s"])
    span = (
        f"{mis['laps']} laps each"
        if mis.get("laps") is not None
        else f"{mis['duration_s']:.0f} s each (the vehicles' laps differ)"
    )
    lines += [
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
        "| figure | value |",
        "|---|---|",
        f"| fleet AD flown | {fli['flown_ad_s']:.2f} ± {fli['flown_ci95_s']:.2f} s |",
        f"| fleet AD planned (same messages, planned timelines) | {fli['planned_ad_s']:.2f} s |",
        f"| fleet AD of the plan (referee) | {fl['ad_s']:.2f} s |",
        f"| flown vs planned | {100 * fli['gap']:+.2f} % (tolerance ±{100 * fli['tolerance']:g} %) |",
        f"| delivery ratio flown | {100 * fli['flown_delivery_ratio']:.1f} % |",
        f"| **verdict** | **{fli['verdict']}** |",
    ]
    for note in fli.get("notes", []):
        lines += ["", f"Note: {note}."]
    return lines
