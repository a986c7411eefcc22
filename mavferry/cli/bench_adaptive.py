"""``mavferry bench adaptive``: oracle fixed cycle, replan and td0 online, under each knowledge
mode, on the issue-18 scenarios (the table in docs/adaptive.md)."""

from __future__ import annotations

from typing import Annotated, Any

import typer

from mavferry.cli.common import bench_app, emitted, err_console, out_console, table
from mavferry.cli.options import JsonOpt, deprecated, either
from mavferry.core.errors import MavferryError
from mavferry.core.scenario import resolve_scenario
from mavferry.pipeline.adaptive_family import (
    FAMILY_CHOICES,
    FAMILY_CONTROLLERS,
    FAMILY_HOURS,
    FAMILY_TRAIN,
    FAMILY_TRAIN_HOURS,
    bench_family,
)
from mavferry.pipeline.benches import AdaptiveBench, FamilyBench, bench_adaptive
from mavferry.pipeline.simulate import BENCH_SCENARIOS, ONLINE_EPISODES


@bench_app.command("adaptive")
def bench_adaptive_cmd(
    scenarios: Annotated[
        list[str] | None,
        typer.Argument(help="Scenario files or bundled names (default: the issue-18 set)."),
    ] = None,
    hours: Annotated[
        float | None,
        typer.Option(
            "--duration-h",
            help="Simulated flight per run (h; default 10, with --family 3).",
            min=0.01,
        ),
    ] = None,
    old_hours: Annotated[float | None, deprecated("--hours", "--duration-h", min=0.01)] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of traffic and training.", min=0)] = 0,
    online_episodes: Annotated[
        int,
        typer.Option("--online-episodes", help="td0: online TD(0) flights after training.", min=0),
    ] = ONLINE_EPISODES,
    family_count: Annotated[
        int,
        typer.Option(
            "--family",
            help="Instead of scenarios: N generated on/off networks of family --seed (issue 26).",
            min=0,
        ),
    ] = 0,
    first: Annotated[
        int,
        typer.Option(
            "--first",
            help="--family: the first member (members FIRST … FIRST+N-1; fresh ones for an "
            "out-of-sample check).",
            min=0,
        ),
    ] = 0,
    train: Annotated[
        int,
        typer.Option(
            "--train",
            help="--family: training members (and as many validation members) of the learners.",
            min=1,
        ),
    ] = FAMILY_TRAIN,
    train_hours: Annotated[
        float, typer.Option("--train-hours", help="--family: hours per training flight.", min=0.01)
    ] = FAMILY_TRAIN_HOURS,
    controllers: Annotated[
        str,
        typer.Option(
            "--controllers",
            help=f"--family: comma-separated, from {','.join(FAMILY_CHOICES)}.",
        ),
    ] = ",".join(FAMILY_CONTROLLERS),
    as_json: JsonOpt = False,
) -> None:
    """AD of fixed / replan / td0 under full, observed and beacons knowledge; with --family,
    every controller's ratio to the oracle fixed cycle on N generated networks."""
    hours = either(hours, old_hours, "--duration-h", "--hours", None)
    if family_count:
        if scenarios:
            raise MavferryError("--family: generated networks, not scenario files (drop one)")
        if online_episodes != ONLINE_EPISODES:
            raise MavferryError("--online-episodes: not with --family")
        fam = FamilyBench(bench_family(
            seed=seed, count=family_count, hours=FAMILY_HOURS if hours is None else hours,
            train=train, train_hours=train_hours, first=first,
            controllers=tuple(c.strip() for c in controllers.split(",") if c.strip()),
            progress=lambda what: err_console.print(f"  {what}", style="dim"),
        ))  # fmt: skip
        if not emitted(fam, as_json):
            _print_family(fam.figures, family_count, seed)
        return
    if train != FAMILY_TRAIN or train_hours != FAMILY_TRAIN_HOURS or first:
        raise MavferryError("--train / --train-hours / --first: only with --family")
    if controllers != ",".join(FAMILY_CONTROLLERS):
        raise MavferryError("--controllers: only with --family")
    hours = 10.0 if hours is None else hours
    scs = [resolve_scenario(s) for s in (scenarios or list(BENCH_SCENARIOS))]
    res = bench_adaptive(
        scs, hours=hours, seed=seed, online_episodes=online_episodes,
        progress=lambda what: err_console.print(f"  {what}", style="dim"),
    )  # fmt: skip
    if not emitted(res, as_json):
        _print_scenarios(res)


