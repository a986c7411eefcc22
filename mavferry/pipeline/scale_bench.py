"""``mavferry bench scale`` (issue 28): every command, end to end, on networks that grow.

For each generated layout (:mod:`mavferry.learners.scale_layouts`: random squares whose
side grows with √N, a 30 km valley, three clusters) the scenario is written as a file
and each command runs as a user runs it, ``python -m mavferry ...`` in a child process,
timed (wall) with its peak memory (the child's ``ru_maxrss``), under a per-command
timeout:

- ``baselines --json`` (its tsp and best-cycle rows are the references);
- ``train --algo td0 --json`` (the learned route's AD / the best of tsp and best-cycle);
- ``evaluate`` of the tsp route under ``--kinematics multicopter`` (the corner costs);
- ``compile --sorties`` of the tsp route with a pack that needs several sorties
  (:data:`SORTIE_PACK_MAH` in a ``--vehicle`` file);
- ``run`` (train, compile, fly on the stub, validate, report) with ``--laps`` laps and
  ``--battery none`` (one mission; the sorties are ``compile --sorties``'s).

:func:`growth_exponents` fits time ∝ N^k per command over one family's sizes. Each
row is also appended to ``OUT/results.jsonl`` as it is measured.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mavferry.core.errors import MavferryError
from mavferry.core.io import dumps_json
from mavferry.learners.scale_layouts import FAMILIES, scale_scenario, scenario_toml

COMMANDS: tuple[str, ...] = ("baselines", "train", "evaluate", "compile", "run")
#: The pack of ``compile --sorties`` (mAh at 12.6 V, ~68 min of hover): a sortie reaches the
#: farthest node of a 30 km layout and back; a lap of 100+ nodes needs several.
SORTIE_PACK_MAH = 40000.0


@dataclass(frozen=True)
class CommandRun:
    """One command on one layout."""

    layout: str
    nodes: int
    command: str
    exit_code: int | None
    """None: killed at the timeout."""
    wall_s: float
    peak_rss_mb: float
    detail: str
    """A figure of the output (the learned route's ratio, the AD, ...) or the error line."""
    argv: tuple[str, ...]
    cpu_s: float = float("nan")
    """User + system CPU seconds of the child: on a loaded machine, the figure that compares."""


def _wait(proc: subprocess.Popen[bytes], timeout_s: float) -> tuple[int | None, float, float]:
    """(exit code or None at the timeout, peak RSS of the child in MB, its CPU seconds)."""
    deadline = time.monotonic() + timeout_s
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            return proc.returncode, usage.ru_maxrss / 1024.0, usage.ru_utime + usage.ru_stime
        if time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)
            _, _, usage = os.wait4(proc.pid, 0)
            proc.returncode = -9
            return None, usage.ru_maxrss / 1024.0, usage.ru_utime + usage.ru_stime
        time.sleep(0.2)


def run_command(
    argv: Sequence[str], *, cwd: Path, timeout_s: float, log: Path
) -> tuple[int | None, float, float, float]:
    """Run ``python -m mavferry argv`` in ``cwd``; (exit code, wall s, peak RSS MB, CPU s).
    stdout goes to ``log``, stderr to ``log`` + ``.err``."""
    with log.open("wb") as out, log.with_suffix(log.suffix + ".err").open("wb") as err:
        t0 = time.monotonic()
        proc = subprocess.Popen(
            [sys.executable, "-m", "mavferry", *argv], cwd=cwd, stdout=out, stderr=err,
            start_new_session=True,
        )  # fmt: skip
        code, rss, cpu = _wait(proc, timeout_s)
        return code, time.monotonic() - t0, rss, cpu


def _last_line(path: Path) -> str:
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    return lines[-1][:200] if lines else ""


def _json(path: Path) -> dict[str, Any] | None:
    try:
        out = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return out if isinstance(out, dict) else None


