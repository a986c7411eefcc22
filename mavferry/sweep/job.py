"""``mavferry sweep``'s job: the grid built, its manifest written, run on an engine, summarised
into ``summary.json``/``summary.md`` (and the plot), returned as one typed result."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavferry.core.scenario import Scenario
from mavferry.sweep.engines import make_engine
from mavferry.sweep.grid import build_tasks, parse_seeds
from mavferry.sweep.runner import SweepReport, run_sweep
from mavferry.sweep.store import ResultStore
from mavferry.sweep.summary import markdown, plot_ad_by_setting, summarize

#: The fields of a failed task that the sweep reports.
FAILURE_KEYS = ("id", "scenario", "algo", "setting", "params", "seed", "error")


@dataclass(frozen=True)
class SweepOptions:
    """What ``sweep`` runs and how (its flags)."""

    algos: tuple[str, ...]
    seeds: str
    """``0-9``, ``0,2,5-7`` (:func:`mavferry.sweep.grid.parse_seeds`)."""
    sets: tuple[str, ...] = ()
    """``KEY=V1,V2`` config fields swept."""
    engine: str = "local"
    address: str | None = None
    workers: int | None = None
    reuse_workers: bool = False
    plot: bool = True
    argv: tuple[str, ...] = ()
    """The command line, recorded in ``sweep.json``."""


@dataclass(frozen=True)
class SweepResult:
    """A sweep run (or resumed): its report, its summary over seeds and where they are."""

    out: Path
    engine: str
    report: SweepReport
    summary: dict[str, Any]
    results: Path
    plot: Path | None

    @property
    def failures(self) -> list[dict[str, Any]]:
        """The failed tasks, with :data:`FAILURE_KEYS`."""
        return [{k: f.get(k) for k in FAILURE_KEYS} for f in self.report.failures]

    def to_json(self) -> dict[str, Any]:
        """``sweep --json``: the counts, the failures, the paths and the summary."""
        r = self.report
        return {
            "out": str(self.out),
            "engine": self.engine,
            "tasks": r.total,
            "ran": r.ran,
            "skipped": r.skipped,
            "failed": len(r.failures),
            "failures": self.failures,
            "wall_s": r.wall_s,
            "results": str(self.results),
            "plot": str(self.plot) if self.plot else None,
            **self.summary,
        }


def sweep(scenarios: list[Scenario], out: Path, opts: SweepOptions) -> SweepResult:
    """Train every scenario × algorithm × setting × seed into ``out`` (resuming what it holds),
    write ``sweep.json``, ``summary.json``, ``summary.md`` and, with ``opts.plot``, the plot."""
    specs = build_tasks(scenarios, list(opts.algos), parse_seeds(opts.seeds), list(opts.sets))
    eng = make_engine(
        opts.engine, workers=opts.workers, address=opts.address, fresh=not opts.reuse_workers
    )
    store = ResultStore(out)
    store.write_json(
        "sweep.json",
        {
            "argv": list(opts.argv),
            "engine": opts.engine,
            "address": opts.address,
            "workers": opts.workers,
            "reuse_workers": opts.reuse_workers,
            "tasks": [s.describe() for s in specs],
        },
    )
    report = run_sweep(specs, eng, store, progress=True)
    summary = summarize(report.rows, report.baselines)
    store.write_json("summary.json", summary)
    (out / "summary.md").write_text(markdown(summary), encoding="utf-8")
    png = (
        plot_ad_by_setting(summary, out / "ad_by_setting.png")
        if opts.plot and summary["groups"]
        else None
    )
    return SweepResult(out, opts.engine, report, summary, store.results_path, png)