def _median(row: dict[str, Any]) -> str:
    """``0.964 [0.952, 0.979]``; the interval's coverage where it is below 95 % (few members)."""
    lo, hi = row["median_ci95"]
    cover = row["median_ci_coverage"]
    note = f" ({100 * cover:.0f}%)" if cover < 0.95 else ""
    return f"{row['median']:.3f} [{lo:.3f}, {hi:.3f}]{note}"


def _print_family(res: dict[str, Any], family_count: int, seed: int) -> None:
    """The family's table: every controller's ratio to the oracle fixed cycle, the searches."""
    con = out_console(False)
    first = res["first"]
    which = f", members {first}-{first + family_count - 1}" if first else ""
    con.print(table(
        f"Online controllers on {family_count} generated on/off networks (family {seed}{which}, "
        f"{res['hours']:g} h each; AD / oracle fixed cycle, 95 % CI of the paired batches)",
        ["controller", "knowledge", "median [95% CI]", "worst (±95%)", "worst on", "above 1 beyond CI",
         "delivery drop max", "decide ms mean/max"],
        [[r["controller"], r["knowledge"], _median(r),
          f"{r['worst']:.3f} ± {r['worst_ci95']:.3f}", r["worst_scenario"],
          f"{r['above_1_beyond_ci']}/{r['members']}",
          f"{100 * r['delivery_drop_max']:+.1f}%",
          f"{r['decide_ms_mean']:.2f} / {r['decide_ms_max']:.1f}"] for r in res["summary"]],
    ))  # fmt: skip
    _print_kinds(con, res)
    trained = (
        f"; learners trained on members {res['train_members'][0]}-"
        f"{res['train_members'][1]}, validated on {res['validation_members'][0]}-"
        f"{res['validation_members'][1]} ({res['train_s']:.0f} s)"
        if res["corrections"] or res["searches"]
        else ""
    )
    for mode, s in res["searches"].items():
        why = (
            "accepted"
            if s["accepted"]
            else "the plain rollout was the training's best"
            if s["best"] == s["params"]
            else f"{s['best']} rejected by the guard"
        )
        con.print(
            f"rollout-ps under {mode}: {s['params']} ({why}; validation median "
            f"{s['validation']['best']:.3f} against the plain rollout's "
            f"{s['validation']['plain']:.3f})"
        )
    con.print(f"{res['wall_s']:.0f} s in all{trained}")


def _print_kinds(con: Any, res: dict[str, Any]) -> None:
    """The medians split by the members' kinds (traffic, bursts, sources when off), one
    column a kind."""
    kinds = list(dict.fromkeys(r["kind"] for r in res["by_kind"]))
    if not kinds:
        return
    cells: dict[tuple[str, str], dict[str, str]] = {}
    count: dict[str, int] = {}
    for r in res["by_kind"]:
        cells.setdefault((r["controller"], r["knowledge"]), {})[r["kind"]] = _median(r)
        count[r["kind"]] = r["members"]
    con.print(table(
        "Medians by the members' kind (AD / oracle fixed cycle, median [95% CI])",
        ["controller", "knowledge", *(f"{k} ({count[k]})" for k in kinds)],
        [[c, k, *(row.get(kind, "-") for kind in kinds)] for (c, k), row in cells.items()],
    ))  # fmt: skip


def _print_scenarios(res: AdaptiveBench) -> None:
    """The scenarios' table (AD per controller and knowledge) and the regimes' table."""
    hours, seed, rows, regimes = res.hours, res.seed, res.results, res.regimes
    cells = [[r["scenario"], r["knowledge"], r["controller"], f"{r['ad_s']:.2f} ± {r['ad_ci95_s']:.2f}",
              f"{100 * r['vs_fixed']:+.1f}%", f"{100 * r['delivery_ratio']:.1f}%", r["lost"],
              f"{r['decide_ms_mean']:.2f} / {r['decide_ms_max']:.1f}",
              "-" if r["train_s"] is None else f"{r['train_s']:.1f}"] for r in rows]  # fmt: skip
    columns = ["scenario", "knowledge", "controller", "AD s (±95%)", "vs fixed", "delivered",
               "lost", "decide ms mean/max", "train s"]  # fmt: skip
    out_console(False).print(
        table(
            f"Online controllers ({hours:g} h per run, a schedule scenario at least one of its "
            f"days; seed {seed})",
            columns,
            cells,
        )
    )
    if regimes:
        out_console(False).print(
            table(
                "What knowing the on/off state can buy a cyclic ferry (fluid limit, no switching cost)",
                ["scenario", "oracle cycle AD s", "per-regime best cycles AD s", "gain"],
                [
                    [r["scenario"], r["fixed_ad_s"], r["regime_ad_s"], f"{100 * r['gain']:.1f}%"]
                    for r in regimes
                ],
            )
        )