def bench_layout(
    family: str,
    n: int,
    out_dir: Path,
    *,
    seed: int = 0,
    commands: Sequence[str] = COMMANDS,
    timeout_s: float = 1800.0,
    run_laps: int = 3,
    sim_laps: int = 400,
    progress: Callable[[str], None] | None = None,
) -> list[CommandRun]:
    """Every command of ``commands`` on the ``family`` layout of ``n`` nodes (module doc)."""
    sc = scale_scenario(n, family, seed=seed)
    work = out_dir / sc.name
    work.mkdir(parents=True, exist_ok=True)
    scen = work / f"{sc.name}.toml"
    scen.write_text(scenario_toml(sc))
    (work / "pack.toml").write_text(f"[vehicle]\nbattery_mah = {SORTIE_PACK_MAH}\n")
    rows: list[CommandRun] = []
    refs: dict[str, float] = {}
    tsp_route: str | None = None

    def go(cmd: str, argv: list[str], detail: Callable[[Path], str]) -> dict[str, Any] | None:
        if progress is not None:
            progress(f"{sc.name}: {cmd}")
        log = work / f"{cmd}.out"
        code, wall, rss, cpu = run_command(argv, cwd=work, timeout_s=timeout_s, log=log)
        err = log.with_suffix(".out.err")
        if code == 0:
            text = detail(log)
        elif code is None:
            text = f"killed after the {timeout_s:g} s timeout"
        else:
            text = _last_line(err) or _last_line(log)
        rows.append(CommandRun(sc.name, n, cmd, code, wall, rss, text, tuple(argv), cpu))
        _record(out_dir, rows[-1])
        return _json(log) if code == 0 else None

    if "baselines" in commands:
        doc = go("baselines", ["baselines", scen.name, "--json", "--sim-laps", str(sim_laps)],
                 lambda p: "ok")  # fmt: skip
        if doc is not None:
            for r in doc["routes"]:
                refs[r["name"]] = float(r["ad_s"])
                if r["name"] == "tsp":
                    tsp_route = ",".join(r["route"])
            rows[-1] = replace(rows[-1], detail=_baseline_words(doc))
            _record(out_dir, rows[-1])
    if "train" in commands:

        def ratio(p: Path) -> str:
            doc = _json(p) or {}
            return _learned_words(doc, refs)

        go("train", ["train", scen.name, "--algo", "td0", "--json", "--seed", str(seed),
                     "--sim-laps", str(sim_laps), "--out", "train", "--force"], ratio)  # fmt: skip
    route = tsp_route or ",".join(sc.ids)
    route_file = work / "route.txt"
    route_file.write_text(route)
    if "evaluate" in commands:
        go("evaluate", ["evaluate", scen.name, "--route", route, "--kinematics", "multicopter",
                        "--json", "--sim-laps", str(sim_laps)],
           lambda p: f"AD {(_json(p) or {}).get('routes', [{}])[0].get('ad_s', math.nan):,.1f} s "
                     f"({'tsp' if tsp_route else 'scenario-order'} route, multicopter)")  # fmt: skip
    if "compile" in commands:
        go("compile", ["compile", scen.name, "--route", route, "--sorties", "--vehicle",
                       "pack.toml", "--laps", "3", "-o", "mission.waypoints", "--force", "--json"],
           lambda p: _sortie_words(_json(p)))  # fmt: skip
    if "run" in commands:
        go("run", ["run", scen.name, "--algo", "td0", "--seed", str(seed), "--laps",
                   str(run_laps), "--battery", "none", "--out", "run", "--force"],
           lambda p: _run_words(work / "run" / "report.json", refs))  # fmt: skip
    return rows


def _record(out_dir: Path, row: CommandRun) -> None:
    """Append ``row`` to ``out_dir/results.jsonl`` as soon as it is measured (a bench cut
    short keeps what it measured; the last line of a command wins)."""
    with (out_dir / "results.jsonl").open("a") as fh:
        fh.write(dumps_json(asdict(row)) + "\n")


def recorded_rows(out_dir: Path) -> list[CommandRun]:
    """The rows of ``out_dir/results.jsonl``, the last line of each (layout, command). A line
    that does not parse (the half-written last line of a bench that was killed) is skipped:
    its command was not measured to the end."""
    path = out_dir / "results.jsonl"
    last: dict[tuple[str, str], CommandRun] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                try:
                    doc = json.loads(line)
                except json.JSONDecodeError:
                    continue
                nums = {k: math.nan if doc.get(k) is None else float(doc[k])
                        for k in ("wall_s", "peak_rss_mb", "cpu_s")}  # fmt: skip
                row = CommandRun(**{**doc, **nums, "argv": tuple(doc["argv"])})
                last[(row.layout, row.command)] = row
    return list(last.values())


