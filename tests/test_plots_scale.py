"""Route and fleet maps stay readable from 4 to 200 nodes (issue 28): every label clear of
every drawn leg and inside the axes, no two labels on one another, only the busiest sources
labelled at large N (and the title says so), node size explained in the legend."""

from __future__ import annotations

import numpy as np
import pytest

from mavferry.core.route import Route
from mavferry.core.scenario import resolve_scenario
from mavferry.learners.scale_layouts import scale_scenario
from mavferry.pipeline import plots
from mavferry.pipeline.plots import _box_distance


def _keep_figure(monkeypatch):
    figs = []
    monkeypatch.setattr(plots.plt, "close", figs.append)
    return figs


def _nearest_neighbour(sc) -> Route:
    d = np.asarray(sc.leg_time_s)
    tour, left = [0], set(range(1, sc.n))
    while left:
        j = min(left, key=lambda k: d[tour[-1], k])
        tour.append(j)
        left.remove(j)
    return Route(tuple(sc.ids[i] for i in tour))


def _legs_px(ax) -> np.ndarray:
    """Every drawn arrow as a display-space segment."""
    segs = []
    for a in ax.texts:
        if (
            getattr(a, "arrow_patch", None) is not None
            and a.get_text() == ""
            and a.get_gid() != "leader"
        ):
            p = ax.transData.transform([a.xyann, a.xy])
            segs.append([*p[0], *p[1]])
    return np.array(segs)


def _check_labels(fig, ax) -> list:
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    frame = ax.get_window_extent(r)
    notes = [t for t in ax.texts if "msg/s" in t.get_text()]
    boxes = [n.get_window_extent(r) for n in notes]
    segs = _legs_px(ax)
    assert len(segs) > 0
    for note, b in zip(notes, boxes, strict=True):
        assert _box_distance((b.x0, b.y0, b.x1, b.y1), segs) > 0, note.get_text()
        assert frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1
    for p in range(len(boxes)):
        for q in range(p):
            assert not boxes[p].overlaps(boxes[q])
    return notes


def test_box_distance():
    segs = np.array([[0.0, 0.0, 10.0, 0.0], [20.0, -5.0, 20.0, 5.0]])
    assert _box_distance((2.0, -1.0, 3.0, 1.0), segs) == pytest.approx(-1.0)  # 1 px inside
    assert _box_distance((2.0, 3.0, 3.0, 4.0), segs) == pytest.approx(3.0)
    assert _box_distance((12.0, -1.0, 14.0, 1.0), segs) == pytest.approx(2.0)


def test_small_map_labels_clear_of_the_legs(tmp_path, monkeypatch):
    figs = _keep_figure(monkeypatch)
    sc = resolve_scenario("network1")
    plots.route_map(sc, Route.parse("A,B,C,D,C,B"), tmp_path / "m.png")
    plots.fleet_map(sc, [Route.parse("A,B,C,D,C,B")] * 2, [0.0, 61.8], "shared", tmp_path / "f.png")
    for fig in figs:
        assert len(_check_labels(fig, fig.axes[0])) == 4


def test_200_node_map_labels_only_the_busiest_clear_of_the_legs(tmp_path, monkeypatch):
    figs = _keep_figure(monkeypatch)
    sc = scale_scenario(200, "square")
    route = _nearest_neighbour(sc)
    plots.route_map(sc, route, tmp_path / "m.png", title=f"{sc.name}: td0 route {route} (AD 1 s)")
    ax = figs[0].axes[0]
    notes = _check_labels(figs[0], ax)
    rates = sc.rate_matrix.sum(axis=1)
    hot = {sc.ids[i] for i in np.flatnonzero(rates > np.median(rates))}
    assert {n.get_text().split("\n")[0] for n in notes} == hot and len(hot) == 3
    title = ax.get_title().replace("\n", " ")
    assert "the 3 busiest of 200" in title and "N001" not in title and "(AD 1 s)" in title
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert sum("(area ∝ traffic)" in t for t in legend) == 2 and "home" in legend
