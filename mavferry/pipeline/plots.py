"""Pictures a person would rather look at than read: the route on a map and AD
against the baselines (the learning curve is drawn by :mod:`mavferry.cli.train`). matplotlib with the Agg backend
(no screen needed); every function writes one PNG and returns its path.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mavferry.core import geo
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.learners.common import TrainResult

#: Above this many nodes a picture labels only the :data:`DENSE_LABELS` busiest sources and
#: leaves out the legs' step numbers (issue 28: 200 labels and 200 numbers are a blot).
DENSE_NODES = 30
DENSE_LABELS = 8


#: Directions a label may sit in around its node (every 22.5°, up-right first).
_LABEL_DIRECTIONS = [
    (math.cos(a), math.sin(a)) for a in np.deg2rad([45, 90, 0, 135, 315, 180, 270, 225]).tolist()
] + [(math.cos(a), math.sin(a)) for a in np.deg2rad(np.arange(22.5, 360, 45)).tolist()]


def _shown_nodes(scenario: Scenario, out_rate: Any) -> list[int]:
    """Every node, or above :data:`DENSE_NODES` the busiest :data:`DENSE_LABELS` that send
    more than the median."""
    if scenario.n <= DENSE_NODES:
        return list(range(scenario.n))
    rate = np.asarray(out_rate)
    busiest = np.argsort(-rate, kind="stable")[:DENSE_LABELS]
    return sorted(i for i in busiest.tolist() if rate[i] > np.median(rate))


def _box_distance(box: Any, segs: np.ndarray) -> float:
    """Smallest distance (display px) from the rectangle ``box`` (x0, y0, x1, y1) to the
    segments ``segs`` ((S, 4): x0, y0, x1, y1); when some cross it, minus the length of
    them inside it (≤ 0)."""
    if not len(segs):
        return math.inf
    x0, y0, x1, y1 = box
    px, py, qx, qy = segs.T
    # a segment crosses the box when it clips to a non-empty piece (Liang-Barsky)
    dx, dy = qx - px, qy - py
    lo, hi = np.zeros(len(segs)), np.ones(len(segs))
    inside = np.ones(len(segs), dtype=bool)
    for p_, q_ in ((-dx, px - x0), (dx, x1 - px), (-dy, py - y0), (dy, y1 - py)):
        par = np.abs(p_) < 1e-12
        inside &= ~(par & (q_ < 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(par, 0.0, q_ / np.where(par, 1.0, p_))
        lo = np.where(~par & (p_ < 0), np.maximum(lo, r), lo)
        hi = np.where(~par & (p_ > 0), np.minimum(hi, r), hi)
    cross = inside & (lo <= hi)
    if cross.any():  # minus the length of leg inside the box: the less crossed the better
        return -float(((hi - lo) * np.hypot(dx, dy))[cross].sum())
    # otherwise the nearest of: segment ends to the box, box corners to the segments
    ex = np.maximum(np.maximum(x0 - np.r_[px, qx], 0.0), np.r_[px, qx] - x1)
    ey = np.maximum(np.maximum(y0 - np.r_[py, qy], 0.0), np.r_[py, qy] - y1)
    best = float(np.hypot(ex, ey).min())
    seg2 = np.maximum(dx * dx + dy * dy, 1e-12)
    for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
        t = np.clip(((cx - px) * dx + (cy - py) * dy) / seg2, 0.0, 1.0)
        best = min(best, float(np.hypot(px + t * dx - cx, py + t * dy - cy).min()))
    return best


def _put(note: Any, ux: float, uy: float, reach: float) -> None:
    """Put a label ``reach`` points from its node in the direction (ux, uy), aligned so that
    it grows away from the node."""
    note.set_position((ux * reach, uy * reach))
    note.set_ha("left" if ux > 0.35 else "right" if ux < -0.35 else "center")
    note.set_va("bottom" if uy > 0.35 else "top" if uy < -0.35 else "center")


def _label_nodes(
    ax: Any,
    scenario: Scenario,
    x: Any,
    y: Any,
    out_rate: Any,
    *,
    segments: Sequence[tuple[float, float, float, float]] = (),
    sizes: Any = None,
) -> list[Any]:
    """Each node's name and outgoing rate beside it (above :data:`DENSE_NODES` nodes: the
    busiest :data:`DENSE_LABELS`, those above the median rate, only; the last point is home,
    drawn by :func:`_home`). Call with the axes' limits final (placed in display units).

    A label sits just outside its marker (``sizes``: scatter areas in pt²), on a pale box,
    in whichever of 16 directions keeps it farthest from the drawn legs (``segments`` in data
    units: x0, y0, x1, y1), the other nodes and the labels placed before it: arrows do not
    run through the text, and inside the axes. Returns the labels (matplotlib annotations)."""
    fig = ax.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    to_px = ax.transData.transform
    segs = (
        np.hstack([to_px(np.asarray(segments)[:, :2]), to_px(np.asarray(segments)[:, 2:])])
        if len(segments)
        else np.zeros((0, 4))
    )
    pts = to_px(np.column_stack([x, y]))
    pt_px = fig.dpi / 72.0
    radii = 0.5 * np.sqrt(np.asarray(sizes, dtype=float) if sizes is not None else
                          np.full(len(x) - 1, 120.0)) * pt_px  # fmt: skip
    placed: list[tuple[float, float, float, float]] = []
    notes = []
    for i in _shown_nodes(scenario, out_rate):
        node = scenario.nodes[i]
        gap = float(radii[i]) / pt_px + 4.0
        note = ax.annotate(
            f"{node.id}\n{out_rate[i]:.2f} msg/s", (x[i], y[i]), xytext=(0.0, gap),
            textcoords="offset points", fontsize=9, zorder=5,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
        )  # fmt: skip
        others = np.delete(np.arange(len(x) - 1), i)
        best, best_score = (0.0, 1.0, gap), -math.inf
        for reach in (gap, gap + 14.0, gap + 30.0, gap + 50.0, gap + 75.0):  # nearest first
            for ux, uy in _LABEL_DIRECTIONS:
                _put(note, ux, uy, reach)
                ext = note.get_window_extent(renderer)
                box = (ext.x0, ext.y0, ext.x1, ext.y1)
                score = _box_distance(box, segs)
                near = np.hypot(  # the other nodes' markers
                    np.maximum(np.maximum(box[0] - pts[others, 0], 0), pts[others, 0] - box[2]),
                    np.maximum(np.maximum(box[1] - pts[others, 1], 0), pts[others, 1] - box[3]),
                )
                if len(near):
                    score = min(score, float((near - radii[others]).min()))
                spill = max(frame.x0 - box[0], box[2] - frame.x1, frame.y0 - box[1],
                            box[3] - frame.y1)  # fmt: skip
                if spill > 0:  # outside the axes: worse than crossing a leg, the less the better
                    score = min(score, -1000.0 - spill)
                for q in placed:  # overlapping an earlier label counts as crossing a leg
                    if box[0] < q[2] and q[0] < box[2] and box[1] < q[3] and q[1] < box[3]:
                        score = min(score, -500.0)
                if score > best_score + 1e-9:
                    best, best_score = (ux, uy, reach), score
            if best_score >= 2.0:
                break
        ux, uy, reach = best
        _put(note, ux, uy, reach)
        if reach > gap:  # a label moved off its node: a thin leader to it
            leader = ax.annotate("", (x[i], y[i]), xytext=(ux * reach, uy * reach),
                        textcoords="offset points", zorder=4,
                        arrowprops={"arrowstyle": "-", "color": "0.4", "lw": 0.6,
                                    "shrinkA": 0, "shrinkB": float(radii[i]) / pt_px})  # fmt: skip
            leader.set_gid("leader")
        ext = note.get_window_extent(renderer)
        placed.append((ext.x0, ext.y0, ext.x1, ext.y1))
        notes.append(note)
    return notes


def _home(ax: Any, x: Any, y: Any) -> None:
    """Home (the last point) as a red ▲, in the legend."""
    ax.scatter([x[-1]], [y[-1]], marker="^", s=140, c="tab:red", zorder=4, label="home")


def _size_legend(ax: Any, out_rate: Any, size_of: Any) -> None:
    """Legend entries saying what a node's size means: its outgoing traffic."""
    rates = sorted({round(float(r), 6) for r in out_rate})
    for r in rates if len(rates) <= 3 else [rates[0], rates[len(rates) // 2], rates[-1]]:
        ax.scatter([], [], s=size_of(r), c="tab:orange", edgecolors="k",
                   label=f"node sending {r:.2f} msg/s (area ∝ traffic)")  # fmt: skip


def _draw_airspace(ax: Any, scenario: Scenario, frame: geo.LocalFrame) -> None:
    """No-fly zones as red patches (named), the operating area as a dashed outline."""
    g = scenario.geometry
    if g is None:
        return
    for k, (name, ring) in enumerate(g.outlines()):
        zx, zy = frame.to_xy([p[0] for p in ring], [p[1] for p in ring])
        if k == len(scenario.airspace.zones):  # the operating area
            ax.plot(zx, zy, ls="--", color="0.4", lw=1.0, label="operating area")
            continue
        ax.fill(zx, zy, color="tab:red", alpha=0.25, label="no-fly zone" if k == 0 else None)
        ax.text(float(np.mean(zx[:-1])), float(np.mean(zy[:-1])), name, fontsize=8,
                color="darkred", ha="center", va="center")  # fmt: skip


def _extent(scenario: Scenario, frame: geo.LocalFrame, x: Any, y: Any) -> tuple[Any, Any]:
    """x, y of the nodes and home, of the no-fly zones and of the operating area."""
    g = scenario.geometry
    if g is None:
        return x, y
    pts = [p for _, ring in g.outlines() for p in ring]
    if not pts:
        return x, y
    zx, zy = frame.to_xy([p[0] for p in pts], [p[1] for p in pts])
    return np.r_[x, zx], np.r_[y, zy]


def _map_xy(scenario: Scenario) -> tuple[geo.LocalFrame, Any, Any]:
    """A local frame around the nodes and home, and their x, y (m; home last)."""
    lats = [n.lat_deg for n in scenario.nodes] + [scenario.home_lat_deg]
    lons = [n.lon_deg for n in scenario.nodes] + [scenario.home_lon_deg]
    frame = geo.LocalFrame.around(lats, lons)
    return (frame, *frame.to_xy(lats, lons))


def _finish_map(ax: Any, cx: float, cy: float, span: float, y_lim: tuple[float, float]) -> None:
    """Limits around (cx, cy), equal aspect, axes in metres east and north."""
    ax.set_xlim(cx - 0.62 * span, cx + 0.62 * span)
    ax.set_ylim(cy + y_lim[0], cy + y_lim[1])
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")


def _save(fig: Any, path: Path, dpi: int, **kwargs: Any) -> Path:
    fig.savefig(path, dpi=dpi, **kwargs)
    plt.close(fig)
    return path


def route_map(scenario: Scenario, route: Route, path: Path, *, title: str | None = None) -> Path:
    """Nodes (labelled with their outgoing traffic), home, and the route with arrows in flight order."""
    frame, x, y = _map_xy(scenario)
    idx = route.validate(scenario)
    bx, by = _extent(scenario, frame, x, y)
    span = max(float(np.ptp(bx)), float(np.ptp(by)), 10.0)
    cx, cy = (bx.max() + bx.min()) / 2, (by.max() + by.min()) / 2
    if scenario.n <= DENSE_NODES:
        side_in, height_in = 7.0, 7.0
        half_y = max(0.45 * span, 0.5 * float(np.ptp(by)) + 0.07 * span)  # no node cut off
    else:  # room between 200 nodes' legs; a long valley gets a wide, low picture
        half_y = max(0.12 * span, 0.5 * float(np.ptp(by)) + 0.07 * span)
        side_in = 9.5
        height_in = side_in * min(1.0, 2 * half_y / (1.24 * span)) + 1.8
    fig, ax = plt.subplots(figsize=(side_in, height_in))
    out_rate = scenario.rate_matrix.sum(axis=1)
    m = len(idx)
    _draw_airspace(ax, scenario, frame)
    big = 900 if scenario.n <= DENSE_NODES else 120
    top = max(float(out_rate.max()), 1e-12)

    def size_of(rate: float) -> float:
        return big / 11 + big * rate / top

    sizes = big / 11 + big * out_rate / top
    radius_pt = 0.5 * np.sqrt(np.r_[sizes, 140.0])  # an arrow stops at its node's edge
    segments = _draw_route(ax, scenario, frame, (x, y), idx, radius_pt)
    ax.scatter(x[:-1], y[:-1], s=sizes, c="tab:orange", edgecolors="k", zorder=3)
    _home(ax, x, y)
    _size_legend(ax, out_rate, size_of)
    _finish_map(ax, cx, cy, span, (-half_y, half_y))
    below = -0.12 if scenario.n <= DENSE_NODES else -0.75 / (height_in - 1.8)  # under the label
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, below), fontsize=8, ncol=2,
              labelspacing=1.6, borderpad=1.0, handletextpad=1.6, columnspacing=2.5)  # fmt: skip
    shown = _shown_nodes(scenario, out_rate)
    words = (
        f"route {route}"
        if m <= DENSE_NODES
        else f"a route of {m} visits; labelled: the {len(shown)} busiest of {scenario.n} "
        "nodes (sources above the median), legs unnumbered"
    )
    if title is not None and m > DENSE_NODES:  # a caller's title naming every visit: shortened
        title = title.replace(f"route {route}", words).replace(str(route), words)
    ax.set_title("\n".join(textwrap.wrap(title or f"{scenario.name}: {words}", 70)), fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _label_nodes(ax, scenario, x, y, out_rate, segments=segments, sizes=sizes)
    return _save(fig, path, 110, bbox_inches="tight")  # the legend below the axes kept whole


def _draw_route(
    ax: Any, scenario: Scenario, frame: Any, xy: tuple[Any, Any], idx: Any, radius_pt: Any
) -> list[tuple[float, float, float, float]]:
    """The route's legs as arrows in flight order (numbered up to :data:`DENSE_NODES`), each
    through its turn points around the no-fly zones; the drawn segments (data units)."""
    x, y = xy
    m = len(idx)
    segments: list[tuple[float, float, float, float]] = []
    for k in range(m):
        a, b = idx[k], idx[(k + 1) % m]
        # offset repeated legs sideways a little so back-and-forth legs stay readable
        dx, dy = x[b] - x[a], y[b] - y[a]
        norm = float(np.hypot(dx, dy)) or 1.0
        off = 0.012 * max(float(np.ptp(x)), float(np.ptp(y)), 1.0)
        ox, oy = -dy / norm * off, dx / norm * off
        colour = plt.cm.viridis(k / max(m - 1, 1))
        start = (x[a], y[a])
        turns = scenario.leg_turns(a, b)
        if turns:  # a leg bent around a no-fly zone: through its turn points, arrow on the last
            tx, ty = frame.to_xy([p[0] for p in turns], [p[1] for p in turns])
            px, py = np.r_[x[a], tx] + ox, np.r_[y[a], ty] + oy
            ax.plot(px, py, color=colour, lw=1.8, zorder=2)
            segments += [(px[q], py[q], px[q + 1], py[q + 1]) for q in range(len(px) - 1)]
            start = (tx[-1], ty[-1])
        segments.append((start[0] + ox, start[1] + oy, x[b] + ox, y[b] + oy))
        ax.annotate(
            "",
            xy=(x[b] + ox, y[b] + oy),
            xytext=(start[0] + ox, start[1] + oy),
            arrowprops={
                "arrowstyle": "->",
                "color": colour,
                "lw": 1.8 if m <= DENSE_NODES else 0.8,
                "shrinkA": 0 if turns else float(radius_pt[a]) + 1,
                "shrinkB": float(radius_pt[b]) + 1,
            },
        )
        if m <= DENSE_NODES:
            ax.text(
                (x[a] + x[b]) / 2 + 2 * ox,
                (y[a] + y[b]) / 2 + 2 * oy,
                str(k + 1),
                fontsize=7,
                color="0.35",
                ha="center",
                va="center",
            )
    return segments


def ad_bars(
    rows: Sequence[dict[str, Any]], lower_bound_s: float, path: Path, *, title: str
) -> Path:
    """Horizontal bars of ``row["ad_s"]`` per ``row["name"]``, with the lower bound as a line.
    A route with an infinite AD (it misses nodes) gets no bar and the label "misses nodes"."""
    fig, ax = plt.subplots(figsize=(7, 0.6 * len(rows) + 1.6))
    names = [r["name"] for r in rows]
    ads = [float(r["ad_s"]) for r in rows]
    finite = [a for a in ads if math.isfinite(a)] or [lower_bound_s]
    bars = ax.barh(
        names, [a if math.isfinite(a) else 0.0 for a in ads],
        color=["tab:blue" if not r.get("learned") else "tab:green" for r in rows],
    )  # fmt: skip
    for bar, ad in zip(bars, ads, strict=True):
        ax.text(
            bar.get_width(),
            bar.get_y() + bar.get_height() / 2,
            f" {ad:.1f} s" if math.isfinite(ad) else " misses nodes (AD infinite)",
            va="center",
            fontsize=9,
        )
    ax.axvline(lower_bound_s, color="tab:red", ls="--", label=f"lower bound {lower_bound_s:.1f} s")
    ax.invert_yaxis()
    ax.set_xlabel("average delay (s)")
    ax.set_title(title)
    ax.legend(loc="lower right")
    ax.set_xlim(0, max(*finite, lower_bound_s) * 1.18)
    fig.tight_layout()
    return _save(fig, path, 110)


def learning_curve(res: TrainResult, path: Path) -> Path:
    """Per-episode return (eq. 6) and delivered-message AD of a training run."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax1.plot(res.curve.returns, lw=0.8)
    ax1.set_ylabel("episode return (eq. 6)")
    ax2.plot(res.curve.ad_s, lw=0.8, color="tab:orange")
    ax2.set_ylabel("AD of delivered msgs (s)")
    ax2.set_xlabel("episode")
    fig.suptitle(
        f"{res.algo} on {res.scenario.name}: route {res.route} ({res.extraction.ad_s:.1f} s)"
    )
    fig.tight_layout()
    return _save(fig, path, 100)


def vehicle_times(offsets_s: Sequence[float], starts_s: Sequence[float] | None) -> list[str]:
    """What the fleet map's legend says of each vehicle's time: its start (as ``compile
    --uavs`` and the flight table say it) when known, else the plan's phase, named so."""
    if starts_s is not None:
        return [f"start +{s:.1f} s" for s in starts_s]
    return [f"phase {off:.1f} s" for off in offsets_s]


def fleet_map(
    scenario: Scenario,
    routes: Sequence[Route],
    offsets_s: Sequence[float],
    strategy: str,
    path: Path,
    *,
    exchange: Sequence[str] = (),
    title: str | None = None,
    starts_s: Sequence[float] | None = None,
) -> Path:
    """Nodes, home, and every vehicle's route in its own colour (vehicles on one route drawn
    side by side), a legend of vehicle, strategy and start; ``exchange`` nodes ringed.

    ``starts_s`` (the compiled missions' ``start_s``, the first vehicle at 0): the legend says
    when each vehicle starts, as ``compile --uavs`` and the report's flight table do; without
    them it gives the plan's phases (``offsets_s``: when each ferry's first visit of its
    route's first node completes, modulo its lap), named so."""
    _, x, y = _map_xy(scenario)
    span = max(float(np.ptp(x)), float(np.ptp(y)), 10.0)
    k = len(routes)
    colours = plt.cm.tab10(np.arange(k) % 10)
    fig, ax = plt.subplots(figsize=(7.5, 7.0 + 0.25 * k))
    when = vehicle_times(offsets_s, starts_s)
    segments: list[tuple[float, float, float, float]] = []
    for f, (route, _) in enumerate(zip(routes, offsets_s, strict=True)):
        idx = route.indices(scenario)
        m = len(idx)
        shift = 0.014 * span * (f - (k - 1) / 2)  # vehicle f's lines beside the others'
        for p in range(m):
            a, b = idx[p], idx[(p + 1) % m]
            dx, dy = x[b] - x[a], y[b] - y[a]
            norm = float(np.hypot(dx, dy)) or 1.0
            # a leg and its reverse sit on opposite sides; vehicles side by side
            ox, oy = -dy / norm * (0.008 * span + shift), dx / norm * (0.008 * span + shift)
            segments.append((x[a] + ox, y[a] + oy, x[b] + ox, y[b] + oy))
            ax.annotate(
                "",
                xy=(x[b] + ox, y[b] + oy),
                xytext=(x[a] + ox, y[a] + oy),
                arrowprops={
                    "arrowstyle": "->",
                    "color": colours[f],
                    "lw": 1.8,
                    "shrinkA": 9,
                    "shrinkB": 9,
                },
            )
        ax.plot(
            [],
            [],
            color=colours[f],
            lw=2,
            label=f"vehicle {f + 1}: {strategy}, {when[f]} ({','.join(route.nodes)})",
        )
    out_rate = scenario.rate_matrix.sum(axis=1)
    ax.scatter(x[:-1], y[:-1], s=120, c="0.85", edgecolors="k", zorder=3)
    ex = [scenario.index(v) for v in exchange]
    if ex:
        ax.scatter(
            x[ex], y[ex], s=420, facecolors="none", edgecolors="tab:purple", linewidths=2.2,
            zorder=4, label="exchange node (hand-over)",
        )  # fmt: skip
    _home(ax, x, y)
    cx, cy = (x.max() + x.min()) / 2, (y.max() + y.min()) / 2
    _finish_map(ax, cx, cy, span, (-0.45 * span, 0.55 * span))  # room for the top label
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, markerscale=0.5)
    ax.set_title(title or f"{scenario.name}: {k} ferries, {strategy}", fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _label_nodes(ax, scenario, x, y, out_rate, segments=segments,
                 sizes=np.full(scenario.n, 120.0))  # fmt: skip
    return _save(fig, path, 110)


#: Line styles of the online controllers: each its colour, dash and marker, so that one
#: that flies the same as another (replan and fixed on steady traffic) still shows (the
#: fixed cycle a broad pale band under the others).
_SERIES_STYLE: dict[str, dict[str, Any]] = {
    "fixed": {"color": "0.3", "ls": "-", "lw": 4.0, "alpha": 0.35, "zorder": 1},
    "replan": {"color": "tab:blue", "ls": "--", "marker": "o", "zorder": 3},
    "td0": {"color": "tab:green", "ls": "-", "marker": "s", "zorder": 2},
    "dqn": {"color": "tab:orange", "ls": "-.", "marker": "^", "zorder": 2},
    "rollout": {"color": "tab:red", "ls": ":", "marker": "D", "zorder": 2},
}


def ad_over_time(section: dict[str, Any], path: Path, *, title: str) -> Path:
    """AD over time of every controller (``run``'s ``adaptive`` section,
    :mod:`mavferry.pipeline.adaptive_report`): above, the mean delay of the messages generated
    in each window, one line per controller, with outages shaded and schedule period starts
    dotted; below, each source's rate factor f_i(t) over the same time (on/off bursts, the
    schedule, outages at 0), so that the adaptation after a change in the rates can be seen."""
    ser, traffic = section["series"], section["traffic"]
    sources = traffic["sources"]
    fig, (ax, axr) = plt.subplots(
        2, 1, figsize=(9, 6.2), sharex=True, gridspec_kw={"height_ratios": [3, 1.2]}
    )
    asked = section["asked"]["controller"]
    seen: dict[tuple[float, ...], str] = {}
    top, bottom = 0.0, math.inf
    for k, s in enumerate(ser["controllers"]):
        name = s["controller"]
        hours = [(t + ser["window_s"] / 2) / 3600.0 for t in s["start_s"]]
        ads = [math.nan if a is None else float(a) for a in s["ad_s"]]
        finite = [a for a in ads if math.isfinite(a)]
        if finite:
            top, bottom = max(top, *finite), min(bottom, *finite)
        key = tuple(round(a, 6) if math.isfinite(a) else -1.0 for a in ads)
        same = f" (the same as {seen[key]})" if key in seen else ""
        seen.setdefault(key, name)
        style = _SERIES_STYLE.get(name, {"color": plt.cm.tab10(k % 10), "ls": "-", "marker": "x"})
        ax.plot(
            hours, ads, drawstyle="steps-mid", markevery=1, markersize=3.5,
            lw=(2.4 if name == asked else style.get("lw", 1.2)),
            **{key_: v for key_, v in style.items() if key_ != "lw"},
            label=f"{name}{' (asked)' if name == asked else ''}: AD {s['ad_s_overall']:.1f} s{same}",
        )  # fmt: skip
    if top > 0:  # every peak inside the axes; the legend sits above them
        pad = 0.06 * (top - bottom if top > bottom else top)
        ax.set_ylim(max(0.0, bottom - pad), top + pad)
    for o in traffic["outages"]:
        for a in (ax, axr):
            a.axvspan(o["start_s"] / 3600.0, o["end_s"] / 3600.0, color="tab:red", alpha=0.12)
        ax.text(o["start_s"] / 3600.0, 1.0, f" {o['node']} down", transform=ax.get_xaxis_transform(),
                va="top", fontsize=8, color="tab:red")  # fmt: skip
    for t in traffic["period_starts_s"]:
        for a in (ax, axr):
            a.axvline(t / 3600.0, color="0.4", ls=":", lw=0.8)
    ax.axvspan(0.0, section["warmup_s"] / 3600.0, color="0.85", alpha=0.5, lw=0)
    ax.text(section["warmup_s"] / 7200.0, 0.02, "warm-up\n(not counted)", ha="center",
            transform=ax.get_xaxis_transform(), fontsize=7, color="0.35")  # fmt: skip
    ax.set_ylabel(f"mean delay of the messages\ngenerated in each {ser['window_s']:g} s (s)")
    ax.set_title(title, pad=30)
    ax.grid(alpha=0.3)
    ncol = 2 if len(ser["controllers"]) <= 4 else 3  # two rows at most: under the title's pad
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=8, ncol=ncol, frameon=False)
    times = np.linspace(0.0, section["hours"] * 3600.0, 2001)[:-1]
    strip = np.ones((len(sources), len(times)))
    for row, s in enumerate(sources):
        if s["factors"]:
            piece = np.searchsorted(np.asarray(s["breaks_s"]), times, side="right") - 1
            strip[row] = np.asarray(s["factors"])[np.clip(piece, 0, len(s["factors"]) - 1)]
    for o in traffic["outages"]:
        row = [s["node"] for s in sources].index(o["node"])
        strip[row, (times >= o["start_s"]) & (times < o["end_s"])] = 0.0
    vmax = max(float(strip.max()), 1.0)
    axr.imshow(
        strip, aspect="auto", cmap="Greys", interpolation="nearest", vmin=0.0, vmax=vmax,
        extent=(0.0, section["hours"], len(sources) - 0.5, -0.5),
    )  # fmt: skip
    axr.set_yticks(range(len(sources)), [s["node"] for s in sources], fontsize=8)
    axr.set_ylabel("source")
    axr.set_xlabel("time (h)")
    axr.set_title(
        f"rate factor per source (white 0: off or down, black {vmax:g}: "
        f"{'on' if traffic['model'] == 'onoff' else 'highest'})", fontsize=8,
    )  # fmt: skip
    fig.tight_layout()
    return _save(fig, path, 100)