def _baseline_words(doc: dict[str, Any]) -> str:
    return "; ".join(
        f"{r['name']} {r['ad_s']:,.0f} s"
        + (f" (sim {100 * r['sim_share']:.2g} %)" if r.get("sim_share", 1.0) < 1 else "")
        for r in doc["routes"]
    )


def _learned_words(doc: dict[str, Any], refs: dict[str, float]) -> str:
    rows = doc.get("routes") or doc.get("rows") or []
    learned = [r for r in rows if r.get("name") == "td0"]
    if not learned:
        return "no td0 row in the JSON"
    ad = float(learned[0]["ad_s"])
    refs_known = (
        [v for k, v in refs.items() if k in ("tsp", "best-cycle")]
        if refs
        else [float(r["ad_s"]) for r in rows if r.get("name") in ("tsp", "best-cycle")]
    )
    best = min(refs_known, default=math.nan)
    src = learned[0].get("route_from")
    tag = f" (flies the {src} route)" if src else ""
    return f"td0 AD {ad:,.0f} s = {ad / best:.3f} x best of tsp/best-cycle{tag}"


def _sortie_words(doc: dict[str, Any] | None) -> str:
    if not doc:
        return "ok"
    sorties = doc.get("sorties")
    count = len(sorties) if isinstance(sorties, list) else sorties
    return f"{count} sorties" if count is not None else "ok"


def _run_words(report: Path, refs: dict[str, float]) -> str:
    doc = _json(report)
    if doc is None:
        return "no report.json"
    val = doc.get("validation") or {}
    verdict = val.get("verdict", "?")
    flown = val.get("flown_ad_s")
    return f"{verdict}: flown AD {flown:,.0f} s" if isinstance(flown, float) else str(verdict)


#: What :func:`growth_exponents` can fit: wall seconds, CPU seconds (less the interpreter's
#: start-up when given: the command's own work), peak RSS.
GROWTH_METRICS: tuple[str, ...] = ("wall_s", "cpu_s", "peak_rss_mb")


def growth_exponents(
    rows: Sequence[CommandRun],
    family: str,
    metric: str = "wall_s",
    *,
    startup: CommandRun | None = None,
) -> dict[str, float]:
    """Per command, k of ``metric`` ∝ N^k (least squares in log-log) over the ``family``'s
    sizes where the command succeeded (at least two sizes). With ``startup`` (the child's
    start-up alone, :func:`measure_startup`), its CPU seconds are taken off ``cpu_s`` first
    (a start-up of seconds would flatten the slope of a command that does little)."""
    if metric not in GROWTH_METRICS:
        raise ValueError(f"metric {metric!r} is not one of {', '.join(GROWTH_METRICS)}")
    base = startup.cpu_s if startup is not None and metric == "cpu_s" else 0.0
    out: dict[str, float] = {}
    for cmd in COMMANDS:
        pts = [(r.nodes, float(getattr(r, metric)) - base) for r in rows
               if r.command == cmd and r.exit_code == 0 and r.layout.startswith(family)]  # fmt: skip
        pts = [(n, v) for n, v in pts if v > 0 and math.isfinite(v)]
        if len({n for n, _ in pts}) >= 2:
            x = np.log([n for n, _ in pts])
            y = np.log([v for _, v in pts])
            out[cmd] = float(np.polyfit(x, y, 1)[0])
    return out


def _settings(row: CommandRun) -> tuple[str, ...]:
    """What a row's figures depend on besides N: its command's flags less the scenario file
    (``--seed``, ``--sim-laps``, ``--laps``) and the layout's seed (the ``-sSEED`` of its name)."""
    return (row.layout.rpartition("-s")[2], row.command, *row.argv[:1], *row.argv[2:])


def same_settings(recorded: Sequence[CommandRun], rows: Sequence[CommandRun]) -> list[CommandRun]:
    """The ``recorded`` rows measured with the settings of one of ``rows`` (this run's): rows
    of an earlier run with another seed or other laps would bend the growth fits."""
    wanted = {_settings(r) for r in rows}
    return [r for r in recorded if _settings(r) in wanted]


