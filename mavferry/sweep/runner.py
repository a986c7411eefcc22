"""The sweep loop, written once for every engine: skip finished tasks, feed the engine,
score and store each task as it finishes, show progress, report failures.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from mavferry.core.progress import progress_bar, progress_write
from mavferry.core.scenario import Scenario
from mavferry.sweep.engines import Engine, Outcome
from mavferry.sweep.grid import TaskSpec, scenario_sha
from mavferry.sweep.store import ResultStore


def compute_baselines(scenario: Scenario) -> dict[str, Any]:
    """TSP and best-cycle routes and ADs, and the lower bound, of one scenario."""
    from mavferry.dtn.metrics import analytic_ad, lower_bound_s
    from mavferry.planners.baselines import best_cycle, tsp

    t_route, b_route = tsp(scenario), best_cycle(scenario)
    return {
        "scenario": scenario.name,
        "tsp_route": list(t_route.nodes),
        "tsp_ad_s": analytic_ad(scenario, t_route),
        "best_cycle_route": list(b_route.nodes),
        "best_cycle_ad_s": analytic_ad(scenario, b_route),
        "lower_bound_s": lower_bound_s(scenario),
    }


def scenario_baselines(scenarios: Sequence[Scenario], store: ResultStore) -> dict[str, Any]:
    """Baselines per scenario sha, computed once and kept in ``baselines.json``."""
    cached = store.read_json("baselines.json")
    table: dict[str, Any] = cached if isinstance(cached, dict) else {}
    changed = False
    for sc in scenarios:
        sha = scenario_sha(sc)
        if sha not in table:
            table[sha] = compute_baselines(sc)
            changed = True
    if changed:
        store.write_json("baselines.json", table)
    return table


def make_row(
    spec: TaskSpec, outcome: Outcome, baseline: dict[str, Any], engine: str
) -> dict[str, Any]:
    """One ``results.jsonl`` row: the task, what it measured, and its AD against the baselines."""
    row: dict[str, Any] = {**spec.describe(), "engine": engine}
    res = outcome.result
    if outcome.error is not None or not res.get("ok"):
        row["status"] = "failed"
        row["error"] = outcome.error or res.get("error", "no result")
        if res.get("traceback"):
            row["traceback"] = res["traceback"]
        for k in ("host", "pid"):
            if k in res:
                row[k] = res[k]
        return row
    row["status"] = "ok"
    row.update({k: v for k, v in res.items() if k != "ok"})
    row["tsp_ad_s"] = baseline["tsp_ad_s"]
    row["best_cycle_ad_s"] = baseline["best_cycle_ad_s"]
    row["ad_vs_best"] = res["ad_s"] / baseline["best_cycle_ad_s"]
    row["ad_vs_tsp"] = res["ad_s"] / baseline["tsp_ad_s"]
    return row


def describe_task(row: dict[str, Any]) -> str:
    """``network1 td0 alpha=0.1 seed 3 [network1.td0.alpha=0.1.s3]``."""
    return f"{row['scenario']} {row['algo']} {row['setting']} seed {row['seed']} [{row['id']}]"


@dataclass
class SweepReport:
    """What a sweep did."""

    rows: list[dict[str, Any]]
    """Every task of the grid that has a row, ok or failed, in grid order."""
    total: int
    ran: int = 0
    skipped: int = 0
    failures: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    baselines: dict[str, Any] = field(default_factory=dict)


def run_sweep(
    specs: Sequence[TaskSpec],
    engine: Engine,
    store: ResultStore,
    *,
    progress: bool = True,
    note: Callable[[str], None] | None = None,
) -> SweepReport:
    """Run the grid on ``engine``, skipping tasks ``store`` already has.

    A task that raises or whose worker dies becomes a ``failed`` row (reported through
    ``note`` with its parameters) and the sweep goes on. On Ctrl-C the engine is
    stopped, what finished stays on disk, and KeyboardInterrupt propagates.
    """
    t0 = time.perf_counter()
    scenarios = list({s.sha: s.scenario for s in specs}.values())
    baselines = scenario_baselines(scenarios, store)
    done = store.finished(specs)
    for spec in specs:
        if spec.task_id in done:
            store.remember(spec, done[spec.task_id])
    todo = [s for s in specs if s.task_id not in done]
    report = SweepReport(rows=[], total=len(specs), skipped=len(specs) - len(todo))
    report.baselines = baselines
    say = note or progress_write
    if report.skipped:
        say(f"resuming: {report.skipped} of {len(specs)} tasks already done in {store.out}")
    bar = progress_bar(
        total=len(specs),
        initial=report.skipped,
        desc="sweep",
        unit="task",
        enabled=bool(progress and todo),
        dynamic_ncols=True,
    )
    failed = 0

    def status(running: int) -> None:
        bar.set_postfix_str(f"running {running}, failed {failed}", refresh=False)

    try:
        if todo:
            with engine:
                say(f"{len(todo)} tasks on the {engine.describe()}")
                for ev in engine.run(todo):
                    if ev.kind == "done" and ev.outcome is not None:
                        spec = ev.outcome.spec
                        row = make_row(spec, ev.outcome, baselines[spec.sha], engine.name)
                        store.put(spec, row)
                        store.write_results(specs)
                        report.ran += 1
                        if row["status"] != "ok":
                            failed += 1
                            report.failures.append(row)
                            say(f"task failed: {describe_task(row)}: {row['error']}")
                        status(ev.running)
                        bar.update(1)
                    elif ev.kind == "tick":
                        status(ev.running)
                        bar.refresh()
                    else:
                        status(ev.running)
    finally:
        bar.close()
        report.rows = store.write_results(specs)
        report.wall_s = time.perf_counter() - t0
    return report
