"""Summary of a sweep: per scenario × algorithm × setting, mean ± std over seeds; the
best setting per scenario; a PNG of AD by setting.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for one value; nan for none)."""
    arr = np.asarray([v for v in values if v is not None], dtype=float)
    if arr.size == 0:
        return math.nan, math.nan
    if not np.isfinite(arr).all():
        # An incomplete route (a node never visited) has an infinite AD: so has the mean.
        return float(arr.sum()), math.nan
    return float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else 0.0


METRICS = {
    "ad_s": "AD s",
    "ad_vs_best": "AD ÷ best cycle",
    "train_s": "train s",
    "peak_rss_mb": "peak MB",
}


#: Metrics that are infinite for a route that misses a node (``null`` in JSON).
AD_KEYS = ("ad_s", "ad_vs_best", "ad_vs_tsp")


def metric(row: dict[str, Any], key: str) -> Any:
    """``row[key]``, with the infinite AD of an incomplete route (``"complete": false``, its
    AD written as JSON ``null``) read back as ``inf``, not dropped from the mean."""
    value = row.get(key)
    if value is None and key in AD_KEYS and row.get("complete") is False:
        return math.inf
    return value


def summarize(rows: Sequence[dict[str, Any]], baselines: dict[str, Any]) -> dict[str, Any]:
    """Groups (scenario, algo, setting) in first-seen order, and the best group per scenario."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["scenario"], row["algo"], row["setting"]), []).append(row)
    out_groups = []
    for (scenario, algo, setting), members in groups.items():
        ok = [r for r in members if r.get("status") == "ok"]
        g: dict[str, Any] = {
            "scenario": scenario,
            "algo": algo,
            "setting": setting,
            "seeds": len(ok),
            "failed": len(members) - len(ok),
            "incomplete": sum(r.get("complete") is False for r in ok),
        }
        for key in METRICS:
            m, s = mean_std([metric(r, key) for r in ok])
            g[f"{key}_mean"], g[f"{key}_std"] = m, s
        routes = Counter(",".join(r["route"]) for r in ok)
        ad_of = {",".join(r["route"]): r["ad_s"] for r in ok}
        g["routes"] = [
            {"route": rt, "count": c, "ad_s": ad_of[rt]} for rt, c in routes.most_common()
        ]
        out_groups.append(g)
    best: dict[str, Any] = {}
    for g in out_groups:
        if g["seeds"] == 0:
            continue
        cur = best.get(g["scenario"])
        # Lowest mean AD; a tie (within 1 ms) goes to the cheaper training.
        if (
            cur is None
            or g["ad_s_mean"] < cur["ad_s_mean"] - 1e-3
            or (
                abs(g["ad_s_mean"] - cur["ad_s_mean"]) <= 1e-3
                and g["train_s_mean"] < cur["train_s_mean"]
            )
        ):
            best[g["scenario"]] = {
                k: g[k]
                for k in (
                    "algo",
                    "setting",
                    "ad_s_mean",
                    "ad_s_std",
                    "ad_vs_best_mean",
                    "train_s_mean",
                )
            }
    by_name = {b["scenario"]: b for b in baselines.values()}
    return {"groups": out_groups, "best": best, "baselines": by_name}


def pm(mean: float, std: float, digits: int = 2) -> str:
    """``"96.20 ± 0.00"`` (``"-"`` for nan)."""
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "-"
    if math.isinf(mean):
        return "inf"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def format_routes(routes: Sequence[dict[str, Any]], limit: int = 3) -> str:
    """``"A,B,C,D,C,B ×4; A,C,D,B ×1"`` (the most frequent first)."""
    parts = [f"{r['route']} ×{r['count']}" for r in routes[:limit]]
    if len(routes) > limit:
        parts.append(f"+{len(routes) - limit} more")
    return "; ".join(parts) or "-"


TABLE_COLUMNS = ["scenario", "algo", "setting", "seeds", *METRICS.values(), "routes (how often)"]
#: Decimals of each metric's cell in the table (default 2).
TABLE_DIGITS = {"ad_vs_best": 3, "peak_rss_mb": 0}


def table_rows(summary: dict[str, Any]) -> list[list[str]]:
    """Rows for :data:`TABLE_COLUMNS`; the best setting of each scenario is starred."""
    rows = []
    for g in summary["groups"]:
        b = summary["best"].get(g["scenario"], {})
        star = " *" if (b.get("algo"), b.get("setting")) == (g["algo"], g["setting"]) else ""
        seeds = f"{g['seeds']}" + (f" ({g['failed']} failed)" if g["failed"] else "")
        rows.append(
            [
                g["scenario"],
                g["algo"],
                g["setting"] + star,
                seeds,
                *(pm(g[f"{k}_mean"], g[f"{k}_std"], TABLE_DIGITS.get(k, 2)) for k in METRICS),
                format_routes(g["routes"]),
            ]
        )
    return rows


def best_lines(summary: dict[str, Any]) -> list[str]:
    """``"network1: td0 episodes=300 (AD 96.20 s, 1.000 × best cycle 96.20 s; TSP 121.23 s)"``."""
    lines = []
    for scenario, b in summary["best"].items():
        base = summary["baselines"].get(scenario, {})
        lines.append(
            f"{scenario}: best {b['algo']} {b['setting']} (AD {b['ad_s_mean']:.2f} s, "
            f"{b['ad_vs_best_mean']:.3f} × best cycle {base.get('best_cycle_ad_s', math.nan):.2f} s;"
            f" TSP {base.get('tsp_ad_s', math.nan):.2f} s)"
        )
    return lines


def markdown(summary: dict[str, Any]) -> str:
    """The summary table and best settings as Markdown (for docs)."""
    lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    for row in table_rows(summary):
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |")
    lines.append("")
    lines.extend(f"- {line}" for line in best_lines(summary))
    return "\n".join(lines) + "\n"


def plot_ad_by_setting(summary: dict[str, Any], path: Path) -> Path:
    """One panel per scenario: mean AD ± std over seeds per algorithm × setting,
    with the TSP and best-cycle ADs as horizontal lines. PNG, Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(g["scenario"] for g in summary["groups"]))
    n = max(1, len(scenarios))
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.4 * cols, 3.8 * rows), squeeze=False)
    algos = list(dict.fromkeys(g["algo"] for g in summary["groups"]))
    colors = {a: f"C{k}" for k, a in enumerate(algos)}
    for k, ax in enumerate(axes.flat):
        if k >= n:
            ax.set_visible(False)
            continue
        sc = scenarios[k]
        gs = [g for g in summary["groups"] if g["scenario"] == sc]
        x = np.arange(len(gs))
        means = [g["ad_s_mean"] for g in gs]
        stds = [g["ad_s_std"] for g in gs]
        ax.bar(x, means, yerr=stds, capsize=3, color=[colors[g["algo"]] for g in gs])
        base = summary["baselines"].get(sc, {})
        if "tsp_ad_s" in base:
            ax.axhline(base["tsp_ad_s"], color="0.4", ls="--", lw=1, label="TSP")
        if "best_cycle_ad_s" in base:
            ax.axhline(base["best_cycle_ad_s"], color="k", ls=":", lw=1, label="best cycle")
        ax.set_xticks(x)
        ax.set_xticklabels(
            [f"{g['algo']}\n{g['setting']}" for g in gs],
            fontsize=7,
            rotation=0 if len(gs) < 5 else 30,
        )
        ax.set_ylabel("AD (s), mean ± std over seeds")
        ax.set_title(sc)
        finite = [m for m in means if m == m]
        if finite and "best_cycle_ad_s" in base:
            lo = min([*finite, base["best_cycle_ad_s"]])
            ax.set_ylim(bottom=max(0.0, 0.8 * lo))
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path