def measure_startup(out_dir: Path, *, timeout_s: float = 120.0) -> CommandRun:
    """``python -m mavferry --help`` as a child: the wall, CPU and memory every command pays
    before its work (imports), the floor under the growth fits."""
    out_dir.mkdir(parents=True, exist_ok=True)
    code, wall, rss, cpu = run_command(["--help"], cwd=out_dir, timeout_s=timeout_s,
                                       log=out_dir / "startup.out")  # fmt: skip
    return CommandRun("startup", 0, "startup", code, wall, rss, "python -m mavferry --help",
                      ("--help",), cpu)  # fmt: skip


@dataclass(frozen=True)
class ScaleBench:
    """``mavferry bench scale``'s rows, the start-up floor and the growth fits."""

    rows: tuple[CommandRun, ...]
    startup: CommandRun | None
    growth: dict[str, dict[str, dict[str, float]]]
    """family → metric (:data:`GROWTH_METRICS`) → command → k."""
    left_out: int
    """Rows of ``OUT/results.jsonl`` measured with other settings, left out of the fits."""
    load_avg: tuple[float, float, float]
    """The machine's load average (1, 5, 15 min) at the end: the conditions."""
    cpus: int

    def to_json(self) -> dict[str, Any]:
        return {
            "bench": "scale", "load_avg": list(self.load_avg), "cpus": self.cpus,
            "startup": asdict(self.startup) if self.startup else None,
            "results": [asdict(r) for r in self.rows], "growth_exponents": self.growth,
            "growth_left_out": self.left_out,
        }  # fmt: skip


def bench_scale(
    items: Sequence[tuple[str, int]],
    out_dir: Path,
    *,
    progress: Callable[[str], None] | None = None,
    **kwargs: Any,
) -> ScaleBench:
    """Every layout of ``items`` through :func:`bench_layout` (``kwargs``), the start-up
    measured first, and per family the growth exponents of wall, CPU (less start-up) and
    peak RSS, fitted on the rows of ``OUT/results.jsonl`` (:func:`recorded_rows`: a sweep
    may be measured in several runs into one folder, one size at a time) that have this
    run's settings (:func:`same_settings`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    startup = measure_startup(out_dir)
    rows: list[CommandRun] = []
    for fam, n in items:
        rows += bench_layout(fam, n, out_dir, progress=progress, **kwargs)
    recorded = recorded_rows(out_dir)  # this run's rows and those measured before into OUT
    fitted = same_settings(recorded, rows)
    growth = {
        fam: {m: growth_exponents(fitted, fam, m, startup=startup) for m in GROWTH_METRICS}
        for fam in sorted({f for f, _ in items})
    }
    load = os.getloadavg()
    return ScaleBench(
        tuple(rows),
        startup,
        growth,
        len(recorded) - len(fitted),
        (load[0], load[1], load[2]),
        os.cpu_count() or 0,
    )


def parse_sweep(spec: str) -> list[tuple[str, int]]:
    """``--sweep square:50,100,200`` → [("square", 50), ...]; MavferryError on a bad one."""
    fam, _, sizes = spec.partition(":")
    fam = fam.strip()
    if fam not in FAMILIES:
        raise MavferryError(
            f"--sweep {spec!r}: give FAMILY:N,N,... with FAMILY one of {', '.join(FAMILIES)}"
        )
    out = []
    for item in sizes.split(","):
        size = item.strip()
        if not size.isdigit() or int(size) < 4:
            raise MavferryError(f"--sweep {spec!r}: {item!r} is not a node count N >= 4")
        out.append((fam, int(size)))
    return out


def parse_layouts(spec: str) -> list[tuple[str, int]]:
    """``square:50,square:100,valley:100`` → [(family, n), ...]; MavferryError on a bad item."""
    out = []
    for item in spec.split(","):
        fam, _, size = item.strip().partition(":")
        if fam not in FAMILIES or not size.isdigit() or int(size) < 4:
            raise MavferryError(
                f"--layouts {item!r}: give FAMILY:N with FAMILY one of {', '.join(FAMILIES)} "
                "and N >= 4"
            )
        out.append((fam, int(size)))
    return out
